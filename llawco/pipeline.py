"""The LLawCo chain: collect -> analyze -> laws -> select -> reflect -> sft -> eval, one artifact each.

    llawco run --config configs/llawco/NAME.yaml

Every stage is skipped when its inputs and settings have not changed, so an interrupted run resumes
where it stopped (the harness itself resumes episode by episode).
"""

from __future__ import annotations

import dataclasses
import os
from typing import Literal

import pydantic

from agents.config import build_backends, load_config
from agents.harness import Harness
from agents.planners import LLMPlanner
from jaxworld.policies import NAMES as _JAX_PLANNERS
from jaxworld.config import ConfigPath, Section, load, resolve_path, validate
from jaxworld.files import check_writable
from llawco import backbone, stages
from llawco.analysts import make_analyst
from llawco.backbone import BackboneConfig
from llawco.inference import LLawCoPlanner
from llawco.laws import load_laws, save_laws
from llawco.sections import PLANNERS, AblateConfig, RunSection
from llawco.sft import (SFTConfig, SFTSettings, learned_settings, load_rows, served_base, train,
                        without_added_defaults)

class AnalystConfig(pydantic.BaseModel):
    """Who writes reasons, laws, verdicts and thoughts: `rules`, or `llm` with a `backend`; the analyst's
    own options beside (checked when it is made)."""

    model_config = pydantic.ConfigDict(extra="allow")
    kind: Literal["rules", "llm"] = "rules"


class PipelineSFT(SFTSettings):
    """The pipeline's `sft` section: how every variant is fine-tuned, and what is mixed into its data."""

    # Rehearsal: this many rows of the backbone's own imitation data, drawn with `seed`, are mixed into
    # each variant's SFT data (the same rows for every variant), so that a few hundred selected rows shift
    # the backbone without it unlearning the rest. 0: the variant's rows alone.
    replay: int = pydantic.Field(0, ge=0)


class PipelineConfig(Section):
    name: str = "llawco"
    run_dir: str = "runs/llawco"
    traces: str | None = None  # a harness output folder; or `collect` runs one
    collect: RunSection | None = None
    tau: float = pydantic.Field(1.0, ge=0.0, le=1.0)
    k: pydantic.PositiveInt = 5
    analyst: AnalystConfig = AnalystConfig()
    filter: bool = True
    reflect_agents: list[int] | None = None  # e.g. [0]: only these agents' steps become SFT data
    sft: PipelineSFT | None = None  # data and output are filled in
    eval: RunSection | None = None  # run with the law planner and the adapter
    prompt_dir: ConfigPath | None = None
    # A backbone trained here by behaviour cloning (llawco.backbone); when given, SFT starts from it and
    # every hf backend of the eval config runs it.
    backbone: BackboneConfig | None = None
    answers: Literal["letters", "texts"] = "letters"  # how the law planner answers the menu
    # Law-set variants (the paper's ablations)
    laws_mode: Literal["induced", "manual", "induced+manual"] = "induced"
    manual_laws: ConfigPath | None = None  # a law file written by hand
    inference_laws: str | None = None  # None: the training laws; "manual": the manual file; or a law file
    law_source: Literal["failures", "mixed"] = "failures"  # mixed: lessons from successful episodes too
    law_seed: int | None = None  # a law-induction seed: the analyst sees a seeded share of the reasons
    law_sample: float = pydantic.Field(0.8, gt=0.0, le=1.0)
    with_laws: bool = True  # False: w/o Laws (ReAct prompt, no law-citing thought)
    thought: bool = True  # False: the law-aligned selection, trained and played without a thought (ReAct)
    # The planner a law seat plays when it is not law-guided (w/o Laws, the backbone rows)
    planner: Literal[tuple(PLANNERS)] = "react"  # type: ignore[valid-type]
    # Who plays the LLM seats in the evaluation: the model, or the collection's population seat (the
    # behaviour policies themselves, the study's `population` row).
    student: Literal["model", "population"] = "model"
    rag: bool = False  # the eval prompt shows the most similar training example (w/o SFT + RAG)
    eval_dir: str | None = None  # where the evaluation writes (default run_dir/eval)
    register_adapters: bool = False  # load each tuned adapter into the eval config's vLLM servers first
    sft_cache: str | None = None  # trained adapters keyed by their data and settings, shared by variants
    ablate: AblateConfig | None = None  # see llawco.ablate; `llawco run` runs them after the chain

    @pydantic.field_validator("inference_laws")
    @classmethod
    def _inference_laws(cls, v, info: pydantic.ValidationInfo):
        return v if v == "manual" else resolve_path(v, info)  # "manual": the manual law file

    @pydantic.model_validator(mode="after")
    def _consistent(self) -> "PipelineConfig":
        if not (self.traces or self.collect):
            raise ValueError("give 'traces' (a harness output folder) or 'collect' (an eval config)")
        if (self.laws_mode != "induced" or self.inference_laws == "manual") and not self.manual_laws:
            raise ValueError(f"laws_mode {self.laws_mode!r} / inference_laws {self.inference_laws!r} need "
                             f"manual_laws: a law file")
        if self.sft is not None and self.sft.replay and self.backbone is None:
            raise ValueError(f"sft.replay: {self.sft.replay} replays a backbone's imitation rows, and this "
                             f"config has no backbone (give a backbone section, or sft.replay: 0)")
        return self


