"""Evaluation configs (`agents eval`): a typed schema over YAML files with `key=value` overrides; see
:mod:`jaxworld.config` for the rules every config of the project follows.

    cfg = load_config("configs/eval/react_tiny.yaml", ["episodes=4", "sampling.temperature=0"])
"""

from __future__ import annotations

import importlib
import inspect
from typing import Any, Literal

import pydantic

from agents.llm.cache import CachedBackend
from agents.llm.scripted import ScriptedBackend
from agents.planners import planner_names
from jaxworld import episodes, policies
from jaxworld.config import ConfigError, ConfigPath, Section, load, validate, world_params
from jaxworld.text.render import STYLES



class SeatConfig(Section):
    """One seat of the team: agent i plays seat i % len(agents)."""

    planner: str
    backend: str | None = None
    options: dict[str, Any] = {}

    @pydantic.field_validator("planner")
    @classmethod
    def _known(cls, v: str) -> str:
        allowed = planner_names() + policies.NAMES
        if v not in allowed:
            raise ValueError(f"must be one of {', '.join(allowed)}")
        return v


class SamplingConfig(Section):
    """CoELA's TDW-MAT defaults: temperature 0.7, top_p 1.0, 64 new tokens."""

    temperature: float = pydantic.Field(0.7, ge=0.0, le=5.0)
    top_p: float = pydantic.Field(1.0, gt=0.0, le=1.0)
    max_tokens: int = pydantic.Field(64, ge=1, le=8192)
    stop: tuple[str, ...] = ()


class BackendConfig(pydantic.BaseModel):
    """A backend: its type, an optional response cache, and the type's own options (checked when built)."""

    model_config = pydantic.ConfigDict(extra="allow")
    type: Literal["scripted", "hf", "openai"]
    cache: str | None = None


class EvalConfig(Section):
    name: str = "eval"
    split: str = "tdw24-test"
    episodes: int | None = pydantic.Field(None, ge=1)  # None: the whole split (100 for the endless ones)
    start: int = pydantic.Field(0, ge=0)
    batch_size: int = pydantic.Field(64, ge=1)
    style: Literal[STYLES] = "full"  # type: ignore[valid-type]
    # The explore option also names the room's status ("explore current room <Kitchen> (5000), fully
    # explored"), in every menu of the run, JAX seats' traced prompts included.
    explore_status: bool = False
    seed: int = 0
    agents: list[SeatConfig] = pydantic.Field(
        default_factory=lambda: [SeatConfig(planner="heuristic"), SeatConfig(planner="heuristic")], min_length=1)
    backends: dict[str, BackendConfig] = {}
    sampling: SamplingConfig = SamplingConfig()
    reask: int = pydantic.Field(1, ge=0)
    default_action: Literal["explore", "wait", "transport"] = "explore"
    max_invalid: int = pydantic.Field(100, ge=0)
    trace_prompts: bool = True
    trace_jax_prompts: bool = False
    round_frames: int | None = pydantic.Field(32, ge=1)  # frames one decision round may advance at most
    world: dict[str, Any] = {}  # world Params fields (jaxworld.types.Params)
    prompt_dir: ConfigPath | None = None
    output: str = "runs/eval"

    @pydantic.field_validator("split")
    @classmethod
    def _split(cls, v: str) -> str:
        episodes.check_split(v)
        return v

    @pydantic.field_validator("world")
    @classmethod
    def _world(cls, v: dict) -> dict:
        if "omniscient" in v:
            raise ValueError("omniscient: the oracle's seats see everything (planner: oracle); it is not set by hand")
        world_params(v)  # raises naming the field
        return v

    @pydantic.model_validator(mode="after")
    def _defaults(self) -> "EvalConfig":
        if self.episodes is None:
            self.episodes = episodes.split_size(self.split) or 100
        return self


def load_config(path: str | None, overrides: list[str] | tuple[str, ...] = ()) -> dict:
    """An eval config file with overrides, validated, as a plain dict (the harness hashes and saves it)."""
    return load(EvalConfig, path, overrides).model_dump()


def validate_eval_config(cfg: dict | EvalConfig) -> dict:
    """A config given as a mapping (or an EvalConfig), validated with defaults filled in."""
    if isinstance(cfg, EvalConfig):
        return cfg.model_dump()
    return validate(EvalConfig, cfg, "config").model_dump()


def _construct(cls, name: str, spec: dict):
    """cls(**spec), with unknown or missing options named in the error."""
    params = inspect.signature(cls.__init__).parameters
    allowed = [p for p in params if p != "self"]
    unknown = sorted(set(spec) - set(allowed))
    if unknown:
        raise ConfigError(f"backends.{name}: unknown option(s) {unknown}; allowed: type, cache, {', '.join(allowed)}")
    missing = [p for p, v in params.items() if p != "self" and v.default is inspect.Parameter.empty and p not in spec]
    if missing:
        raise ConfigError(f"backends.{name}: missing option(s) {missing}")
    return cls(**spec)


def build_backends(specs: dict) -> dict:
    """Backend objects from config: scripted (a 'module:function'), hf (a local model folder), openai.
    (hf and openai are imported when asked for: torch and the openai client are heavy.)"""
    out = {}
    for name, spec in specs.items():
        spec = dict(spec)
        kind = spec.pop("type")
        cache = spec.pop("cache", None)
        if kind == "scripted":
            module, _, fn = spec.pop("function", "agents.llm.scripted:first_option").partition(":")
            backend = ScriptedBackend(getattr(importlib.import_module(module), fn), name=name)
        elif kind == "hf":
            from agents.llm.hf import HFBackend

            backend = _construct(HFBackend, name, spec)
        else:
            from agents.llm.openai_backend import OpenAIBackend

            backend = _construct(OpenAIBackend, name, spec)
        out[name] = CachedBackend(backend, cache) if cache else backend
    return out
