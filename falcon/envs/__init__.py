"""Simulator core (arrays only) and the TorchRL environment built on it."""