def load_pipeline_config(path: str, overrides: list[str] | tuple[str, ...] = ()) -> dict:
    """A pipeline config file with overrides, validated, as a plain dict (stages hash their settings)."""
    return load(PipelineConfig, path, overrides).model_dump()


def validate_pipeline_config(cfg: dict, source: str = "config") -> dict:
    """A pipeline config given as a mapping, validated with defaults filled in."""
    return validate(PipelineConfig, cfg, source).model_dump()


def _analyst(cfg: dict):
    spec = dict(cfg["analyst"])
    kind = spec.pop("kind", "rules")
    backend = None
    if kind == "llm":
        backend = build_backends({"analyst": spec.pop("backend")})["analyst"]
    elif cfg.get("reflect_agents") is not None:
        spec.setdefault("agents", list(cfg["reflect_agents"]))  # the rules watch the reflected agents only
    return make_analyst(kind, backend, cfg.get("prompt_dir"), **spec)


def paths(cfg: dict) -> dict[str, str]:
    d = cfg["run_dir"]
    out = {k: os.path.join(d, v) for k, v in {
        "traces": "traces", "reasons": "reasons.jsonl", "laws": "laws.yaml", "retained": "retained.jsonl",
        "sft_data": "sft.jsonl", "sft": "sft", "eval": "eval", "backbone": "backbone"}.items()}
    if cfg.get("eval_dir"):
        out["eval"] = cfg["eval_dir"]
    if cfg.get("backbone") and cfg["backbone"].get("dir"):
        out["backbone"] = cfg["backbone"]["dir"]
    return out


def check_outputs(cfg: dict) -> None:
    """Fail now, naming the path, when a folder this config writes to cannot be written (the run folder,
    the evaluation's results, the backbone, the SFT cache), not after hours of earlier stages."""
    p = paths(cfg)
    check_writable(p["laws"])  # the run folder: reasons, laws, retained, SFT data, collected traces
    if cfg.get("eval"):
        check_writable(os.path.join(p["eval"], "results.json"))
    if cfg.get("backbone"):
        check_writable(os.path.join(p["backbone"], "model.meta.json"))
    if cfg.get("sft") and cfg.get("sft_cache"):
        check_writable(os.path.join(cfg["sft_cache"], "adapter.meta.json"))


def backbone_model(cfg: dict) -> str | None:
    """The folder of the backbone model this config builds (None without a backbone)."""
    return os.path.join(paths(cfg)["backbone"], "model") if cfg.get("backbone") else None


def backbone_settings(bb: dict) -> dict:
    """The backbone section's settings in the backbone's cache key. Options at their defaults stay out, so
    that backbones built before the options keep their keys."""
    keyed = stages.without_defaults({k: v for k, v in bb.items() if k not in ("eval", "dir")},
                                    {"room_fact": "left", **backbone.ADDED_AT_DEFAULT})
    if isinstance(keyed.get("sft"), dict):
        keyed["sft"] = without_added_defaults(keyed["sft"])
    return keyed


def played_model_dir(cfg: dict) -> str | None:
    """The folder where the model a variant plays was trained: its SFT folder, else the backbone's (None
    when the population itself plays, or no model is trained here)."""
    if cfg.get("student") == "population":
        return None
    if cfg.get("sft"):
        return sft_dir(cfg)
    return paths(cfg)["backbone"] if cfg.get("backbone") else None


def _sft_settings(cfg: dict) -> dict:
    settings = {**learned_settings(cfg["sft"]), "backbone": paths(cfg)["backbone"] if cfg["backbone"] else None}
    return stages.without_defaults(settings, {"replay": 0})  # adapters trained before the option keep their keys


