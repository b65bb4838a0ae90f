"""The paper's ablations on one pipeline config, all evaluated on the same test episodes.

    llawco ablate --config configs/llawco/cpu_demo.yaml

The config's `ablate` section names the variants, the K values and the law-induction seeds:

    ablate: {variants: [full, no_sft, ...], k: [3, 5, 10], seeds: [1, 2], planners: [react, roco, ...]}

Full is the chain of the config itself (its artifacts are reused). Every other variant is the same config
with a few keys changed (`VARIANTS`), run in its own folder under `<run_dir>/ablations/`, from the same
traces and backbone; adapters are cached by their training data, so variants whose data agree train once.
`planners` play the backbone before SFT with other LLM planners (ReAct is the `base` row), beside Full.
Writes `ablations.json`, `ablations.md` (the table: Comp., Succ., Steps, Talk and Invalid with 95% CIs,
and the paired differences to Full over the shared episodes; the planners' table; law stability
across seeds; law frequency; the intervention study) and two plots (`ablations.png`: variants as bars;
`k_sweep.png`: K as a line).
"""

from __future__ import annotations

import copy
import json
import os
import time

import numpy as np

from agents.config import build_backends
from agents.llm.base import Sampling
from jaxworld.files import check_writable, write_text_atomic
from jaxworld.report import mean_ci
from jaxworld.trace import UNSCORED
from llawco import pipeline
from llawco.backbone import ADDED_AT_DEFAULT
from llawco import studies as S
from agents.planners import LLMPlanner
from agents.results import describe_machine, git_revision, machine, package_versions
from llawco.inference import LLawCoPlanner
from llawco.laws import load_laws
from llawco.sft import ROWS_FILE, without_added_defaults
from llawco.stages import without_defaults
from llawco.traces import load_records
from llawco.sections import PLANNERS, VARIANTS, AblateConfig

# (metric, column, decimals): the rates first (plotted, differenced to Full), then the counts per episode.
METRICS = (("transport_rate", "Comp.", 3), ("success", "Succ.", 3), ("decisions", "Steps", 1),
           ("messages", "Talk", 2), ("invalid_actions", "Invalid", 2))
RATES = METRICS[:2]


def ablate_config(cfg: dict) -> dict:
    """The ablate section of a pipeline config with its defaults, checked against the rest of the config."""
    spec = AblateConfig.model_validate(cfg.get("ablate") or {}).model_dump()
    if not cfg.get("eval"):
        raise ValueError("ablations need an eval section: the test episodes every variant is measured on")
    if any(VARIANTS[v][1].get("laws_mode", "induced") != "induced" or VARIANTS[v][1].get("inference_laws")
           for v in spec["variants"]) and not cfg.get("manual_laws"):
        raise ValueError("the manual-law variants need manual_laws: a law file written by hand")
    for v in spec["variants"]:
        for key, change in VARIANTS[v][1].items():
            if isinstance(change, dict) and not cfg.get(key):
                raise ValueError(f"ablate.variants: {v} changes the {key} section, and this config has none "
                                 f"(give a {key} section, or leave {v} out)")
    spec["output"] = spec["output"] or os.path.join(cfg["run_dir"], "ablations")
    return spec


def check_outputs(cfg: dict) -> dict:
    """The ablate section (as ablate_config), after checking that its output files and every variant's run
    folder can be written: a bad path fails now, not after hours of variants. Returns the section."""
    spec = ablate_config(cfg)
    for name in ("ablations.json", "ablations.md", "ablations.png", "k_sweep.png"):
        check_writable(os.path.join(spec["output"], name))
    for _, vcfg in variant_configs(cfg).values():
        pipeline.check_outputs(vcfg)
    return spec


