"""Learning curves from a run's saved policies: validation success and SPL against frames and wall time.

A training run keeps ``checkpoints/policy_UUUUUU.pt`` every ``checkpoint_every``
updates and one ``metrics.jsonl`` row per update. :func:`run_checkpoints` pairs
each saved policy with the frames trained so far and the wall seconds spent
(the sum of each update's ``frames / fps/total``, so it is the run's own time,
not the files' dates); :func:`plot_curves` draws the scores of those policies
(``falcon-eval`` summaries, one per checkpoint) for one or more runs side by side.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from falcon.atomic import write_bytes as atomic_write_bytes  # noqa: E402
from falcon.checkpoints import POLICY_FILE  # noqa: E402
from falcon.errors import FalconInputError  # noqa: E402
from falcon.runfiles import read_metrics, training_seconds  # noqa: E402


@dataclass(frozen=True)
class SavedPolicy:
    """One saved policy of a run: where, after how many updates and frames, and after how much training time."""

    path: Path
    update: int
    frames: int
    wall_seconds: float


def run_checkpoints(run_dir: str | Path) -> list[SavedPolicy]:
    """The run's ``policy_UUUUUU.pt`` files in update order, with their frames and training seconds."""
    run_dir = Path(run_dir)
    metrics = run_dir / "metrics.jsonl"
    if not metrics.is_file():
        raise FalconInputError("no metrics.jsonl: not a training run folder", path=run_dir)
    rows = read_metrics(metrics)
    frames_at = {int(row["update"]): int(row["frames"]) for row in rows}
    wall_at = {int(row["update"]): seconds for row, seconds in zip(rows, training_seconds(rows))}
    out = []
    for path in sorted((run_dir / "checkpoints").glob("policy_*.pt")):
        match = POLICY_FILE.match(path.name)
        if match and int(match.group(1)) in frames_at:
            update = int(match.group(1))
            out.append(SavedPolicy(path, update, frames_at[update], wall_at[update]))
    return out


def plot_curves(series: dict[str, list[tuple[SavedPolicy, dict]]], title: str) -> bytes:
    """PNG bytes: success and SPL (%) against frames (top) and training minutes (bottom), one line per run.

    ``series`` maps a run's label to its (saved policy, ``falcon-eval`` metrics means) pairs.
    """
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5), sharey=True, layout="constrained")
    for label, points in series.items():
        points = sorted(points, key=lambda p: p[0].frames)
        frames = [p.frames / 1e6 for p, _ in points]
        minutes = [p.wall_seconds / 60 for p, _ in points]
        for col, metric in enumerate(("success", "spl")):
            values = [100 * m[metric] for _, m in points]
            axes[0, col].plot(frames, values, marker="o", ms=3, label=label)
            axes[1, col].plot(minutes, values, marker="o", ms=3, label=label)
    for col, metric in enumerate(("Success (%)", "SPL (%)")):
        axes[0, col].set(xlabel="training frames (M)", ylabel=metric)
        axes[1, col].set(xlabel="training time (min)", ylabel=metric)
    for ax in axes.flat:
        ax.grid(alpha=0.3)
        ax.set_ylim(0, 100)
    fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="outside lower center", ncol=2, fontsize=8,
               frameon=False)  # below the panels: it hides no curve
    fig.suptitle(title, fontsize=10)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def write_curves(path: str | Path, series: dict, title: str) -> Path:
    """:func:`plot_curves` written atomically to ``path``."""
    return atomic_write_bytes(path, plot_curves(series, title))
