# Auxiliary heads: human future trajectories (SPEC §6, Table II +Traj).
# Schema: falcon/auxiliary/config.py (AuxConfig: beta_aux, hidden_size, ...); heads: falcon/auxiliary/registry.py.
heads: [trajectory]  # registered names (falcon/auxiliary/registry.py)
