# R_pointnav only (SPEC §4): the social-compliance penalties (SCP) are off.
# Schema: falcon/envs/transforms/stack.py (RewardConfig).
beta_distance: 1.5  # per metre of geodesic progress (-β_d·Δd)
slack: 0.002  # constant cost per step
beta_success: 10.0  # bonus on success
beta_static_collision: 0.0  # off: no collision penalty
beta_human_collision: 0.0  # off: no collision penalty
beta_proximity: 0.0  # off: no proximity penalty
proximity_radius: 2.0  # metres (unused while beta_proximity is 0)
proximity_sigma: 2.0  # metres (unused while beta_proximity is 0)
beta_trajectory: 0.0  # off: no trajectory-obstruction penalty
trajectory_threshold: 0.05  # metres (unused while beta_trajectory is 0)
goal_cancel_distance: 2.0  # metres (unused while the penalties are 0)
