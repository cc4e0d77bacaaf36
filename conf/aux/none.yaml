# Auxiliary heads: none (PointNav and SCP-only runs): the schema's default (falcon/auxiliary/config.py AuxConfig).
# Heads are registered in falcon/auxiliary/registry.py; loss options: +aux.loss_kwargs.risk.risk_distance=1.5
