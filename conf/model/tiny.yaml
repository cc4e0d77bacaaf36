# Policy network (SPEC §5): a 3-conv CNN, hidden 64: fast CPU runs and tests.
# Schema: falcon/trainer/config.py (ModelConfig); sizes: falcon/modules/variants.py.
variant: tiny  # tiny | falcon_mini | falcon
overrides: {}  # PolicyVariant fields to change; on the command line: +model.overrides.hidden_size=256
precision: fp32  # depth-encoder compute: fp32 | bf16 (bfloat16 autocast, fp32 weights; 2x faster on CPUs with AMX)
