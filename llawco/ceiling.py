"""The idealised-imitation ceiling: what each variant of the law study could reach at best.

A student that imitates its SFT data perfectly plays the habits of the episodes it learned from as often
as they occur there. Each variant's data are the reflected agent's steps in the episodes its selection
kept (Full: successful episodes that follow the laws; w/o Laws: every successful one; w/o Filter and the
backbone: every episode), so its ceiling is the behaviour population with the habit frequencies of those
episodes, played in JAX on the test episodes beside the same partner. All mixes share the population's
draw, so the differences to Full are paired episode by episode (and habit by habit).

    llawco ceiling --config configs/llawco/cpu_study.yaml [--split train --start 100000]

The cheap stages (analyze, laws, select) run for every variant, cached as in `llawco ablate`; nothing is
trained. A study's rows can show an effect only where their ceilings differ: fix the study config when
the ceiling separates the rows by more than twice their CI, and tune it on episodes other than the test's.
"""

from __future__ import annotations

import json
import os
import time

import numpy as np

from agents import harness as H
from agents.config import load_config
from agents.results import git_revision
from jaxworld import episodes, rollout
from jaxworld.config import world_params
from jaxworld.economy import paired
from jaxworld.files import write_text_atomic
from jaxworld.policies.population import HABITS, Population
from jaxworld.report import mean_ci
from llawco import ablate, pipeline, stages
from llawco.traces import load_records

# Rows the ceiling adds beside the ablation's variants (which data each one imitates).
ROWS = {"population": "Population (the behaviour policies)", "base": "Backbone before SFT"}


def habit_mix(records, keep: set[str] | None, agents: tuple[int, ...] | None) -> tuple[dict[str, float], int]:
    """(habit -> share of the kept (episode, agent) pairs that have it, pairs counted): the habit
    frequencies of the data. Only population seats count (`rec.team`); `keep` None keeps every episode."""
    rows = []
    for r in records:
        if keep is not None and r.episode_id not in keep or not r.habits:
            continue
        for a, habits in enumerate(r.habits):
            if (agents is None or a in agents) and r.team[a % len(r.team)] == "population":
                rows.append(set(habits))
    if not rows:
        return {h: 0.0 for h in HABITS}, 0
    return {h: sum(h in hs for hs in rows) / len(rows) for h in HABITS}, len(rows)


def _population(cfg: dict) -> Population:
    """The collection's (first) population seat as a Population."""
    seats = pipeline.population_seats(cfg)
    if not seats:
        raise ValueError("ceiling: the collection has no population seat: the ceiling imitates habit frequencies "
                         "(collect with planner: population)")
    s = seats[0][1]
    return H.jax_entry(H.Seat(s["planner"], s.get("backend"), dict(s.get("options") or {})))


def _team(eval_cfg: dict, student: Population) -> tuple:
    """The eval config's team with its LLM seats played by the student."""
    out = []
    for s in eval_cfg["agents"]:
        seat = H.Seat(s["planner"], s.get("backend"), dict(s.get("options") or {}))
        out.append(H.jax_entry(seat) if seat.is_jax else student)
    if student not in out:
        raise ValueError("ceiling: the eval config has no LLM seat to play the student")
    return tuple(out)


def mixes(cfg: dict, population: Population | None = None, progress: bool = True) -> dict[str, dict]:
    """{row: {label, mix, pairs, kept}} for the ceiling's own rows and every variant of the ablate section:
    the habit mix each one imitates (its selection stages run, cached). `population`: the collection's
    population seat, whose own mix is the `population` row."""
    traces = pipeline.collect(cfg)
    records = load_records(traces)
    loaded = {traces: records}
    agents = tuple(cfg["reflect_agents"]) if cfg["reflect_agents"] is not None else None
    out: dict[str, dict] = {}
    if population is not None:
        out["population"] = {"label": ROWS["population"], "mix": dict(population.prevalence), "pairs": None,
                             "kept": None}
    everything, n = habit_mix(records, None, agents)
    out["base"] = {"label": ROWS["base"], "mix": everything, "pairs": n, "kept": len(records)}
    for key, (label, vcfg) in ablate.variant_configs(cfg).items():
        if key in ROWS or ablate.planner_keys([key]):  # a planner on the backbone imitates no data of its own
            continue
        if not vcfg.get("sft"):
            out[key] = {**out["base"], "label": label}
            continue
        if progress:
            print(f"== {label} ({key})")
        pipeline.run(vcfg, ("analyze", "laws", "select"))
        own = vcfg["traces"] or pipeline.paths(vcfg)["traces"]  # a seed collects its own population draw
        if own not in loaded:
            loaded[own] = load_records(own)
        keep = {r["episode_id"] for r in stages.read_jsonl(pipeline.paths(vcfg)["retained"]) if r["aligned"]}
        mix, pairs = habit_mix(loaded[own], keep, agents)
        out[key] = {"label": label, "mix": mix, "pairs": pairs, "kept": len(keep)}
    return out


