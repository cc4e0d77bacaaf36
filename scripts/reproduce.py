"""The paper's Tables I and II on this machine, resumable: baselines, the sweep, RESULTS.md (README).

    pip install -e '.[repro]'
    python scripts/reproduce.py                 # all three steps; run it again to continue an interrupted sweep
    python scripts/reproduce.py --only report   # re-render RESULTS.md's tables and docs/repro_curves.png

1. ``baselines``: A*, ORCA and the shipped start (what every row fine-tunes) scored once on every episode of
   social-proc-home/test and social-proc-hall/test (seed 0, the crowds every learned run meets) into
   ``results/baselines/<astar|orca|start>/<dataset>_<split>/``; a folder already there is kept.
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
BASELINES = {"astar": "astar", "orca": "orca", "start": "pretrained:tiny-64"}  # folder -> falcon-eval policy=



def baselines(results: Path) -> None:
    for folder, policy in BASELINES.items():
        for entry in TEST_SETS:
            dataset, _, split = entry.rpartition("/")
            out = results / "baselines" / folder / eval_folder_name(entry)
            if (out / SUMMARY_FILE).is_file():
                print(f"{policy} on {entry}: already in {out}")
                continue
            argv = [f"policy={policy}", f"dataset={dataset}", f"split={split}", "seed=0", f"out={out}"]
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
