# The SocialNav env (SPEC §1-§3) as its schema defines it: every key, default and check in
# falcon/envs/config.py (EnvConfig: dataset, split, env_reward, ...) and falcon/sim/config.py (SimConfig: num_envs,
# resolution, max_steps, humans, ...). This option changes nothing; a run changes a key with env.KEY=VALUE,
# dataset options with +env.extra.num_scenes=4 (falcon/sim/episodes/datasets.py DatasetOptions).
