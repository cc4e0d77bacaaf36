"""The humans: ORCA (RVO2) velocities, obstacle polygons, the batched crowd and its size rule."""
