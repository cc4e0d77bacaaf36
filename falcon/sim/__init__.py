"""The simulator core: scenes, navigation, the ORCA crowd, the depth camera, episodes and the batched simulator.

Arrays only (numpy, numba, trimesh, scipy): nothing here imports torch,
gymnasium or any package above it (``tests/test_import_rules.py`` checks).

- :mod:`falcon.sim.scenes` — scene meshes, procedural layouts, top-down maps
- :mod:`falcon.sim.navigation` — occupancy, the navigation grid, geodesics
- :mod:`falcon.sim.crowd` — ORCA, obstacles, the humans
- :mod:`falcon.sim.camera` — camera rays, the depth renderer (embree, GL)
- :mod:`falcon.sim.episodes` — episode files, the episode sampler, built-in datasets
- :mod:`falcon.sim.simulator`, :mod:`~falcon.sim.robot`, :mod:`~falcon.sim.metrics`, :mod:`~falcon.sim.config`
"""
