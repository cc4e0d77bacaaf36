"""Simulator core (arrays only) and the TorchRL environment built on it.

Importing this package registers the gymnasium id ``falcon/SocialNav-v0``
(the entry point is imported only when ``gymnasium.make`` is called).
"""

import gymnasium as _gym

if "falcon/SocialNav-v0" not in _gym.registry:
    _gym.register(id="falcon/SocialNav-v0", entry_point="falcon.envs.gym_env:SocialNavGymEnv")
