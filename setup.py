"""The one build setting pyproject.toml cannot hold: conf/ stays at the repository root and ships as ``falcon.conf``.

Hydra reads it as ``pkg://falcon.conf`` (falcon/cli/train.py), in a wheel and an editable install alike. Every
other setting is in pyproject.toml; packages are found, so a new sub-package needs no edit.
"""

from setuptools import find_packages, setup

setup(packages=[*find_packages(include=["falcon", "falcon.*"]), "falcon.conf"], package_dir={"falcon.conf": "conf"})