def variant_configs(cfg: dict) -> dict[str, tuple[str, dict]]:
    """{key: (label, pipeline config)} for every variant, K value and seed of the ablate section."""
    spec = ablate_config(cfg)
    base = copy.deepcopy(cfg)
    base["ablate"] = None
    p = pipeline.paths(cfg)
    # The collect section stays (a population row plays its seat) but never runs: the traces are given.
    shared = {"traces": cfg["traces"] or p["traces"], "collect": cfg.get("collect"),
              "sft_cache": cfg.get("sft_cache") or os.path.join(spec["output"], "sft-cache")}
    if cfg.get("backbone"):
        shared["backbone"] = {**cfg["backbone"], "dir": p["backbone"], "eval": None}
    base.update(shared)

    def derive(name: str, changes: dict) -> dict:
        v = copy.deepcopy(base)
        for key, change in copy.deepcopy(changes).items():  # a section's keys change within the section
            both = isinstance(change, dict) and isinstance(v.get(key), dict)
            v[key] = {**v[key], **change} if both else change
        v["run_dir"] = os.path.join(spec["output"], name)
        return v

    out: dict[str, tuple[str, dict]] = {}
    for name in spec["variants"]:
        label, changes = VARIANTS[name]
        if name == "full":
            out[name] = (label, {**base, "run_dir": cfg["run_dir"]})
        elif name == "manual_laws_inf":  # Full's laws and adapter; only the inference laws change
            out[name] = (label, {**base, "run_dir": cfg["run_dir"], **changes,
                                 "eval_dir": os.path.join(spec["output"], name, "eval")})
        else:
            out[name] = (label, derive(name, changes))
    for k in spec["k"]:
        key = f"k{k}"
        if k == cfg["k"]:
            out[key] = (f"K = {k}", {**base, "run_dir": cfg["run_dir"]})
        else:
            out[key] = (f"K = {k}", derive(key, {"k": k}))
    for s in spec["seeds"]:
        out[f"seed{s}"] = (f"Full, seed {s}", derive(f"seed{s}", seed_changes(cfg, s)))
    for name in spec["planners"]:
        # ReAct on the backbone is the `base` row: the same folder, so its evaluation is shared.
        folder = "base" if name == "react" else f"planner_{name}"
        out[f"planner_{name}"] = (f"{PLANNERS[name]} (backbone)",
                                  derive(folder, {**VARIANTS["base"][1], "planner": name}))
    return out


def planner_keys(keys) -> list[str]:
    """The rows of the planners table (the planners on the backbone), in order."""
    return [k for k in keys if k.startswith("planner_")]


def seed_changes(cfg: dict, seed: int) -> dict:
    """What a seed changes in Full: a complete run. The law-induction subsample and the SFT seed always;
    when the pipeline collects from a behaviour population, also the population's draw (its own traces,
    collected into the seed's run folder). The backbone stays the one every row shares."""
    changes: dict = {"law_seed": seed}
    if cfg.get("sft"):
        changes["sft"] = {**cfg["sft"], "seed": seed}
    if cfg.get("collect") and not cfg.get("traces"):
        seats = [i for i, _ in pipeline.population_seats(cfg)]
        if seats:
            extra = [f"agents.{i}.options.seed={seed}" for i in seats]
            changes.update(traces=None, collect={**cfg["collect"], "overrides": list(cfg["collect"].get("overrides", [])) + extra})
    return changes


_BUILT = ("analyze", "laws", "select", "reflect", "sft")  # the stages that report "skipped" when cached


def _complete(eval_dir: str) -> bool:
    """Whether an evaluation has results for every episode it asked for (a rerun then only reads them)."""
    try:
        with open(os.path.join(eval_dir, "results.json")) as f:
            results = json.load(f)
    except (OSError, ValueError):
        return False
    return len(results.get("episodes", [])) >= results.get("asked", 1 << 30)


def _row_seconds(eval_dir: str, seconds: float, rebuilt: bool) -> float:
    """A row's wall time: this run's when it built or evaluated anything (then saved beside the results),
    else the time saved when it was built, so that a cached rerun does not report its own second. (Full's
    chain runs before the ablations, in `llawco ablate`'s "full chain" time: its row counts reading it.)"""
    path = os.path.join(eval_dir, "row_seconds.json")
    if not rebuilt and os.path.exists(path):
        try:
            with open(path) as f:
                return float(json.load(f)["seconds"])
        except (OSError, ValueError, KeyError):
            return seconds
    write_text_atomic(path, json.dumps({"seconds": seconds}))
    return seconds


