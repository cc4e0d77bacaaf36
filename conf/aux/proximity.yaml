# Auxiliary heads: risk estimation and social compass (the Proximity-Aware baseline, SPEC §9).
# Schema: falcon/auxiliary/config.py (AuxConfig: num_sectors, ...); heads: falcon/auxiliary/registry.py.
heads: [risk, compass]  # registered names (falcon/auxiliary/registry.py)
