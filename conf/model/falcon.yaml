# Policy network (SPEC §5): the release's network: GroupNorm ResNet-50, 32 base planes, 16 groups, hidden 512.
# Schema: falcon/trainer/config.py (ModelConfig); sizes: falcon/modules/variants.py.
variant: falcon  # tiny | falcon_mini | falcon
