"""Copies a trained PointNav policy into falcon/pretrained/ as a shipped start, with its card.

    python scripts/ship_start.py outputs/pointnav_imitation/seed0/checkpoints/policy_000998.pt tiny-64 \
        --val outputs/eval/tiny-64_val/summary.json --test outputs/eval/tiny-64_test/summary.json \
        --machine "2-core x86_64 CPU, no GPU (load: ...)" --note "..."

The card (``NAME.json``) records what ``init_from=pretrained:NAME`` needs to
match a run (``model``, ``resolution``, ``overrides``) and how the start was
made: the training command (from the run folder's Hydra overrides), the
commit, the frames and training seconds at that checkpoint, the machine and
date, and the ``falcon-eval`` metrics of the summaries given (``val``: the
human-free validation split; ``test``: with humans); ``--supersedes`` names
older starts ``pretrained:auto`` should pass over for this one. Both files are written
atomically; the checkpoint keeps only the policy (:mod:`falcon.checkpoints`).
"""

from __future__ import annotations

import argparse
import datetime
import json
import subprocess
import sys
from pathlib import Path

import yaml

from falcon import pretrained
from falcon.atomic import torch_save, write_text
from falcon.checkpoints import load_policy_checkpoint
from falcon.reporting.checkpoint_curves import run_checkpoints

MAX_BYTES = 20 * 2**20  # the limit per shipped checkpoint


def _metrics(summary_path: str | None) -> dict:
    if summary_path is None:
        return {}
    s = json.loads(Path(summary_path).read_text())
    m, meta = s["metrics"], s["meta"]
    return {"dataset": meta["dataset"], "split": meta["split"], "humans": meta["humans"], "actions": meta.get("actions"),
            "seed": meta["seed"], "episodes": m["success"]["n"],
            **{k: round(float(m[k]["mean"]), 4) for k in ("success", "spl", "stl", "psc", "h_coll")},
            "command": meta.get("command")}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoint", help="a policy_UUUUUU.pt of a training run folder")
    p.add_argument("name", help="the start's name (pretrained:NAME)")
    p.add_argument("--val", help="falcon-eval summary.json on social-proc-home/val, human-free")
    p.add_argument("--test", help="falcon-eval summary.json on social-proc-home/test, with humans")
    p.add_argument("--machine", required=True, help="the machine it was trained on, in words (with the load)")
    p.add_argument("--note", default="", help="anything a user should know")
    p.add_argument("--supersedes", nargs="*", default=[], metavar="NAME",
                   help="shipped starts this one replaces as pretrained:auto's pick (they stay loadable by name)")
    args = p.parse_args(argv)
    ckpt = Path(args.checkpoint)
    run_dir = ckpt.resolve().parent.parent
    saved = {s.path.name: s for s in run_checkpoints(run_dir)}[ckpt.name]
    payload = load_policy_checkpoint(ckpt)
    hydra = yaml.safe_load((run_dir / ".hydra" / "config.yaml").read_text())
    overrides = yaml.safe_load((run_dir / ".hydra" / "overrides.yaml").read_text())
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    payload["meta"] = {**payload.get("meta", {}), "name": f"PointNav start ({args.name})", "start": args.name}
    card = {
        "name": args.name,
        "model": hydra["model"]["variant"],
        "resolution": int(hydra["env"]["resolution"]),
        "overrides": dict(hydra["model"].get("overrides") or {}),
        "command": "falcon-train " + " ".join(overrides),
        "checkpoint": f"{ckpt.name} (update {saved.update})",
        "commit": commit,
        "frames": saved.frames,
        "wall_seconds": round(saved.wall_seconds, 1),
        "machine": args.machine,
        "date": datetime.date.today().isoformat(),
        "val": _metrics(args.val),
        "test": _metrics(args.test),
        "note": args.note,
        **({"supersedes": list(args.supersedes)} if args.supersedes else {}),
    }
    target = pretrained.FOLDER / f"{args.name}.pt"
    torch_save(payload, target)
    size = target.stat().st_size
    if size > MAX_BYTES:
        target.unlink()
        sys.exit(f"ship_start: {target} would be {size} bytes, over the {MAX_BYTES}-byte limit")
    write_text(pretrained.FOLDER / f"{args.name}.json", json.dumps(card, indent=1) + "\n")
    for path in (target, pretrained.FOLDER / f"{args.name}.json"):
        path.chmod(0o644)  # package data: readable by every user of an installed copy (atomic writes make 0600)
    print(f"wrote {target} ({target.stat().st_size} bytes) and {args.name}.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
