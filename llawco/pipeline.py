"""The LLawCo chain: collect -> analyze -> laws -> select -> reflect -> sft -> eval, one artifact each.

    llawco run --config configs/llawco/NAME.yaml

Every stage is skipped when its inputs and settings have not changed, so an interrupted run resumes
where it stopped (the harness itself resumes episode by episode).
"""

from __future__ import annotations

import copy
import os

import yaml

from agents.planners import load_template
from llawco import stages
from llawco.analysts import make_analyst

DEFAULTS = {
    "name": "llawco",
    "run_dir": "runs/llawco",
    "traces": None,  # a harness output folder; or `collect` runs one
    "collect": None,  # {config: eval yaml, overrides: [...]}
    "tau": 1.0,
    "k": 5,
    "analyst": {"kind": "rules"},
    "filter": True,
    "reflect_agents": None,  # e.g. [0]: only these agents' steps become SFT data
    "sft": None,  # SFTConfig fields (model, lora, rank, epochs, ...); data and output are filled in
    "eval": None,  # {config: eval yaml, overrides: [...]} run with the law planner and the adapter
    "prompt_dir": None,
}


def load_pipeline_config(path: str, overrides: list[str] = ()) -> dict:
    from agents.config import apply_overrides

    with open(path, encoding="utf-8") as f:
        data = yaml.safe_load(f) or {}
    unknown = sorted(set(data) - set(DEFAULTS))
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {unknown}; allowed: {', '.join(DEFAULTS)}")
    cfg = apply_overrides({**copy.deepcopy(DEFAULTS), **data}, list(overrides))
    if not (cfg["traces"] or cfg["collect"]):
        raise ValueError(f"{path}: give 'traces' (a harness output folder) or 'collect' (an eval config)")
    if not 0.0 <= float(cfg["tau"]) <= 1.0:
        raise ValueError(f"tau must be in [0, 1], got {cfg['tau']}")
    if not isinstance(cfg["k"], int) or cfg["k"] < 1:
        raise ValueError(f"k must be a positive integer, got {cfg['k']!r}")
    return cfg


def _analyst(cfg: dict):
    spec = dict(cfg["analyst"])
    kind = spec.pop("kind", "rules")
    backend = None
    if kind == "llm":
        from agents.config import build_backends

        backend = build_backends({"analyst": spec.pop("backend")})["analyst"]
    return make_analyst(kind, backend, cfg.get("prompt_dir"), **spec)


def paths(cfg: dict) -> dict[str, str]:
    d = cfg["run_dir"]
    return {k: os.path.join(d, v) for k, v in {
        "traces": "traces", "reasons": "reasons.jsonl", "laws": "laws.yaml", "retained": "retained.jsonl",
        "sft_data": "sft.jsonl", "sft": "sft", "eval": "eval"}.items()}


def collect(cfg: dict, backends=None) -> str:
    """Run the collection config (resumable) unless traces are given; returns the traces folder."""
    if cfg["traces"]:
        return cfg["traces"]
    from agents.config import load_config
    from agents.harness import Harness

    out = paths(cfg)["traces"]
    eval_cfg = load_config(cfg["collect"]["config"], list(cfg["collect"].get("overrides", [])) + [f"output={out}"])
    Harness(eval_cfg, backends).run(progress=True)
    return out


def run(cfg: dict, stages_to_run: tuple[str, ...] | None = None, analyst=None, backends=None) -> dict:
    """Run the chain (or the named stages); returns what each stage produced or that it was skipped."""
    os.makedirs(cfg["run_dir"], exist_ok=True)
    p = paths(cfg)
    analyst = analyst or _analyst(cfg)
    wanted = stages_to_run or ("collect", "analyze", "laws", "select", "reflect", "sft", "eval")
    report: dict[str, object] = {}
    settings = {"analyst": cfg["analyst"], "tau": cfg["tau"]}
    traces = collect(cfg, backends) if "collect" in wanted else (cfg["traces"] or p["traces"])
    report["traces"] = traces
    if "analyze" in wanted:
        ran = stages.cached_stage(p["reasons"], [traces], settings,
                                  lambda: stages.analyze(traces, p["reasons"], analyst, cfg["tau"]))
        report["analyze"] = "ran" if ran else "skipped"
    if "laws" in wanted:
        ran = stages.cached_stage(p["laws"], [p["reasons"]], {**settings, "k": cfg["k"]},
                                  lambda: stages.summarize(p["reasons"], p["laws"], analyst, cfg["k"]))
        report["laws"] = "ran" if ran else "skipped"
    if "select" in wanted:
        ran = stages.cached_stage(p["retained"], [traces, p["laws"]], {**settings, "filter": cfg["filter"]},
                                  lambda: stages.select(traces, p["laws"], p["retained"], analyst, cfg["tau"],
                                                        cfg["filter"]))
        report["select"] = "ran" if ran else "skipped"
    if "reflect" in wanted:
        system = load_template("system", cfg.get("prompt_dir")).safe_substitute().strip()
        agents = tuple(cfg["reflect_agents"]) if cfg["reflect_agents"] is not None else None
        counts = {}

        def build():
            counts.update(stages.reflect(traces, p["laws"], p["retained"], p["sft_data"], analyst, system,
                                         prompt_dir=cfg.get("prompt_dir"), agents=agents))

        ran = stages.cached_stage(p["sft_data"], [traces, p["laws"], p["retained"]],
                                  {**settings, "agents": agents}, build)
        report["reflect"] = counts if ran else "skipped"
    if "sft" in wanted and cfg["sft"]:
        from llawco.sft import SFTConfig, train

        sft_cfg = SFTConfig(**{**cfg["sft"], "data": p["sft_data"], "output": p["sft"]})
        ran = stages.cached_stage(p["sft"], [p["sft_data"]], dict(cfg["sft"]), lambda: train(sft_cfg))
        report["sft"] = "ran" if ran else "skipped"
    if "eval" in wanted and cfg["eval"]:
        from agents.config import load_config
        from agents.harness import Harness

        overrides = list(cfg["eval"].get("overrides", [])) + [f"output={p['eval']}"]
        eval_cfg = load_config(cfg["eval"]["config"], overrides)
        for seat in eval_cfg["agents"]:
            if seat["planner"] == "llawco":
                seat.setdefault("options", {})["laws"] = p["laws"]
                backend = eval_cfg["backends"].get(seat.get("backend"), {})
                if cfg["sft"] and backend.get("type") == "hf":  # the law planner runs on the tuned model
                    if cfg["sft"].get("lora", True):
                        backend["adapter"] = os.path.join(p["sft"], "adapter")
                    else:
                        backend["model"] = os.path.join(p["sft"], "model")
        results = Harness(eval_cfg, backends).run(progress=True)
        report["eval"] = results["table"]
    return report