def _sft_inputs(cfg: dict) -> list[str]:
    """The files an adapter is trained from: the SFT data, and the backbone's rows it replays."""
    p = paths(cfg)
    return [p["sft_data"]] + ([backbone.imitation_data(p["backbone"])] if cfg["sft"].get("replay") else [])


def sft_dir(cfg: dict) -> str:
    """Where the adapter of this config lives: run_dir/sft, or a folder of the shared cache keyed by the
    SFT data and settings (variants with the same data then train once)."""
    p = paths(cfg)
    if not cfg.get("sft_cache"):
        return p["sft"]
    key = stages.stage_key(_sft_inputs(cfg), _sft_settings(cfg))[:16]
    return os.path.join(cfg["sft_cache"], key)


def _training_data(cfg: dict) -> str:
    """The file SFT trains on: the SFT data, or with `sft.replay` that data and the replayed backbone rows
    (written beside it)."""
    p = paths(cfg)
    replay = cfg["sft"].get("replay", 0)
    if not replay:
        return p["sft_data"]
    rows = load_rows(p["sft_data"]) + backbone.replay_rows(p["backbone"], replay, cfg["sft"].get("seed", 0))
    mixed = p["sft_data"][: -len(".jsonl")] + ".replay.jsonl"
    stages._write_jsonl(mixed, rows)
    return mixed


def _laws_for_training(cfg: dict, induced: list) -> list:
    if cfg["laws_mode"] == "induced":
        return induced
    manual = load_laws(cfg["manual_laws"])
    if cfg["laws_mode"] == "manual":
        return manual
    names = {l.name for l in induced}
    return induced + [l for l in manual if l.name not in names]


def inference_laws(cfg: dict) -> str:
    p = paths(cfg)
    if cfg["inference_laws"] is None:
        return p["laws"]
    return cfg["manual_laws"] if cfg["inference_laws"] == "manual" else cfg["inference_laws"]


def collect(cfg: dict, backends=None) -> str:
    """Run the collection config (resumable) unless traces are given; returns the traces folder."""
    if cfg["traces"]:
        return cfg["traces"]
    out = paths(cfg)["traces"]
    eval_cfg = load_config(cfg["collect"]["config"], list(cfg["collect"].get("overrides", [])) + [f"output={out}"])
    Harness(eval_cfg, backends).run(progress=True)
    return out


