# R_pointnav only (SPEC §4): the social-compliance penalties (SCP) off.
# Schema and the other weights: falcon/envs/transforms/reward_config.py (RewardConfig).
beta_static_collision: 0.0  # off: no collision penalty
beta_human_collision: 0.0  # off: no collision penalty
beta_proximity: 0.0  # off: no proximity penalty
beta_trajectory: 0.0  # off: no trajectory-obstruction penalty
