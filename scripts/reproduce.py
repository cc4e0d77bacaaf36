"""The paper's Tables I and II on this machine, resumable: baselines, the sweep, RESULTS.md (README).

    pip install -e '.[repro]'
    python scripts/reproduce.py                 # all three steps; run it again to continue an interrupted sweep
    python scripts/reproduce.py --only report   # re-render RESULTS.md's tables and docs/repro_curves.png

1. ``baselines``: A*, ORCA and the shipped start (what every row fine-tunes) scored once on every episode of
   social-proc-home/test and social-proc-hall/test (seed 0, the crowds every learned run meets) into
   ``results/baselines/<folder>/<dataset>_<split>/`` (folders: :data:`BASELINES`, which also scores A* and
   ORCA among humans who see the robot); a folder already there is kept.
2. ``sweep``: ``falcon-train -m repro=table2`` (conf/repro/table2.yaml: every row x 3 training seeds, two
   runs side by side; a finished run is skipped, an interrupted one resumes).
3. ``report``: ``falcon-report repro results --write RESULTS.md``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from falcon.cli.eval import parse_overrides, run
from falcon.cli.train_export import eval_folder_name, gzip_episodes
from falcon.runfiles import SUMMARY_FILE

TEST_SETS = ("social-proc-home/test", "social-proc-hall/test")
# folder -> falcon-eval arguments: the oracles and the start as the paper runs them (humans blind to the robot),
# and the oracles again with humans who see the robot and yield to it ([humans], env.humans_see_robot=orca).
BASELINES = {
    "astar": ["policy=astar"],
    "orca": ["policy=orca"],
    "start": ["policy=pretrained:tiny-64"],
    "astar_humans_see_robot": ["policy=astar", "env.humans_see_robot=orca"],
    "orca_humans_see_robot": ["policy=orca", "env.humans_see_robot=orca"],
}



def baselines(results: Path) -> None:
    for folder, args in BASELINES.items():
        for entry in TEST_SETS:
            dataset, _, split = entry.rpartition("/")
            out = results / "baselines" / folder / eval_folder_name(entry)
            if (out / SUMMARY_FILE).is_file():
                print(f"{' '.join(args)} on {entry}: already in {out}")
                continue
            argv = [*args, f"dataset={dataset}", f"split={split}", "seed=0", f"out={out}"]
            run(parse_overrides(argv), argv)
            gzip_episodes(out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--only", choices=("baselines", "sweep", "report"), default=None)
    args = p.parse_args(argv)
    results = Path("results")  # conf/repro/table2.yaml's export.dir is below it
    if args.only in (None, "baselines"):
        baselines(results)
    if args.only in (None, "sweep"):
        done = subprocess.run(["falcon-train", "-m", "repro=table2"])
        if done.returncode != 0:
            return done.returncode
    if args.only in (None, "report"):
        return subprocess.run(["falcon-report", "repro", str(results), "--write", "RESULTS.md"]).returncode
    return 0


if __name__ == "__main__":
    sys.exit(main())
