"""The Hydra configs, installed as the package ``falcon.conf`` (``pkg://falcon.conf``; see pyproject.toml)."""