def _episodes(eval_dir: str) -> tuple[dict[str, dict], int]:
    """The scored episodes of an evaluation (backend errors left out) and how many it asked for."""
    with open(os.path.join(eval_dir, "results.json")) as f:
        results = json.load(f)
    eps = {e["episode_id"]: e for e in results["episodes"] if e.get("status") not in UNSCORED}
    return eps, results.get("asked", len(results["episodes"]))


def summarize(rows: dict[str, dict[str, dict]], reference: str = "full") -> dict[str, dict]:
    """{key: {metric: {mean, ci95, n, diff, diff_ci95}}}: means with 95% CIs, and paired differences to the
    reference over the episodes both ran (None for the reference itself or when it is absent)."""
    ref = rows.get(reference)
    out = {}
    for key, eps in rows.items():
        stats = {}
        for metric, _, _ in METRICS:
            values = [float(e.get(metric, 0)) for e in eps.values()]
            mean, ci = mean_ci(values)
            entry = {"mean": mean, "ci95": ci, "n": len(values), "diff": None, "diff_ci95": None}
            if ref is not None and key != reference:
                shared = sorted(eps.keys() & ref.keys())
                if shared:
                    d, dci = mean_ci([float(eps[e].get(metric, 0)) - float(ref[e].get(metric, 0)) for e in shared])
                    entry.update(diff=d, diff_ci95=dci, paired=len(shared))
            stats[metric] = entry
        out[key] = stats
    return out


def markdown(summary: dict[str, dict], labels: dict[str, str], asked: dict[str, int] | None = None) -> str:
    """The ablation table; `asked`: episodes each variant asked for (n reads "22 of 24" when some are
    unscored)."""
    head = "| Variant | n | " + " | ".join(f"{t}" for _, t, _ in METRICS) + " | " + \
           " | ".join(f"Δ{t} vs Full" for _, t, _ in RATES) + " |"
    lines = [head, "|" + "---|" * (2 + len(METRICS) + len(RATES))]
    for key, stats in summary.items():
        n = stats[METRICS[0][0]]["n"]
        of = (asked or {}).get(key, n)
        cells = [labels.get(key, key), str(n) if of == n else f"{n} of {of}"]
        cells += [f"{stats[m]['mean']:.{p}f} ± {stats[m]['ci95']:.{p}f}" for m, _, p in METRICS]
        cells += ["—" if stats[m]["diff"] is None else f"{stats[m]['diff']:+.3f} ± {stats[m]['diff_ci95']:.3f}"
                  for m, _, _ in RATES]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot(summary: dict[str, dict], labels: dict[str, str], k_keys: list[tuple[int, str]], out_dir: str) -> list[str]:
    """Variants as bars (Comp. and Succ. with 95% CIs) and the K sweep as a line; returns the PNG paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    keys = [k for k in summary if not k.startswith("k")]
    if keys:
        fig, ax = plt.subplots(figsize=(max(6, 0.9 * len(keys) + 2), 4))
        x = np.arange(len(keys))
        for i, (metric, title, _) in enumerate(RATES):
            ax.bar(x + (i - 0.5) * 0.38, [summary[k][metric]["mean"] for k in keys], 0.38,
                   yerr=[summary[k][metric]["ci95"] for k in keys], capsize=3, label=title)
        ax.set_xticks(x, [labels[k] for k in keys], rotation=30, ha="right")
        ax.set_ylabel("mean over test episodes (95% CI)")
        paths.append(_finish(plt, fig, ax, "LLawCo ablations", os.path.join(out_dir, "ablations.png")))
    if k_keys:
        fig, ax = plt.subplots(figsize=(5, 3.5))
        ks = [k for k, _ in k_keys]
        for metric, title, _ in RATES:
            means = np.array([summary[key][metric]["mean"] for _, key in k_keys])
            cis = np.array([summary[key][metric]["ci95"] for _, key in k_keys])
            ax.plot(ks, means, marker="o", label=title)
            ax.fill_between(ks, means - cis, means + cis, alpha=0.2)
        ax.set_xticks(ks)
        ax.set_xlabel("K (number of laws)")
        paths.append(_finish(plt, fig, ax, "Number of laws", os.path.join(out_dir, "k_sweep.png")))
    return paths


def _finish(plt, fig, ax, title: str, path: str) -> str:
    ax.set_ylim(0, 1)
    ax.legend()
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def studies(cfg: dict, configs: dict[str, tuple[str, dict]], queries: int, backends=None) -> dict:
    """Law stability across seeds, the law frequency in Full's data, and the intervention study."""
    out: dict[str, object] = {}
    full = configs.get("full", (None, cfg))[1]
    fp = pipeline.paths(full)
    seeded = [key for key in configs if key == "full" or key.startswith("seed")]
    if len(seeded) > 1:
        laws = [pipeline.paths(configs[k][1])["laws"] for k in seeded]
        out["law_sets"] = S.law_sets_side_by_side(laws)
        agreement = S.first_step_agreement([pipeline.paths(configs[k][1])["eval"] for k in seeded])
        out["first_step_agreement"] = {f"{seeded[i]} vs {seeded[j]}": v for (i, j), v in agreement.items()}
    if os.path.exists(fp["sft_data"]) and full.get("with_laws", True):
        out["law_frequency"] = S.law_frequency(fp["sft_data"])
    if queries > 0 and cfg.get("manual_laws") and full.get("with_laws", True):
        out["intervention"] = _intervention(full, queries, backends)
    return out


