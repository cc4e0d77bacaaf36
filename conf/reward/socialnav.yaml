# R_socialnav = R_pointnav - (r_coll + r_prox + r_traj), SPEC §4 (the authors' weights).
# Schema: falcon/envs/transforms/stack.py (RewardConfig); 0.0 switches a term off.
beta_distance: 1.5  # per metre of geodesic progress (-β_d·Δd)
slack: 0.002  # constant cost per step
beta_success: 10.0  # bonus on success
beta_static_collision: 0.005  # per step whose forward move slid along an obstacle
beta_human_collision: 0.015  # per step touching a human
beta_proximity: 0.003  # per human closer than proximity_radius, times exp(-d/σ)
proximity_radius: 2.0  # metres, centre to centre
proximity_sigma: 2.0  # metres, σ of exp(-d/σ)
beta_trajectory: 0.0005  # β_traj, divided by (k+1) for the future step k = 1..H
trajectory_threshold: 0.05  # metres: the robot obstructs a future point closer than this
goal_cancel_distance: 2.0  # metres (geodesic): no proximity / trajectory penalty this close to the goal
