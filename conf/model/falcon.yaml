# Policy network (SPEC §5): the release's network: GroupNorm ResNet-50, 32 base planes, 16 groups, hidden 512.
# Schema: falcon/trainer/config.py (ModelConfig); sizes: falcon/modules/variants.py.
variant: falcon  # tiny | falcon_mini | falcon
overrides: {}  # PolicyVariant fields to change; on the command line: +model.overrides.hidden_size=256
precision: fp32  # depth-encoder compute: fp32 | bf16 (bfloat16 autocast, fp32 weights; 2x faster on CPUs with AMX)
