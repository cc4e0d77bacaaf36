"""Run every ``benchmarks/bench_*.py`` and write BENCHMARKS.md.

Each benchmark module defines ``run(quick: bool) -> str`` returning a markdown
section (starting with a ``## `` title). Usage::

    python -m benchmarks.run_all            # full runs, rewrites BENCHMARKS.md
    python -m benchmarks.run_all --quick    # short runs (smoke), same file
    python -m benchmarks.run_all --only navgrid orca
"""

from __future__ import annotations

import argparse
import datetime
import importlib
import sys
from pathlib import Path

from benchmarks.common import machine_info
from falcon.atomic import write_text

HERE = Path(__file__).resolve().parent


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short runs, for a smoke check")
    parser.add_argument("--only", nargs="*", default=None, help="names after bench_ to run")
    parser.add_argument("--out", default=str(HERE.parent / "BENCHMARKS.md"))
    args = parser.parse_args(argv)
    names = sorted(p.stem[len("bench_"):] for p in HERE.glob("bench_*.py"))
    if args.only:
        unknown = set(args.only) - set(names)
        if unknown:
            parser.error(f"unknown benchmark(s) {sorted(unknown)}; available: {names}")
        names = [n for n in names if n in args.only]
    out = Path(args.out)
    sections = _existing_sections(out)
    for name in names:
        print(f"[benchmarks] running {name} ...", file=sys.stderr, flush=True)
        module = importlib.import_module(f"benchmarks.bench_{name}")
        text = module.run(quick=args.quick).strip()
        stamp = f"_{datetime.date.today().isoformat()}, {machine_info()}{', quick' if args.quick else ''}._"
        sections[name] = f"{text}\n\n{stamp}\n"
        _write(out, sections)  # after each benchmark: one that fails later keeps the ones before it
        print(f"[benchmarks] wrote {name} to {out}", file=sys.stderr, flush=True)
    return 0


def _write(out: Path, sections: dict[str, str]) -> None:
    body = "# Benchmarks\n\nWritten by `python -m benchmarks.run_all`; each section names its date and machine. Timings are medians; each compares against a baseline measured in the same run.\n\n"
    # kept sections are stripped, so re-running one benchmark does not pile up blank lines between the others
    body += "\n".join(f"<!-- bench:{n} -->\n{sections[n].strip()}\n" for n in sorted(sections))
    write_text(out, body)


def _existing_sections(path: Path) -> dict[str, str]:
    """Sections already in the file, so running one benchmark keeps the others."""
    if not path.exists():
        return {}
    sections: dict[str, str] = {}
    current = None
    for line in path.read_text().splitlines(keepends=True):
        if line.startswith("<!-- bench:") and line.rstrip().endswith("-->"):
            current = line.strip()[len("<!-- bench:"):-len("-->")].strip()
            sections[current] = ""
        elif current is not None:
            sections[current] += line
    return sections


if __name__ == "__main__":
    raise SystemExit(main())