def intervention_options(seat_options: dict) -> dict:
    """The law seat's options that the intervention's planners keep: how answers are written and scored,
    and the fixed messages (without them a menu's open message leaves the answer unconstrained, and the
    sampled free text of a small model never names an option)."""
    return {k: v for k, v in seat_options.items() if k in ("answers", "constrained", "messages")}


def _intervention(cfg: dict, queries: int, backends=None) -> dict:
    """Replace Full's most cited law by the first manual law and count the actions chosen in the first
    state of the first test episode of Full's evaluation (its traced prompt and menu), over `queries`
    sampled queries under each law set."""
    p = pipeline.paths(cfg)
    tuned = pipeline.sft_dir(cfg) if cfg["sft"] else None
    eval_cfg = pipeline.eval_config(cfg, pipeline.backbone_model(cfg), tuned)
    agent, seat = next((i, s) for i, s in enumerate(eval_cfg["agents"]) if s["planner"] == "llawco")
    backend = (backends or build_backends({seat["backend"]: eval_cfg["backends"][seat["backend"]]}))[seat["backend"]]
    first = load_records(p["eval"])[0]
    d = next((d for d in first.decisions if d.agent == agent and d.prompt and d.menu), None)
    if d is None:
        raise ValueError(f"{p['eval']}: episode {first.episode_id} has no traced prompt of agent {agent} "
                         f"(evaluate with trace_prompts: true)")
    laws = load_laws(p["laws"])
    frequency = S.law_frequency(p["sft_data"]) if os.path.exists(p["sft_data"]) else {}
    target = next((n for n in frequency if any(l.name == n for l in laws)), laws[0].name)
    replaced = S.replace_law(laws, target, load_laws(cfg["manual_laws"])[0])
    options = intervention_options(seat.get("options", {}))
    sampling = Sampling(temperature=0.7, max_tokens=eval_cfg["sampling"].get("max_tokens", 64))
    result = {"episode_id": first.episode_id, "law": target,
              "by": replaced[[l.name for l in laws].index(target)].name}
    menu = S.options_from_lines(d.menu)
    conditions = (("no_laws", [], LLMPlanner(sampling=sampling, **options)),  # the baseline: no law in the prompt
                  ("original", laws, LLawCoPlanner(law_set=laws, sampling=sampling, **options)),
                  ("replaced", replaced, LLawCoPlanner(law_set=replaced, sampling=sampling, **options)))
    for name, law_set, planner in conditions:
        r = S.intervention(backend, law_set, d.prompt, menu, queries, sampling, planner=planner)
        result[name] = {"actions": r.actions, "cited": r.cited}
    return result


