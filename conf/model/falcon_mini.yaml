# Policy network (SPEC §5): the release's mini: GroupNorm ResNet-18, 32 base planes, hidden 128.
# Schema: falcon/trainer/config.py (ModelConfig); sizes: falcon/modules/variants.py.
variant: falcon_mini  # tiny | falcon_mini | falcon
overrides: {}  # PolicyVariant fields to change; on the command line: +model.overrides.hidden_size=256
precision: fp32  # depth-encoder compute: fp32 | bf16 (bfloat16 autocast, fp32 weights; 2x faster on CPUs with AMX)
