# Policy network (SPEC §5): the release's mini: GroupNorm ResNet-18, 32 base planes, hidden 128.
# The schema's default variant (falcon/trainer/config.py ModelConfig; sizes: falcon/modules/variants.py):
# this option changes nothing. Other sizes: +model.overrides.hidden_size=256; bf16 encoder: model.precision=bf16.
