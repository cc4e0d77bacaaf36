"""The TorchRL environment on the simulator core (:mod:`falcon.sim`), its reward transforms and the gymnasium wrapper.

Importing this package registers the gymnasium id ``falcon/SocialNav-v0``
(the entry point is imported only when ``gymnasium.make`` is called).
"""

import gymnasium as _gym

if "falcon/SocialNav-v0" not in _gym.registry:
    _gym.register(id="falcon/SocialNav-v0", entry_point="falcon.envs.gym_env:SocialNavGymEnv")