def run(cfg: dict, stages_to_run: tuple[str, ...] | None = None, analyst=None, backends=None) -> dict:
    """Run the chain (or the named stages); returns what each stage produced or that it was skipped."""
    check_outputs(cfg)
    p = paths(cfg)
    analyst = analyst or _analyst(cfg)
    wanted = stages_to_run or ("collect", "backbone", "analyze", "laws", "select", "reflect", "sft", "eval")
    report: dict[str, object] = {}
    settings = {"analyst": cfg["analyst"], "tau": cfg["tau"]}
    traces = cfg["traces"] or p["traces"]
    if "collect" in wanted or not os.path.isdir(traces):
        traces = collect(cfg, backends)
    report["traces"] = traces
    model = backbone_model(cfg)
    if cfg["backbone"]:
        bb = cfg["backbone"]
        bb_traces = bb["traces"] or traces
        if "backbone" in wanted:
            bb_inputs = [bb_traces] + ([cfg["manual_laws"]] if cfg.get("manual_laws") else [])  # the law pool
            ran = stages.cached_stage(model, bb_inputs, backbone_settings(bb),
                                      lambda: backbone.build(bb, bb_traces, p["backbone"], cfg.get("prompt_dir"),
                                                                     cfg.get("manual_laws")))
            report["backbone"] = "ran" if ran else "skipped"
            if bb["eval"]:
                results = backbone.evaluate(bb, model, os.path.join(p["backbone"], "eval"), backends)
                report["backbone_eval"] = results["table"]
    if "analyze" in wanted:
        mixed = cfg["law_source"] == "mixed"
        counts = {}
        ran = stages.cached_stage(p["reasons"], [traces], {**settings, "mixed": mixed, "agents": cfg["reflect_agents"]},
                                  lambda: counts.update(stages.analyze(traces, p["reasons"], analyst, cfg["tau"], mixed)))
        report["analyze"] = counts if ran else "skipped"
    if "laws" in wanted:
        law_settings = {**settings, "k": cfg["k"], "mode": cfg["laws_mode"], "seed": cfg["law_seed"],
                        "sample": cfg["law_sample"], "agents": cfg["reflect_agents"]}
        inputs = [p["reasons"], traces] + ([cfg["manual_laws"]] if cfg["laws_mode"] != "induced" else [])

        def build_laws():
            induced = ([] if cfg["laws_mode"] == "manual" else
                       stages.summarize(p["reasons"], p["laws"], analyst, cfg["k"], cfg["law_seed"], cfg["law_sample"],
                                        traces, cfg["tau"]))
            save_laws(p["laws"], _laws_for_training(cfg, induced))

        ran = stages.cached_stage(p["laws"], inputs, law_settings, build_laws)
        report["laws"] = "ran" if ran else "skipped"
    if "select" in wanted:
        ran = stages.cached_stage(p["retained"], [traces, p["laws"]],
                                  {**settings, "filter": cfg["filter"], "with_laws": cfg["with_laws"],
                                   "agents": cfg["reflect_agents"]},
                                  lambda: stages.select(traces, p["laws"], p["retained"], analyst, cfg["tau"],
                                                        cfg["filter"], cfg["with_laws"]))
        report["select"] = "ran" if ran else "skipped"
    if "reflect" in wanted:
        agents = tuple(cfg["reflect_agents"]) if cfg["reflect_agents"] is not None else None
        counts = {}

        def build():
            counts.update(stages.reflect(traces, p["laws"], p["retained"], p["sft_data"], analyst,
                                         prompt_dir=cfg.get("prompt_dir"), agents=agents, answers=cfg["answers"],
                                         with_laws=thinks(cfg)))

        ran = stages.cached_stage(p["sft_data"], [traces, p["laws"], p["retained"]],
                                  {**settings, "agents": agents, "answers": cfg["answers"],
                                   "with_laws": thinks(cfg)}, build)
        report["reflect"] = counts if ran else "skipped"
    tuned = None
    if cfg["sft"] and ("sft" in wanted or "eval" in wanted):
        tuned = sft_dir(cfg)
        if "sft" in wanted:
            base = model or cfg["sft"].get("model")
            if not base:
                raise ValueError("sft.model is missing (or give a backbone): the model to fine-tune")
            settings = {k: v for k, v in cfg["sft"].items() if k != "replay"}
            ran = stages.cached_stage(tuned, _sft_inputs(cfg), _sft_settings(cfg), lambda: train(SFTConfig(
                **{**settings, "model": base, "data": _training_data(cfg), "output": tuned})))
            report["sft"] = "ran" if ran else "skipped"
    if "eval" in wanted and cfg["eval"]:
        results = evaluate(cfg, model, tuned, backends)
        report["eval"] = results["table"]
        report["unscored"] = results["asked"] - results["scored"]
    return report


# The law planner's own options, which the rows without laws or thought (a ReAct seat) do not take.
LAW_PLANNER_OPTIONS = tuple(sorted({f.name for f in dataclasses.fields(LLawCoPlanner)}
                                   - {f.name for f in dataclasses.fields(LLMPlanner)}))


def thinks(cfg: dict) -> bool:
    """Whether the variant trains and plays the law-citing thought (w/o Laws and w/o thought do not)."""
    return cfg["with_laws"] and cfg.get("thought", True)


def eval_config(cfg: dict, model: str | None, tuned: str | None) -> dict:
    """The eval config of a pipeline config: law planner seats get the law file (and the retrieval data),
    hf backends run the backbone with the tuned adapter; w/o Laws turns law seats into ReAct seats."""
    p = paths(cfg)
    overrides = list(cfg["eval"].get("overrides", [])) + [f"output={p['eval']}"]
    eval_cfg = load_config(cfg["eval"]["config"], overrides)
    if cfg.get("student") == "population":
        return _population_eval(cfg, eval_cfg)
    for seat in eval_cfg["agents"]:
        if seat["planner"] != "llawco":
            continue
        options = seat.setdefault("options", {})
        options.setdefault("answers", cfg["answers"])
        if thinks(cfg):
            options["laws"] = inference_laws(cfg)
            if options.get("thought_decoding") == "observed":  # the facts as reflection wrote them
                for key in ("room_fact", "thoughts"):
                    if key in cfg["analyst"]:
                        options.setdefault(key, cfg["analyst"][key])
            if cfg["rag"]:
                options["examples"] = p["sft_data"]
        else:
            seat["planner"] = cfg.get("planner", "react")
            for key in LAW_PLANNER_OPTIONS:  # a ReAct (or RoCo, ...) seat has no laws to cite or decode
                options.pop(key, None)
        backend = eval_cfg["backends"].get(seat.get("backend"), {})
        if backend.get("type") == "openai" and tuned:
            # A served model: the tuned adapter is asked for by its LoRA name (see register_adapter).
            backend["model"] = adapter_name(tuned)
        if backend.get("type") != "hf":
            continue
        if model:
            backend["model"] = model
        if tuned:  # the law planner runs on the tuned model
            if cfg["sft"].get("lora", True):
                backend["adapter"] = os.path.join(tuned, "adapter")
                if served_base(tuned):  # modules trained in full live in the adapter's own base
                    backend["model"] = served_base(tuned)
            else:
                backend["model"] = os.path.join(tuned, "model")
    return eval_cfg


