# Auxiliary heads: all three SPM heads (SPEC §6, Table II Count+Pos+Traj and Falcon).
# Schema: falcon/auxiliary/config.py (AuxConfig: beta_aux, hidden_size, ...); heads: falcon/auxiliary/registry.py.
heads: [count, position, trajectory]  # registered names (falcon/auxiliary/registry.py)
