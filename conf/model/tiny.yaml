# Policy network (SPEC §5): a 3-conv CNN, hidden 64: fast CPU runs and tests.
# Schema: falcon/trainer/config.py (ModelConfig); sizes: falcon/modules/variants.py.
variant: tiny  # tiny | falcon_mini | falcon
