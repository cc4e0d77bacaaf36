"""Run a policy over every episode of a split once and collect the SPEC §8 metrics per episode.

The env must hand out its episodes in order (``EnvConfig.episode_order =
"sequential"``): with B sub-environments the first B episodes start at the
reset and each finished sub-environment takes the next one. The runner mirrors
that order, keeps the first run of each of the first ``num_episodes`` episodes,
and stops once all are in; sub-environments that have wrapped around to a
repeated episode meanwhile are ignored. The env writes the metrics itself
(``keys.EPISODE_METRICS``, final at the step where ``done``), so the runner only
reads them. With the same env seed and batch size, the same numbers come out.

Learned policies act by :data:`DEFAULT_ACTIONS`: ``sampled`` draws each action
from the policy's distribution (Habitat's evaluation, the paper's numbers),
``argmax`` takes its mode (under ``env.action=velocity``, the TanhNormal's
deterministic command, torchrl's ``ExplorationType.DETERMINISTIC``); oracle
baselines are deterministic by construction.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type
from tqdm import tqdm

from falcon import keys
from falcon.errors import FalconInputError
from falcon.evaluation.trajectories import TrajectoryRecorder

log = logging.getLogger(__name__)


@dataclass
class EvalResult:
    """Per-episode records (sorted by episode index) and, when recorded, their tracks by episode index."""

    records: list[dict]
    tracks: dict[int, dict] | None = None


#: how a learned policy acts in evaluation: a draw from its distribution, or its mode
ACTIONS = ("sampled", "argmax")
#: the default for falcon-eval and training's validation: Habitat evaluates with sampled actions, so the paper's
#: numbers are sampled ones (measured on our starts: README "Evaluation convention")
DEFAULT_ACTIONS = "sampled"


def check_actions(actions: str, path: str | None = None) -> None:
    """One :class:`FalconInputError` line unless ``actions`` is one of :data:`ACTIONS`."""
    if actions not in ACTIONS:
        raise FalconInputError(f"invalid value {actions!r}; accepted: {' | '.join(ACTIONS)}", path=path, field="actions")


def base_env_of(env):
    """The innermost env under any ``TransformedEnv`` layers."""
    while hasattr(env, "base_env"):
        env = env.base_env
    return env


def _np(td, key) -> np.ndarray:
    """A numpy copy: the env's partial reset later writes some leaves of the step's data in place."""
    return td.get(key).detach().cpu().numpy().copy()


def _end_reason(terminated: bool, success: bool, human_collision: bool) -> str:
    if not terminated:
        return "max_steps"
    if success:
        return "success"
    return "human_collision" if human_collision else "stop"


def evaluate(env, policy, num_episodes: int | None = None, record: bool = False, progress: bool = True,
             actions: str = DEFAULT_ACTIONS) -> EvalResult:
    """Run ``policy`` on ``env`` until each of the first ``num_episodes`` episodes (all when None) ran once.

    Args:
        env: a batched SocialNav env (``make_env`` with ``episode_order="sequential"``),
            any TorchRL env with the same keys and sequential episode order.
        policy: a tensordict module writing ``keys.ACTION`` (an oracle baseline or a learned policy).
        num_episodes: how many episodes, from the first; ``None`` = every episode of the split.
        record: also keep robot and human tracks with a map crop (:mod:`falcon.evaluation.trajectories`).
        progress: show a tqdm bar.
        actions: ``sampled`` (draw from a learned policy's distribution) or ``argmax`` (its mode).
    """
    check_actions(actions)
    base = base_env_of(env)
    episodes = getattr(base, "episodes", None)
    sim_cfg = getattr(getattr(base, "sim", None), "cfg", None)
    if sim_cfg is not None and sim_cfg.episode_order != "sequential":
        raise FalconInputError("evaluation needs each episode once, in order; set episode_order=sequential",
                               path="env config", field="env.episode_order")
    total = len(episodes) if episodes is not None else None
    if num_episodes is None:
        if total is None:
            raise FalconInputError("this env does not list its episodes; give num_episodes", field="num_episodes")
        num_episodes = total
    if num_episodes < 1 or (total is not None and num_episodes > total):
        raise FalconInputError(f"must be in 1..{total}, got {num_episodes}", field="max_episodes")
    b = int(env.batch_size[0])
    navgrids = getattr(base, "navgrids", None)
    recorder = TrajectoryRecorder(b, navgrids) if record else None
    records: dict[int, dict] = {}
    tracks: dict[int, dict] = {}
    ordinal = np.arange(b)  # the running count of the episode each row plays, in the env's hand-out order
    handed_out = b
    exploration = ExplorationType.DETERMINISTIC if actions == "argmax" else ExplorationType.RANDOM
    bar = tqdm(total=num_episodes, desc="episodes", unit="ep", disable=not progress, leave=False)
    with torch.no_grad(), set_exploration_type(exploration):
        td = env.reset()
        humans_seen = _np(td, keys.HUMAN_COUNT).reshape(b)
        while len(records) < num_episodes:
            if recorder is not None:
                recorder.push(_np(td, keys.ROBOT_POSE), _np(td, keys.HUMAN_POS_WORLD), _np(td, keys.HUMAN_MASK))
            td = policy(td)
            # step, read, then reset (not step_and_maybe_reset): a partial reset writes the new
            # episodes' bool/int privileged leaves in place into tensors the step's "next" shares.
            td = env.step(td)
            nxt = td.get("next")
            done = _np(nxt, "done").reshape(b)
            humans_seen = np.maximum(humans_seen, _np(nxt, keys.HUMAN_COUNT).reshape(b))
            rows = np.flatnonzero(done)
            if len(rows):
                new = [i for i in rows if ordinal[i] < num_episodes and int(ordinal[i]) not in records]
                if new:
                    metrics = nxt.get(keys.EPISODE_METRICS)
                    values = {k: _np(metrics, k).reshape(b) for k in metrics.keys()}
                    if keys.EPISODE_REWARD_TERMS in nxt.keys():  # each reward term summed over the episode
                        sums = nxt.get(keys.EPISODE_REWARD_TERMS)
                        values.update({f"reward_{k}": _np(sums, k).reshape(b) for k in sums.keys()})
                    term = _np(nxt, "terminated").reshape(b)
                    succ = _np(nxt, keys.SUCCESS).reshape(b)
                    coll = _np(nxt, keys.HUMAN_COLLISION).reshape(b)
                    for i in new:
                        rec = _record(i, values, episodes, int(humans_seen[i]),
                                      _end_reason(bool(term[i]), bool(succ[i]), bool(coll[i])))
                        if rec["episode_index"] != ordinal[i]:
                            raise RuntimeError(f"the env played episode {rec['episode_index']} where its sequential "
                                               f"order gives {ordinal[i]}; is episode_order sequential?")
                        records[rec["episode_index"]] = rec
                        if recorder is not None:
                            tracks[rec["episode_index"]] = recorder.finish(
                                i, _np(nxt, keys.ROBOT_POSE)[i], _np(nxt, keys.HUMAN_POS_WORLD)[i],
                                _np(nxt, keys.HUMAN_MASK)[i], _np(nxt, keys.GOAL_WORLD)[i],
                                int(_np(nxt, keys.SCENE_INDEX).reshape(b)[i]))
                    bar.update(len(new))
            root = env.maybe_reset(env.step_mdp(td))
            if len(rows):
                ordinal[rows] = handed_out + np.arange(len(rows))
                handed_out += len(rows)
                humans_seen[rows] = _np(root, keys.HUMAN_COUNT).reshape(b)[rows]
                if recorder is not None:
                    recorder.restart(done)
            td = root
    bar.close()
    out = [records[k] for k in sorted(records)]
    log.info("evaluated %d episodes", len(out))
    return EvalResult(out, {k: tracks[k] for k in sorted(tracks)} if record else None)


def _record(row: int, values: dict[str, np.ndarray], episodes, human_count: int, end: str) -> dict:
    """The JSON-ready record of the episode that ended in ``row``."""
    rec = {k: (int(v[row]) if k in ("episode_index", "num_steps") else float(v[row])) for k, v in values.items()}
    idx = rec["episode_index"] = int(values["episode_index"][row])
    rec["human_count"] = human_count
    rec["end"] = end
    if episodes is not None:
        ep = episodes[idx]
        rec["episode_id"] = str(ep.episode_id)
        rec["scene_id"] = str(ep.scene_id)
        rec["geodesic_distance"] = float(ep.geodesic_distance)
    else:
        rec["episode_id"] = str(idx)
    return rec
