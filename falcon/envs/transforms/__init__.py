"""Reward-term transforms: one TorchRL ``Transform`` per term of SPEC §4."""
