# Auxiliary heads: human count (SPEC §6, Table II +Count).
# Schema: falcon/trainer/config.py (AuxConfig); heads: falcon/modules/aux_heads.py; losses: falcon/losses/aux_*.py.
heads: [count]  # any of count | position | trajectory (SPM, SPEC §6) | risk | compass (Proximity-Aware, SPEC §9)
beta_aux: 0.1  # β_aux in L_total = β_main·L_main + β_aux·L_aux (SPEC §6)
hidden_size: 128  # LSTM / MLP width inside each head
num_heads: 4  # attention heads inside each head (must divide hidden_size)
num_sectors: 8  # sectors of the social compass (compass head only)
loss_kwargs: {}  # per-head loss options; on the command line: +aux.loss_kwargs.risk.risk_distance=1.5
