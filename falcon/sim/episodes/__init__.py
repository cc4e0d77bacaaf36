"""Episodes: the Habitat PointNav-v1 episode files, the episode sampler and the built-in datasets."""