def population_seats(cfg: dict) -> list[tuple[int, dict]]:
    """(index, seat) of every population seat of the pipeline's collection config ([] without one)."""
    if not cfg.get("collect"):
        return []
    collect_cfg = load_config(cfg["collect"]["config"], list(cfg["collect"].get("overrides", [])))
    return [(i, s) for i, s in enumerate(collect_cfg["agents"]) if s["planner"] == "population"]


def _population_eval(cfg: dict, eval_cfg: dict) -> dict:
    """The eval config with its LLM seats played by the collection's population seat (no backend left)."""
    seats = population_seats(cfg)
    if not seats:
        raise ValueError("student: population needs a collect section whose config has a population seat")
    seat = seats[0][1]
    jax_seats = set(_JAX_PLANNERS)
    eval_cfg["agents"] = [s if s["planner"] in jax_seats else dict(seat) for s in eval_cfg["agents"]]
    eval_cfg["backends"] = {}
    return eval_cfg


def adapter_name(tuned: str) -> str:
    """The LoRA name a served adapter goes by: `llawco-` and its folder name (the SFT cache key)."""
    return "llawco-" + os.path.basename(os.path.normpath(tuned))


def register_adapter(base_urls, tuned: str, timeout: float = 60.0) -> str:
    """Load the tuned LoRA adapter into running vLLM servers (`/v1/load_lora_adapter`; start vLLM with
    `--enable-lora` and VLLM_ALLOW_RUNTIME_LORA_UPDATING=True; the servers must see the same path).
    Returns the LoRA name; an adapter a server already has is fine."""
    import json as _json
    import urllib.error
    import urllib.request

    name = adapter_name(tuned)
    adapter = os.path.abspath(os.path.join(tuned, "adapter"))
    body = _json.dumps({"lora_name": name, "lora_path": adapter}).encode()
    for url in [base_urls] if isinstance(base_urls, str) else base_urls:
        _check_served_base(url, adapter, timeout)
        req = urllib.request.Request(url.rstrip("/") + "/load_lora_adapter", body, {"Content-Type": "application/json"})
        try:
            urllib.request.urlopen(req, timeout=timeout).read()
        except urllib.error.HTTPError as e:
            detail = e.read().decode(errors="replace")
            if "already" not in detail.lower():
                raise ValueError(f"{url}: could not load adapter {name}: {e.code} {detail[:300]}") from e
        except urllib.error.URLError as e:
            raise ValueError(f"{url}: could not load adapter {name}: {e.reason}") from e
    return name


def _check_served_base(url: str, adapter: str, timeout: float) -> None:
    """Refuse to load an adapter into a server whose base model (the `root` of its model without a parent
    in `/v1/models`, as vLLM lists it) is not the adapter's base, naming both; no check where the server
    lists no such root."""
    import json as _json
    import urllib.error
    import urllib.request

    try:
        with urllib.request.urlopen(url.rstrip("/") + "/models", timeout=timeout) as r:
            listed = _json.load(r).get("data", [])
    except (urllib.error.URLError, ValueError):
        return  # a server that does not list its models (the load request itself says if it is down)
    roots = [m.get("root") for m in listed if not m.get("parent") and m.get("root")]
    if roots:
        from agents.llm.hf import check_adapter_base  # (torch: only when an adapter is loaded)

        check_adapter_base(adapter, roots[0])


def evaluate(cfg: dict, model: str | None, tuned: str | None, backends=None) -> dict:
    eval_cfg = eval_config(cfg, model, tuned)
    if tuned and cfg.get("register_adapters"):
        for spec in eval_cfg["backends"].values():
            if spec.get("type") == "openai":
                register_adapter(spec.get("base_urls", "http://127.0.0.1:8000/v1"), tuned)
    return Harness(eval_cfg, backends).run(progress=True)