def run(cfg: dict, backends=None, progress: bool = True) -> dict:
    """Run every variant (cached stages; the harness resumes), then write the table, plots and studies."""
    spec = check_outputs(cfg)
    configs = variant_configs(cfg)
    rows, labels, timing, asked = {}, {}, {}, {}
    for key, (label, vcfg) in configs.items():
        if progress:
            print(f"== {label} ({key})")
        eval_dir = pipeline.paths(vcfg)["eval"]
        done_before = _complete(eval_dir)
        t0 = time.perf_counter()
        report = pipeline.run(vcfg, ("analyze", "laws", "select", "reflect", "sft", "eval"), backends=backends)
        timing[key] = _row_seconds(eval_dir, round(time.perf_counter() - t0, 1),
                                   rebuilt=not done_before or any(report.get(s, "skipped") != "skipped" for s in _BUILT))
        rows[key], asked[key] = _episodes(eval_dir)
        labels[key] = label
    summary = summarize(rows)
    seeded = [k for k in configs if k == "full" or k.startswith("seed")]
    k_keys = sorted((int(key[1:]), key) for key in configs if key.startswith("k") and key[1:].isdigit())
    planners = planner_keys(configs)
    main = {k: v for k, v in summary.items() if k not in planners}
    table = markdown(main, labels, asked)
    if planners:
        others = {k: summary[k] for k in planners + ["full"] if k in summary}
        table += ("\n\n**The planners on the same CPU backbone** (before SFT; LLawCo is Full), the same test "
                  "episodes:\n\n" + markdown(others, {**labels, "full": "LLawCo (Full)"}, asked))
    pngs = plot(main, labels, k_keys, spec["output"])
    extra = studies(cfg, configs, spec["study_queries"], backends)
    extra["thoughts"], extra["behaviour"] = {}, {}
    for key, (_, vcfg) in configs.items():
        extra["behaviour"][key] = S.behaviour_counts(pipeline.paths(vcfg)["eval"], vcfg.get("reflect_agents"))
        laws_file = pipeline.inference_laws(vcfg)
        thinks = pipeline.thinks(vcfg) and vcfg.get("student", "model") == "model"
        laws = load_laws(laws_file) if thinks and os.path.exists(laws_file) else None
        extra["thoughts"][key] = S.thought_counts(pipeline.paths(vcfg)["eval"], laws)
        trained = pipeline.played_model_dir(vcfg)
        if trained and os.path.exists(os.path.join(trained, ROWS_FILE)):
            with open(os.path.join(trained, ROWS_FILE), encoding="utf-8") as f:
                extra["thoughts"][key]["training_rows"] = json.load(f)
    if len(seeded) > 1:  # Full and its seeds: complete runs (population draw, law subsample, SFT seed)
        means = [summary[k]["transport_rate"]["mean"] for k in seeded]
        extra["seeds"] = {"runs": seeded, "means": means, "mean": float(np.mean(means)),
                          "std": float(np.std(means, ddof=1))}
    results = {"name": cfg["name"], "git_revision": git_revision(), "config_hash": config_hash(cfg),
               "packages": package_versions(), "machine": machine(),
               "variants": {k: {"label": labels[k], "run_dir": configs[k][1]["run_dir"],
                                                     "eval": pipeline.paths(configs[k][1])["eval"],
                                                     "seconds": timing[k], "asked": asked[k],
                                                     **summary[k]} for k in configs},
               "plots": pngs, "studies": extra}
    write_text_atomic(os.path.join(spec["output"], "ablations.json"), json.dumps(results, indent=1, default=str))
    write_text_atomic(os.path.join(spec["output"], "ablations.md"),
                      report_markdown(cfg["name"], table, extra, results["git_revision"], results["config_hash"],
                                      results["machine"]))
    results["table"] = table
    return results


# The line naming the CPU a table was made on: training is deterministic on one kind of CPU only.
MADE_ON = "Made on: "


