"""Auxiliary heads as plug-ins: their config schema (:mod:`~falcon.auxiliary.config`) and their one registry (:mod:`~falcon.auxiliary.registry`)."""
