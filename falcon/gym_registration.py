"""The gymnasium id ``falcon/SocialNav-v0``, registered on ``import falcon`` without importing gymnasium.

``import falcon`` runs first for every submodule, and the simulator core must
not pull in gymnasium (or torch). So :func:`register_when_gymnasium_loads`
registers at once when gymnasium is already imported, and otherwise leaves a
one-shot finder on ``sys.meta_path`` that registers right after gymnasium's
own import finishes (gymnasium 1.x has no plugin entry points to use instead).
The registration is a string entry point: nothing heavy is imported until
``gymnasium.make``. Code that never imports falcon can name the module in the
id: ``gymnasium.make("falcon:falcon/SocialNav-v0")``.
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import logging
import sys

log = logging.getLogger(__name__)

ENV_ID = "falcon/SocialNav-v0"
ENTRY_POINT = "falcon.envs.gym_env:SocialNavGymEnv"


def register() -> None:
    """Register :data:`ENV_ID` with gymnasium (imports gymnasium; idempotent)."""
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point=ENTRY_POINT)


def register_when_gymnasium_loads() -> None:
    """Register now if gymnasium is imported, else as soon as it is (see the module doc)."""
    if "gymnasium" in sys.modules:
        register()
    elif not any(isinstance(f, _RegisterAfterImport) for f in sys.meta_path):
        sys.meta_path.insert(0, _RegisterAfterImport())


class _RegisterAfterImport(importlib.abc.MetaPathFinder):
    """Finds ``gymnasium`` with the other finders and wraps its loader to :func:`register` after it runs."""

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium":
            return None
        sys.meta_path.remove(self)  # one shot; and the lookup below must not come back here
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.loader is not None:
            spec.loader = _RegisteringLoader(spec.loader)
        return spec


class _RegisteringLoader(importlib.abc.Loader):
    """gymnasium's own loader, plus :func:`register` once the module has executed."""

    def __init__(self, loader):
        self._loader = loader

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module) -> None:
        self._loader.exec_module(module)
        try:
            register()
        except Exception:  # gymnasium itself imported fine: a failed registration must not break it
            log.warning("could not register %s with gymnasium", ENV_ID, exc_info=True)

    def __getattr__(self, name):  # get_resource_reader, is_package, ...: gymnasium's loader answers
        return getattr(self._loader, name)
