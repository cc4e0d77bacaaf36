"""The TorchRL environment on the simulator core (:mod:`falcon.sim`), its reward transforms and the gymnasium wrapper.

The gymnasium id ``falcon/SocialNav-v0`` is registered on ``import falcon``
(:mod:`falcon.gym_registration`); importing this package registers it too,
for code written before that (the entry point is imported only when
``gymnasium.make`` is called).
"""

from falcon.gym_registration import register as _register

_register()
