"""The world's economy: does the world reward what TDW-MAT players and the paper's laws rely on?

Each row is a paired difference on the same episodes, `variant - plain` (95% CI of the mean difference):
- one row per habit of the behaviour population (:mod:`jaxworld.policies.population`): both agents have
  that habit and no other, against the plain heuristic team;
- `divide_rooms` is the room-dividing team (each announces the rooms it takes and honours the other's);
- `rare_vs_enough`: the heuristic on the `rare` container setting against `enough`, same floorplan, layout
  and task (the setting changed).

    jaxworld economy --split test --episodes 512 --json runs/economy.json
"""

from __future__ import annotations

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


def economy(split: str = "test", count: int = 512, params: T.Params | None = None, batch_size: int = 512,
            habits: tuple[str, ...] = HABITS) -> dict:
    """The economy table's rows (see the module docstring) and the plain heuristic's mean rate."""
    params = params or T.Params()
    ids = episodes.split_ids(split, count)
    rate = lambda ids_, team: rollout.run(ids_, team, params, batch_size=batch_size)["transport_rate"]  # noqa: E731
    plain = rate(ids, ("heuristic",))
    rows = {h: paired(rate(ids, (Population.only(h),)), plain) for h in habits}
    enough = [with_setting(e, "enough") for e in ids]
    rows["rare_vs_enough"] = paired(rate([with_setting(e, "rare") for e in ids], ("heuristic",)),
                                    rate(enough, ("heuristic",)))
    return {"split": split, "world_version": T.WORLD_VERSION, "heuristic": float(plain.mean()), "rows": rows}


def markdown(result: dict) -> str:
    lines = ["| variant | diff (variant - plain) | 95% CI | n |", "|---|---|---|---|"]
    for name, r in result["rows"].items():
        sign = "" if r["ci95"] < abs(r["diff"]) else " (CI includes 0)"
        lines.append(f"| {name} | {r['diff']:+.3f} | ± {r['ci95']:.3f}{sign} | {r['n']} |")
    return "\n".join(lines)
