"""``falcon-report``: tables and figures from training and evaluation runs.

Each subcommand lives in a module that defines ``register(subparsers)``; it
adds its parser and sets ``func`` to a callable taking the parsed args and
returning an exit code. Add a module to :data:`SUBCOMMAND_MODULES` to add a
subcommand::

    falcon-report ablation multirun/2026-12-13_10-00-00   # SPEC Table II + SPL curve
    falcon-report repro results --write RESULTS.md       # Tables I-II over training seeds (conf/repro/)
"""

from __future__ import annotations

import argparse

from falcon.cli import subcommands

# Modules that contribute subcommands, in the order they appear in --help.
SUBCOMMAND_MODULES: list[str] = [
    "falcon.reporting.ablation",
    "falcon.reporting.table",
    "falcon.reporting.plots",
    "falcon.reporting.repro",
]


def build_parser() -> argparse.ArgumentParser:
    return subcommands.build_parser("falcon-report", "Tables and figures from Falcon runs.", SUBCOMMAND_MODULES)


def main(argv: list[str] | None = None) -> int:
    """Console entry point (``falcon-report = falcon.cli.report:main``)."""
    return subcommands.run(build_parser(), argv)


if __name__ == "__main__":
    raise SystemExit(main())
