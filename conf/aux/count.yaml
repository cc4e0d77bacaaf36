# Auxiliary heads: human count (SPEC §6, Table II +Count).
# Schema: falcon/auxiliary/config.py (AuxConfig: beta_aux, hidden_size, ...); heads: falcon/auxiliary/registry.py.
heads: [count]  # registered names (falcon/auxiliary/registry.py)
