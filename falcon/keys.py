"""Tensordict key names: the public contract between env, transforms, modules and losses.

Shapes use ``B`` for the batch of sub-environments, ``M`` for the maximum number
of humans (6), ``H`` for the future horizon (5). Per-environment scalars are
shaped ``(B, 1)`` like ``reward`` and ``done``.

Policy inputs (the only keys the policy may read; ``env.sensors`` picks which of
DEPTH and LIDAR exist, OBSERVATION_KEYS being the default ``[depth]`` env's)
    DEPTH        (B, 1, h, w) float32 in [0, 1]; depth / max_depth, misses read 1.0
    LIDAR        (B, 1, N) float32 in [0, 1]; planar scan range / env.lidar_range, misses read 1.0
                 (beam k at 2πk/N rad counter-clockwise from the robot's heading)
    POINTGOAL    (B, 3) float32 [d, cos θ, sin θ] of the goal in the robot frame
    PREV_ACTION  env.action=discrete: (B,) int64 in [0, 4]: 0 at an episode start, else previous action + 1;
                 env.action=velocity: (B, 2) float32 [v m/s, ω rad/s], the previous clipped command, 0 at a start

Privileged state (reward transforms, aux targets, oracle baselines; never the policy)
    everything under PRIVILEGED, see the names below.

Per-episode metrics, written by the env at every step (running values); they are
final at the step where ``done`` is True.
"""

from __future__ import annotations

# --- policy inputs -----------------------------------------------------------------
DEPTH = "depth"
POINTGOAL = "pointgoal"
PREV_ACTION = "prev_action"
OBSERVATION_KEYS = (DEPTH, POINTGOAL, PREV_ACTION)
LIDAR = "lidar"
SENSOR_KEYS = (DEPTH, LIDAR)  # the sensors env.sensors chooses from, each its own observation key
POLICY_INPUT_KEYS = SENSOR_KEYS + (POINTGOAL, PREV_ACTION)  # every key a policy may read, whatever the sensors

ACTION = "action"  # env.action=discrete: (B,) int64 in 0..3; velocity: (B, 2) float32 [v, ω] (SimConfig.velocity_bounds)
IS_INIT = "is_init"

# --- privileged state --------------------------------------------------------------
PRIVILEGED = "privileged"
HUMAN_POS = (PRIVILEGED, "human_pos")  # (B, M, 2) robot frame, metres; 0 where absent
HUMAN_VEL = (PRIVILEGED, "human_vel")  # (B, M, 2) robot frame, m/s; 0 where absent
HUMAN_FUTURE = (PRIVILEGED, "human_future")  # (B, M, H, 2) robot frame, t+1..t+H
HUMAN_MASK = (PRIVILEGED, "human_mask")  # (B, M) bool, True where the human exists
HUMAN_COUNT = (PRIVILEGED, "human_count")  # (B, 1) int64, number of humans present
HUMAN_DIST = (PRIVILEGED, "human_dist")  # (B, M) centre distance robot-human, metres; read with mask
HUMAN_POS_WORLD = (PRIVILEGED, "human_pos_world")  # (B, M, 2) world frame
HUMAN_VEL_WORLD = (PRIVILEGED, "human_vel_world")  # (B, M, 2) world frame
GEODESIC_TO_GOAL = (PRIVILEGED, "geodesic_to_goal")  # (B, 1) metres, this step
GEODESIC_DELTA = (PRIVILEGED, "geodesic_delta")  # (B, 1) d_t - d_{t-1}, 0 at reset
DIST_TO_GOAL = (PRIVILEGED, "dist_to_goal")  # (B, 1) Euclidean metres
STATIC_COLLISION = (PRIVILEGED, "static_collision")  # (B, 1) bool, this step's forward slid
HUMAN_COLLISION = (PRIVILEGED, "human_collision")  # (B, 1) bool, this step touched a human
SUCCESS = (PRIVILEGED, "success")  # (B, 1) bool, STOP called within success distance now
ROBOT_POSE = (PRIVILEGED, "robot_pose")  # (B, 3) world x, y, yaw (rad, CCW from +x)
GOAL_WORLD = (PRIVILEGED, "goal_world")  # (B, 2) world frame
SCENE_INDEX = (PRIVILEGED, "scene_index")  # (B, 1) int64 index into env.scenes
EPISODE_INDEX = (PRIVILEGED, "episode_index")  # (B, 1) int64 index into env.episodes

# --- per-episode metrics (SPEC §8) ---------------------------------------------------
EPISODE_METRICS = "episode_metrics"
METRIC_NAMES = ("success", "spl", "stl", "psc", "h_coll", "path_length", "num_steps", "episode_index")

# --- reward terms (SPEC §4), each (B, 1), written by its transform ---------------------
REWARD = "reward"
REWARD_TERMS = "reward_terms"
R_POINTNAV = (REWARD_TERMS, "pointnav")
R_COLLISION = (REWARD_TERMS, "collision")
R_PROXIMITY = (REWARD_TERMS, "proximity")
R_TRAJECTORY = (REWARD_TERMS, "trajectory")
# episode totals so far (B, 1), written by the RewardSum transforms of falcon/envs/transforms/stack.py
EPISODE_REWARD = "episode_reward"
EPISODE_REWARD_TERMS = "episode_reward_terms"  # same leaf names as REWARD_TERMS

# --- policy outputs ------------------------------------------------------------------
LATENT = "latent"  # (B, hidden) δ_R, the recurrent core's output shared with aux heads
LOGITS = "logits"  # (B, A) discrete actions
LOC = "loc"  # (B, 2) velocity actions: the TanhNormal's pre-tanh mean
SCALE = "scale"  # (B, 2) velocity actions: its pre-tanh std
ACTION_LOG_PROB = "action_log_prob"
STATE_VALUE = "state_value"

# --- auxiliary head outputs ---------------------------------------------------------
AUX = "aux"
AUX_COUNT_LOGITS = (AUX, "count_logits")  # (B, M + 1)
AUX_HUMAN_POS = (AUX, "human_pos")  # (B, M, 2)
AUX_HUMAN_FUTURE = (AUX, "human_future")  # (B, M, H, 2)
AUX_RISK = (AUX, "risk")  # (B, 1)
AUX_COMPASS = (AUX, "compass")  # (B, S) per-sector proximity
