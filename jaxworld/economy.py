"""The world's economy: does the world reward what TDW-MAT players and the paper's laws rely on?

Each row is a paired difference on the same episodes, `variant - plain` (95% CI of the mean difference):
- one row per habit of the behaviour population (:mod:`jaxworld.policies.population`): both agents have
  that habit and no other, against the plain heuristic team;
- `divide_rooms` is the room-dividing team (each announces the rooms it takes and honours the other's);
- `rare_vs_enough`: the heuristic on the `rare` container setting against `enough`, same floorplan, layout
  and task (the setting changed).

    jaxworld economy --split test --episodes 512 --json runs/economy.json

`sweep` (`jaxworld economy --grid move_frames=16,17 --grid explore_frames=60,80`) reports the calibration
figures (heuristic, oracle, no_containers, rare_vs_enough) of every world of a cost grid. The costs are a
vmapped pytree (:func:`jaxworld.rollout.sweep`): the whole grid is one compiled program per team.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from jaxworld import episodes, rollout
from jaxworld import types as T
from jaxworld.policies.population import HABITS, Population


def paired(variant: np.ndarray, plain: np.ndarray) -> dict:
    """{diff, ci95, n} of the per-episode differences variant - plain."""
    d = np.asarray(variant, np.float64) - np.asarray(plain, np.float64)
    n = int(d.size)
    ci = float(1.96 * d.std(ddof=1) / math.sqrt(n)) if n > 1 else 0.0
    return {"diff": float(d.mean()) if n else math.nan, "ci95": ci, "n": n}


def with_setting(eid: str, setting: str) -> str:
    """The same episode (family, floorplan, layout, task) with another container setting."""
    family, floorplan, layout, _, task = episodes.parse_id(eid)
    return episodes.episode_id(family, floorplan, layout, T.CONTAINER_SETTINGS.index(setting), task)


def _rare_and_enough(ids: list[str], rate):
    """The heuristic's rates on the `rare` and the `enough` twin of each episode (`rate(ids, team)`)."""
    return tuple(rate([with_setting(e, setting) for e in ids], ("heuristic",)) for setting in ("rare", "enough"))


def economy(split: str = "test", count: int = 512, params: T.Params | None = None, batch_size: int = 512,
            habits: tuple[str, ...] = HABITS) -> dict:
    """The economy table's rows (see the module docstring) and the plain heuristic's mean rate."""
    params = params or T.Params()
    ids = episodes.split_ids(split, count)
    rate = lambda ids_, team: rollout.run(ids_, team, params, batch_size=batch_size)["transport_rate"]  # noqa: E731
    plain = rate(ids, ("heuristic",))
    rows = {h: paired(rate(ids, (Population.only(h),)), plain) for h in habits}
    rows["rare_vs_enough"] = paired(*_rare_and_enough(ids, rate))
    return {"split": split, "world_version": T.WORLD_VERSION, "heuristic": float(plain.mean()), "rows": rows}


def markdown(result: dict) -> str:
    lines = ["| variant | diff (variant - plain) | 95% CI | n |", "|---|---|---|---|"]
    for name, r in result["rows"].items():
        sign = "" if r["ci95"] < abs(r["diff"]) else " (CI includes 0)"
        lines.append(f"| {name} | {r['diff']:+.3f} | ± {r['ci95']:.3f}{sign} | {r['n']} |")
    return "\n".join(lines)


def sweep(grid: dict[str, list[int]], split: str = "test", count: int = 512, params: T.Params | None = None,
          batch_size: int = 512) -> list[dict]:
    """Per world of the grid (every combination of the listed cost values, applied to `params`): its
    costs, the heuristic's and the oracle's mean rates, and the paired no_containers and rare_vs_enough
    rows. Raises ValueError naming a field that is not a cost."""
    params = params or T.Params()
    for name, values in grid.items():
        if name not in T.COST_FIELDS:
            raise ValueError(f"economy grid: {name!r} is not a cost; allowed: {', '.join(T.COST_FIELDS)}")
        if not values:
            raise ValueError(f"economy grid: give at least one value for {name}")
    names = list(grid)
    worlds = [params.replace(**dict(zip(names, combo))) for combo in itertools.product(*grid.values())]
    ids = episodes.split_ids(split, count)
    rate = lambda ids_, team: rollout.sweep(ids_, team, worlds, batch_size)["transport_rate"]  # noqa: E731
    plain, oracle = rate(ids, ("heuristic",)), rate(ids, ("oracle",))
    no_containers = rate(ids, (Population.only("no_containers"),))
    rare, enough = _rare_and_enough(ids, rate)
    return [{"costs": {n: getattr(w, n) for n in names}, "heuristic": float(plain[i].mean()),
             "oracle": float(oracle[i].mean()),
             "rows": {"no_containers": paired(no_containers[i], plain[i]), "rare_vs_enough": paired(rare[i], enough[i])}}
            for i, w in enumerate(worlds)]


def sweep_markdown(worlds: list[dict]) -> str:
    names = list(worlds[0]["costs"]) if worlds else []
    lines = ["| " + " | ".join(names) + " | heuristic | oracle | no_containers | rare_vs_enough |",
             "|" + "---|" * (len(names) + 4)]
    for w in worlds:
        rows = [f"{w['rows'][k]['diff']:+.3f} ± {w['rows'][k]['ci95']:.3f}" for k in ("no_containers", "rare_vs_enough")]
        lines.append("| " + " | ".join(str(w["costs"][n]) for n in names)
                     + f" | {w['heuristic']:.3f} | {w['oracle']:.3f} | " + " | ".join(rows) + " |")
    return "\n".join(lines)
