"""The navigation grid: occupancy from a mesh, navigable cells, geodesic distances and paths."""