def config_hash(cfg: dict) -> str:
    """A short hash of the pipeline config's settings, the same in any checkout (paths the config
    resolved are taken relative to the working directory). Options added after a committed result, at
    their defaults, stay out of it, so that the config that made the result still hashes the same."""
    import hashlib

    here = os.getcwd() + os.sep
    if isinstance(cfg.get("backbone"), dict):
        bb = without_defaults(cfg["backbone"], ADDED_AT_DEFAULT)
        if isinstance(bb.get("sft"), dict):
            bb["sft"] = without_added_defaults(bb["sft"])
        cfg = {**cfg, "backbone": bb}
    if isinstance(cfg.get("sft"), dict):
        cfg = {**cfg, "sft": without_added_defaults(cfg["sft"])}

    def rel(v):
        if isinstance(v, str) and v.startswith(here):
            return v[len(here):]
        if isinstance(v, dict):
            return {k: rel(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [rel(x) for x in v]
        return v

    return hashlib.sha256(json.dumps(rel(cfg), sort_keys=True, default=str).encode()).hexdigest()[:16]


def _cut(rows: dict | None) -> str:
    if not rows:
        return "—"
    return f"{rows['cut']} of {rows['rows']} (longest {rows['longest']}, max_length {rows['max_length']})"


def report_markdown(name: str, table: str, extra: dict, revision: str | None = None,
                    cfg_hash: str | None = None, made_on: dict | None = None) -> str:
    parts = [f"# Ablations: {name}\n"]
    if revision or cfg_hash:
        parts += [f"Made by git revision `{revision}`, config hash `{cfg_hash}`.\n"]
    if made_on:
        parts += [f"{MADE_ON}{describe_machine(made_on)}.\n"]
    parts += [table, ""]
    if "law_sets" in extra:
        parts += ["## Law stability across induction seeds\n", extra["law_sets"], "",
                  "First-step action agreement on the test episodes:", ""]
        parts += [f"- {pair}: {v:.2f}" for pair, v in extra["first_step_agreement"].items()] + [""]
    if "law_frequency" in extra:
        total = max(1, sum(extra["law_frequency"].values()))
        parts += ["## Law frequency in Full's reflected data\n", "| Law | Share |", "|---|---|"]
        parts += [f"| {n} | {100 * c / total:.1f}% |" for n, c in extra["law_frequency"].items()] + [""]
    if "intervention" in extra:
        iv = extra["intervention"]
        parts += [f"## Intervention: {iv['law']!r} replaced by {iv['by']!r} "
                  f"(first state of {iv['episode_id']})\n", "| Action | no laws | original | replaced |",
                  "|---|---|---|---|"]
        conds = [c for c in ("no_laws", "original", "replaced") if c in iv]
        actions = sorted(set().union(*(iv[c]["actions"] for c in conds)))
        parts += ["| " + " | ".join([a] + [str(iv[c]["actions"].get(a, 0)) if c in iv else "—"
                                           for c in ("no_laws", "original", "replaced")]) + " |"
                  for a in actions] + [""]
    if extra.get("thoughts"):
        parts += ["## Thoughts in the evaluations\n",
                  "| Row | model answers | truncated (no `Action:`) | citing one law | training rows cut to "
                  "max_length |", "|---|---|---|---|---|"]
        parts += [f"| {key} | {t['answers']} | {t.get('truncated', '—')} | {t.get('citing', '—')} | "
                  f"{_cut(t.get('training_rows'))} |" for key, t in extra["thoughts"].items()] + [""]
    if extra.get("behaviour"):
        parts += ["## What the reflected agents decided, per episode\n",
                  "A re-explore explores a room the agent had explored before in the episode; a loop is one right "
                  "after its own explore of that room.\n",
                  "| Row | " + " | ".join(S.BEHAVIOUR).replace("_", "-") + " |",
                  "|---|" + "---|" * len(S.BEHAVIOUR)]
        parts += ["| " + " | ".join([key] + [f"{b['per_episode'][k]:.2f}" for k in S.BEHAVIOUR]) + " |"
                  for key, b in extra["behaviour"].items()] + [""]
    if "seeds" in extra:
        sd = extra["seeds"]
        parts += ["## Complete runs across seeds\n",
                  f"Comp. over {len(sd['runs'])} complete runs ({', '.join(sd['runs'])}): "
                  f"mean {sd['mean']:.3f}, std {sd['std']:.3f}.", ""]
    return "\n".join(parts)
