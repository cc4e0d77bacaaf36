"""``falcon-train``'s command line checked before Hydra starts a run: one line per bad config, exit 2.

Hydra reports a bad override (``trainer.lrr=1``, ``model=nope``, ``trainer.lr=abc``,
a missing ``experiment=``) with a multi-line message and exit code 1, and only after
it has made the run's folder for a value the trainer then refuses.
:func:`check_command_line` composes the config first with Hydra's compose API,
against the same config module and structured schema, validates it with
:func:`falcon.trainer.config.validate_config` and probes that the run folder
(``hydra.run.dir``, with ``-m`` ``hydra.sweep.dir``) can be written; the first
problem becomes one :class:`~falcon.errors.FalconInputError` naming the key and
what it accepts.

With ``-m`` each value of each swept key is checked (with the first value of
the other swept keys): ``1 + sum(len(values) - 1)`` compositions, not the whole
product. Sweeps that are not lists (``interval(...)`` for an optimising sweeper)
and command lines that change the config source (``--config-path``,
``--config-name``, ``--config-dir``) or ask Hydra for help are left to Hydra.
"""

from __future__ import annotations

import argparse
import contextlib
import difflib
import io
import re
from collections.abc import Sequence
from pathlib import Path

from omegaconf import OmegaConf, open_dict
from omegaconf.errors import OmegaConfBaseException

from falcon.cli.out_folder import check_writable, remove_empty
from falcon.errors import FalconInputError

WHERE = "training config"  # the path= of every error here, as in falcon.trainer.config

# What a value node of the schema accepts, by OmegaConf node type.
_ACCEPTED = {"IntegerNode": "an integer", "FloatNode": "a number", "BooleanNode": "true | false",
             "StringNode": "a string", "BytesNode": "bytes", "PathNode": "a path"}
# Hydra flags that do not compose this app's config (or compose another one): left to Hydra.
_HYDRA_ONLY = ("help", "hydra_help", "version", "shell_completion", "info", "experimental_rerun",
               "config_path", "config_name", "config_dir")


def check_command_line(argv: Sequence[str], config_module: str, config_name: str = "config") -> None:
    """Compose (and unless ``--cfg`` validate) every run ``argv`` asks for; raise the first problem.

    ``config_module``: the package holding the configs (what ``hydra.main`` reads
    as ``pkg://config_module``). Raises :class:`FalconInputError` (one line).
    """
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    args = _hydra_args(argv)
    if args is None or any(getattr(args, name, None) for name in _HYDRA_ONLY):
        return
    multirun = args.multirun or any(o.replace(" ", "") == "hydra.mode=MULTIRUN" for o in args.overrides)
    with initialize_config_module(config_module=config_module, version_base="1.3"):
        loader = GlobalHydra.instance().config_loader()
        overrides = list(args.overrides)
        if multirun:
            overrides = _declared_sweeps(overrides, config_module) + overrides
        jobs = _jobs(overrides, loader) if multirun else [overrides]
        for overrides in jobs:
            try:
                cfg = compose(config_name, overrides=overrides, return_hydra_config=True)
            except Exception as err:  # noqa: BLE001 (Hydra and OmegaConf errors; others re-raised below)
                if not _is_config_error(err):
                    raise
                raise one_line_error(err, overrides, loader) from None
            if args.cfg is None:  # printing a config (--cfg job) does not judge its values
                key = "hydra.sweep.dir" if multirun else "hydra.run.dir"
                folder = _run_folder(cfg, key)
                with open_dict(cfg):
                    cfg.pop("hydra")
                _validate(cfg)
                if folder is not None:
                    remove_empty(check_writable(folder, field=key))  # probed, then removed: Hydra makes it


def _hydra_args(argv: Sequence[str]) -> argparse.Namespace | None:
    """``argv`` parsed with Hydra's own parser; None when it does not parse (Hydra then says why)."""
    try:
        from hydra._internal.utils import get_args_parser  # Hydra's own parser (private in 1.3)
    except ImportError:  # another Hydra: leave the checks to it
        return None
    parser = get_args_parser()
    parser.exit_on_error = False
    try:
        with contextlib.redirect_stderr(io.StringIO()):
            args, unknown = parser.parse_known_args(list(argv))
    except (argparse.ArgumentError, SystemExit):
        return None
    return None if unknown else args


