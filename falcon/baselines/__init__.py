"""Oracle baselines (A*, ORCA) with the same tensordict interface as learned policies."""
