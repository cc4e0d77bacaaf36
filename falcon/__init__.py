"""Falcon on TorchRL: future-aware social navigation.

Import name ``falcon``; distribution name ``falcon-socialnav`` (unrelated to the
``falcon`` web framework on PyPI).
"""

__version__ = "0.1.0"