def _declared_sweeps(overrides: list[str], config_module: str) -> list[str]:
    """``hydra.sweeper.params`` of the config files the overrides choose (``repro=table2``), as overrides.

    Hydra's basic sweeper takes them from the composed config; a key also
    swept on the command line is the command line's.
    """
    from importlib.resources import files

    root = Path(str(files(config_module)))
    given = {o.lstrip("+~").split("=", 1)[0] for o in overrides}
    declared: list[str] = []
    for override in overrides:
        group, _, option = override.lstrip("+").partition("=")
        path = root / group / f"{option}.yaml"
        if "," in option or "(" in option or not path.is_file():
            continue
        params = OmegaConf.select(OmegaConf.load(path), "hydra.sweeper.params") or {}
        declared += [f"{key}={value}" for key, value in params.items() if key not in given]
    return declared


def _jobs(overrides: list[str], loader=None) -> list[list[str]]:
    """The override lists that cover every value of every swept key (see the module doc)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.core.override_parser.types import Glob

    try:
        parsed = OverridesParser.create().parse_overrides(overrides)
    except Exception as err:  # noqa: BLE001
        if not _is_config_error(err):
            raise
        raise one_line_error(err, overrides, None) from None
    choices: list[list[str]] = []
    for override in parsed:
        key = override.get_key_element()
        if override.is_sweep_override():
            if not override.is_discrete_sweep():
                continue  # interval(...): the sweeper's business
            if isinstance(override.value(), Glob):  # glob(ablation/*): the group's options it matches
                if loader is None:
                    continue
                names = override.value().filter(loader.get_group_options(key.lstrip("+")))
                choices.append([f"{key}={name}" for name in names])
                continue
            choices.append([f"{key}={value}" for value in override.sweep_string_iterator()])
        else:
            choices.append([f"{key}={override.get_value_element_as_str()}"])
    choices = [c for c in choices if c]  # (a glob that matches nothing: Hydra says so)
    first = [c[0] for c in choices]
    jobs = [first]
    for i, values in enumerate(choices):
        jobs += [first[:i] + [value] + first[i + 1:] for value in values[1:]]
    return jobs


def _run_folder(cfg, key: str) -> Path | None:
    """The folder Hydra will make for the run (``key``: ``hydra.run.dir`` or ``hydra.sweep.dir``)."""
    try:
        folder = OmegaConf.select(cfg, key, throw_on_resolution_failure=True)
    except OmegaConfBaseException:  # ${hydra:...} resolves only inside a Hydra run: left to Hydra
        return None
    return Path(folder) if isinstance(folder, str) and folder else None


def _validate(cfg) -> None:
    from falcon.trainer.config import to_train_config, validate_config

    validate_config(to_train_config(cfg))


def _is_config_error(err: BaseException) -> bool:
    from hydra.errors import HydraException

    return isinstance(err, (HydraException, OmegaConfBaseException))


def one_line_error(err: BaseException, overrides: Sequence[str], loader) -> FalconInputError:
    """The :class:`FalconInputError` of a Hydra/OmegaConf composition error: the key and what it accepts."""
    from hydra.errors import MissingConfigException, OverrideParseException

    text = str(err)
    cause = err.__cause__
    if isinstance(err, OverrideParseException):
        return FalconInputError(f"cannot parse the override {err.override!r}: {_first_line(err.message)} "
                                "(grammar: https://hydra.cc/docs/advanced/override_grammar/basic/)", path=WHERE)
    if isinstance(err, MissingConfigException):
        return _unknown_choice(err, overrides, loader)
    match = re.match(r"You must specify '([^']+)'", text)
    if match:
        group = match.group(1)
        options = _group_options(loader, group)
        return FalconInputError(f"must be chosen: {group}=NAME with NAME one of {' | '.join(options)}",
                                path=WHERE, field=group)
    match = re.match(r"Ambiguous value for argument '([^']+)'", text)
    if match:
        return FalconInputError(f"{match.group(1)!r} holds a comma: sweep its values with -m (falcon-train -m ...), "
                                "write a list as key=[a,b], or quote a string as key='a,b'", path=WHERE)
    if isinstance(cause, OmegaConfBaseException) and getattr(cause, "full_key", None):
        if text.startswith("Could not override"):
            return _unknown_key(cause)
        return _bad_value(cause, text)
    return FalconInputError(_flatten(text), path=WHERE)


def _unknown_choice(err, overrides: Sequence[str], loader) -> FalconInputError:
    missing = err.missing_cfg_file or ""
    group, choice = (missing.rsplit("/", 1) + [""])[:2]
    for line in overrides:  # the override that named it gives the group as the user wrote it
        key, _, value = line.lstrip("+~").partition("=")
        key = key.split("@")[0]
        if value and missing == f"{key}/{value}":
            group, choice = key, value
            break
    options = _group_options(loader, group) if loader is not None else []
    options = options or list(err.options or [])
    if not options:
        return FalconInputError(_flatten(str(err)), path=WHERE, field=group or None)
    close = difflib.get_close_matches(choice, options, n=1)
    hint = f" (did you mean {group}={close[0]}?)" if close else ""
    return FalconInputError(f"unknown choice {choice!r}{hint}; available: {' | '.join(options)}",
                            path=WHERE, field=group)


def _unknown_key(cause: OmegaConfBaseException) -> FalconInputError:
    full_key = cause.full_key
    node = getattr(cause, "parent_node", None)
    keys = [str(k) for k in node.keys()] if node is not None and hasattr(node, "keys") else []
    parent = full_key.rpartition(".")[0]
    close = difflib.get_close_matches(str(cause.key), keys, n=1)
    message = "unknown key"
    if close:
        message += f" (did you mean {parent + '.' if parent else ''}{close[0]}?)"
    where = f"keys of {parent}" if parent else "top-level keys"
    message += f"; {where}: {', '.join(keys) if keys else '(none)'}"
    if getattr(cause, "object_type", None) in (dict, None):  # an open dict: new keys go in with '+'
        message += f"; to add a new key: +{full_key}=VALUE"
    return FalconInputError(message, path=WHERE, field=full_key)


def _bad_value(cause: OmegaConfBaseException, text: str) -> FalconInputError:
    match = re.match(r"Error merging override (.*)$", _first_line(text))
    given = match.group(1) if match else None
    accepted = _accepted(cause)
    message = (f"invalid override {given!r}: " if given else "") + _first_line(str(cause))
    if accepted:
        message += f"; accepted: {accepted}"
    return FalconInputError(message, path=WHERE, field=cause.full_key)


def _accepted(cause: OmegaConfBaseException) -> str | None:
    node = getattr(cause, "parent_node", None)
    key = getattr(cause, "key", None)
    try:
        child = node._get_node(key) if node is not None and key is not None else None
    except Exception:  # noqa: BLE001 (no such child: nothing to say about it)
        return None
    if child is None:
        return None
    kind = type(child).__name__
    if kind == "EnumNode":
        accepted = " | ".join(m.name for m in child.enum_type)
    elif kind in _ACCEPTED:
        accepted = _ACCEPTED[kind]
    elif kind == "DictConfig":
        accepted = f"a mapping with keys {', '.join(str(k) for k in child.keys())}"
    elif kind == "ListConfig":
        accepted = "a list [a,b,...]"
    else:
        return None
    return accepted + (" or null" if child._is_optional() else "")


def _group_options(loader, group: str) -> list[str]:
    """Every option of a config group, with those of its sub-groups as ``sub/option``."""
    from hydra.core.object_type import ObjectType

    if loader is None:
        return []
    options = list(loader.get_group_options(group, results_filter=ObjectType.CONFIG))
    for sub in loader.get_group_options(group, results_filter=ObjectType.GROUP):
        options += [f"{sub}/{option}" for option in _group_options(loader, f"{group}/{sub}")]
    return sorted(options)


def _first_line(text: str) -> str:
    return next((line.strip() for line in str(text).splitlines() if line.strip()), "")


def _flatten(text: str) -> str:
    """Hydra's message on one line, without its config search path listing."""
    text = str(text).split("Config search path:")[0]
    return " ".join(line.strip() for line in text.splitlines() if line.strip())
