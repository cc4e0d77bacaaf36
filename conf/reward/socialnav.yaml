# R_socialnav = R_pointnav - (r_coll + r_prox + r_traj), SPEC §4: the schema's defaults are the authors' weights
# (falcon/envs/transforms/reward_config.py RewardConfig, every weight commented there); 0.0 switches a term off.
# This option changes nothing.
