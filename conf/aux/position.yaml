# Auxiliary heads: human positions (SPEC §6, Table II +Pos).
# Schema: falcon/auxiliary/config.py (AuxConfig: beta_aux, hidden_size, ...); heads: falcon/auxiliary/registry.py.
heads: [position]  # registered names (falcon/auxiliary/registry.py)
