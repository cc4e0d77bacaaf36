"""The PointNav starts shipped with the package: ``pretrained:NAME`` names one.

Each start is two files in this folder: ``NAME.pt``, a policy-only checkpoint
(:mod:`falcon.checkpoints`, read with ``torch.load(weights_only=True)``), and
``NAME.json``, its card: how it was made (``command``, ``commit``, ``frames``,
``wall_seconds``, ``machine``, ``date``) and what it scores (``val``), plus
the fields a run is matched on: ``model`` (the policy variant), ``resolution``
(the depth image side it was trained at) and, when the variant was changed,
``overrides`` (the run's ``model.overrides``; absent = none).

``init_from=pretrained:NAME`` and ``falcon-eval policy=pretrained:NAME`` read
them; ``init_from=pretrained:auto`` (the SocialNav ablations' default) picks
the start whose ``model`` and ``resolution`` are the run's, or none. A card may
name older starts it ``supersedes`` (a list of names): ``auto`` then passes
over them, and they stay shipped for the results made from them
(``pretrained:NAME`` still loads them).

>>> from falcon import pretrained
>>> pretrained.is_pretrained("pretrained:auto"), pretrained.is_pretrained("runs/x/policy_final.pt")
(True, False)
"""

from __future__ import annotations

import json
from pathlib import Path

from falcon.errors import FalconInputError

PREFIX = "pretrained:"
AUTO = "auto"  # pretrained:auto — the start that matches the run's model and resolution
FOLDER = Path(__file__).resolve().parent
CARD_FIELDS = ("name", "model", "resolution", "command", "commit", "frames", "wall_seconds", "machine", "date", "val")


def is_pretrained(spec: object) -> bool:
    """True for a ``pretrained:...`` string."""
    return isinstance(spec, str) and spec.startswith(PREFIX)


def name_of(spec: str) -> str:
    """``pretrained:NAME`` -> ``NAME``."""
    return spec[len(PREFIX):]


def names(folder: Path | None = None) -> list[str]:
    """The shipped starts: every ``NAME.json`` card with its ``NAME.pt`` beside it, sorted."""
    folder = folder or FOLDER
    return sorted(p.stem for p in folder.glob("*.json") if p.with_suffix(".pt").is_file())


def card(name: str, folder: Path | None = None, *, field: str = "init_from") -> dict:
    """The card of start ``name``; an unknown name or a malformed card is one :class:`FalconInputError` line."""
    if name not in names(folder):
        accepted = ", ".join(f"{PREFIX}{n}" for n in names(folder)) or "(none shipped)"
        if field == "init_from":
            accepted += f" or {PREFIX}{AUTO}"
        raise FalconInputError(f"no shipped start {name!r}; accepted: {accepted}", path=f"{PREFIX}{name}", field=field)
    path = (folder or FOLDER) / f"{name}.json"
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise FalconInputError(f"unreadable card ({err})", path=path) from None
    missing = [k for k in CARD_FIELDS if not isinstance(data, dict) or k not in data]
    if missing:
        raise FalconInputError(f"card lacks {missing}; a card holds {list(CARD_FIELDS)}", path=path, field=missing[0])
    older = data.get("supersedes", [])
    if not (isinstance(older, list) and all(isinstance(n, str) for n in older)):
        raise FalconInputError(f"invalid value {older!r}; accepted: a list of start names", path=path,
                               field="supersedes")
    return data


def checkpoint_path(spec: str, folder: Path | None = None, *, field: str = "policy") -> Path:
    """The policy checkpoint of ``pretrained:NAME`` (its card checked first)."""
    name = name_of(spec)
    card(name, folder, field=field)
    return (folder or FOLDER) / f"{name}.pt"


def shape(c: dict) -> tuple[str, int, dict]:
    """What a card's policy must share with a run to start it: (model, resolution, model overrides)."""
    return str(c["model"]), int(c["resolution"]), dict(c.get("overrides") or {})


def describe(model: str, resolution: int, overrides: dict | None = None) -> str:
    """``model tiny at 64x64`` (+ its overrides), the words of the mismatch line."""
    extra = f" with overrides {dict(overrides)}" if overrides else ""
    return f"model {model}{extra} at {resolution}x{resolution} depth"


def matching(model: str, resolution: int, overrides: dict | None = None, folder: Path | None = None) -> str | None:
    """The start of this ``model`` variant, ``resolution`` and overrides, or None.

    Of several, those no other matching card ``supersedes``; of those, the first by name.
    """
    want = (str(model), int(resolution), dict(overrides or {}))
    found = {name: card(name, folder) for name in names(folder)}
    found = {name: c for name, c in found.items() if shape(c) == want}
    superseded = {old for c in found.values() for old in c.get("supersedes") or ()}
    return next((name for name in sorted(found) if name not in superseded), None)


def resolve(spec: str, model: str, resolution: int, overrides: dict | None = None, *, field: str = "init_from",
            folder: Path | None = None) -> tuple[str | None, Path | None]:
    """``pretrained:NAME`` or ``pretrained:auto`` for a run of ``model`` at ``resolution`` -> (name, checkpoint).

    ``auto`` with no matching start gives ``(None, None)``. A named start of
    another model or resolution is one :class:`FalconInputError` line naming both shapes.
    """
    folder = folder or FOLDER
    name = name_of(spec)
    if name == AUTO:
        found = matching(model, resolution, overrides, folder)
        return (found, folder / f"{found}.pt") if found else (None, None)
    have = shape(card(name, folder, field=field))
    if have != (str(model), int(resolution), dict(overrides or {})):
        raise FalconInputError(
            f"start {name!r} is {describe(*have)}, but this run is {describe(model, resolution, overrides)}; pick a "
            f"start of the same shape ({', '.join(names(folder))}), set model= and env.resolution= to the start's, "
            f"or {PREFIX}{AUTO}", path=spec, field=field)
    return name, folder / f"{name}.pt"
