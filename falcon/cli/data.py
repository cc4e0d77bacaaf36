"""``falcon-data``: scene, episode and dataset tools.

Each subcommand lives in its own module under ``falcon/cli/`` that defines
``register(subparsers)``; it adds its parser and sets ``func`` to a callable
taking the parsed args and returning an exit code.
"""

from __future__ import annotations

import argparse

from falcon.cli import subcommands

# Modules that contribute subcommands, in the order they appear in --help.
SUBCOMMAND_MODULES: list[str] = [
    "falcon.cli.data_scenes",
    "falcon.cli.data_episodes",
    "falcon.cli.data_crowd",
    "falcon.cli.data_render",
]


def build_parser() -> argparse.ArgumentParser:
    return subcommands.build_parser("falcon-data", "Scenes, episodes and datasets for Falcon.", SUBCOMMAND_MODULES)


def main(argv: list[str] | None = None) -> int:
    """Console entry point (``falcon-data = falcon.cli.data:main``)."""
    return subcommands.run(build_parser(), argv)


if __name__ == "__main__":
    raise SystemExit(main())
