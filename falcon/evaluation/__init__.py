"""Evaluation: run every episode of a split once, score it (SPEC §8), write and summarise the results."""