def ceiling(cfg: dict, split: str | None = None, count: int | None = None, start: int | None = None,
            progress: bool = True) -> dict:
    """The ceiling of every row on the eval config's episodes (or `split`/`count`/`start`): per row its
    habit mix, mean transport rate and success with 95% CIs, and the paired difference to Full."""
    if not cfg.get("eval"):
        raise ValueError("ceiling: the config needs an eval section (the episodes and the partner)")
    t0 = time.perf_counter()
    template = _population(cfg) if cfg["collect"] else None
    rows = mixes(cfg, template, progress)
    template = template or Population()
    eval_cfg = load_config(cfg["eval"]["config"], cfg["eval"].get("overrides", []))
    ids = episodes.split_ids(split or eval_cfg["split"], count or eval_cfg["episodes"],
                             eval_cfg["start"] if start is None else start)
    params = world_params(eval_cfg["world"])
    keys = list(rows)
    metrics = rollout.mix_sweep(ids, _team(eval_cfg, template), template, [rows[k]["mix"] for k in keys], params)
    rate = metrics["transport_rate"].astype(np.float64)
    success = metrics["success"].astype(np.float64)
    ref = keys.index("full") if "full" in keys else None
    for i, key in enumerate(keys):
        mean, ci = mean_ci(rate[i].tolist())
        smean, sci = mean_ci(success[i].tolist())
        rows[key].update(transport_rate={"mean": mean, "ci95": ci, "n": len(ids)},
                         success={"mean": smean, "ci95": sci, "n": len(ids)},
                         vs_full=None if ref is None or i == ref else paired(rate[i], rate[ref]))
    return {"name": cfg["name"], "git_revision": git_revision(), "config_hash": ablate.config_hash(cfg),
            "episodes": {"split": split or eval_cfg["split"], "count": len(ids),
                                              "start": eval_cfg["start"] if start is None else start},
            "partner": [s["planner"] for s in eval_cfg["agents"]], "seconds": round(time.perf_counter() - t0, 1),
            "rows": rows}


def markdown(result: dict) -> str:
    e = result["episodes"]
    lines = [f"Idealised-imitation ceiling of `{result['name']}`: {e['count']} `{e['split']}` episodes from "
             f"{e['start']}, team {' + '.join(result['partner'])} (the LLM seat played by the imitated mix). "
             f"Made by git revision `{result.get('git_revision')}`, config hash `{result.get('config_hash')}`, "
             f"in {result['seconds']} s.", "",
             "| Row | kept | Comp. | Succ. | ΔComp. vs Full | " + " | ".join(HABITS) + " |",
             "|" + "---|" * (5 + len(HABITS))]
    for key, r in result["rows"].items():
        t, s, vs = r["transport_rate"], r["success"], r["vs_full"]
        delta = "—" if vs is None else f"{vs['diff']:+.3f} ± {vs['ci95']:.3f}"
        kept = "—" if r["kept"] is None else str(r["kept"])
        lines.append(f"| {r['label']} (`{key}`) | {kept} | {t['mean']:.3f} ± {t['ci95']:.3f} | "
                     f"{s['mean']:.3f} ± {s['ci95']:.3f} | {delta} | "
                     + " | ".join(f"{r['mix'].get(h, 0.0):.2f}" for h in HABITS) + " |")
    return "\n".join(lines)


def write(result: dict, out_dir: str) -> tuple[str, str]:
    """ceiling.json and ceiling.md in `out_dir` (atomically); returns their paths."""
    js, md = os.path.join(out_dir, "ceiling.json"), os.path.join(out_dir, "ceiling.md")
    write_text_atomic(js, json.dumps(result, indent=1))
    write_text_atomic(md, f"# Ceiling: {result['name']}\n\n" + markdown(result) + "\n")
    return js, md
