"""Falcon on TorchRL: future-aware social navigation.

Import name ``falcon``; distribution name ``falcon-socialnav`` (unrelated to the
``falcon`` web framework on PyPI).

``import falcon`` registers the gymnasium id ``falcon/SocialNav-v0`` without
importing gymnasium (:mod:`falcon.gym_registration`): ``gymnasium.make`` finds
it whichever of the two was imported first.
"""

from falcon.gym_registration import register_when_gymnasium_loads as _register_gym_ids

__version__ = "0.1.0"

_register_gym_ids()
