# The SocialNav env (SPEC §1-§3); schema and checks: falcon/envs/config.py (EnvConfig).
dataset: social-proc-home  # built-in dataset name (social-proc-home | social-proc-hall) or a *.json.gz episode file
split: train  # dataset split: train | val | test
scenes_dir: null  # folder the episode file's scene_id paths are relative to (episode files only)
data_dir: null  # cache of the built-in datasets (null: $FALCON_DATA_DIR or ~/.cache/falcon-socialnav)
num_envs: 16  # B, sub-environments stepped together in one batched env
resolution: 128  # depth image side, pixels (the paper 256)
max_steps: 500  # steps before an episode is truncated
dt: 0.25  # seconds of simulated time per step
success_distance: 0.2  # metres (geodesic) within which STOP succeeds
humans: true  # false: no humans (PointNav pretraining)
max_humans: 6  # M, human slots in the privileged tensors
future_horizon: 5  # H, steps of time-indexed human futures
end_on_human_collision: true  # end the episode when the robot touches a human
humans_avoid_robot: false  # humans treat the robot as an ORCA agent
env_reward: zero  # the env's own reward: zero (the reward transforms add every term)
pointnav_progress: 1.5  # β_d per metre of geodesic progress (env_reward=pointnav only; training uses reward/)
pointnav_slack: 0.002  # r_slack per step (env_reward=pointnav only)
pointnav_success: 10.0  # β_succ on success (env_reward=pointnav only)
episode_order: random  # random (training) | sequential (evaluation: each episode once, in order)
psc_distance: 1.0  # metres; PSC counts steps with every human at least this far
renderer_threads: null  # depth ray-casting threads (null: all cores; in collection workers, each worker's share of them)
render_terminal: false  # render the last frame of terminated episodes too (no policy or value reads it; costs ~25% at a random policy)
renderer_backend: embree  # depth renderer: embree (pip-only ray casting) | gl (moderngl + EGL rasterisation, faster)
extra: {}  # dataset options (falcon/sim/episodes/datasets.py DatasetOptions); on the command line: +env.extra.num_scenes=4
