"""Evaluation configs: YAML files with `key=value` overrides, validated with errors that name the field."""

from __future__ import annotations

import copy
import os
from typing import Any

import yaml

from agents.planners import JAX_PLANNERS, LLM_PLANNERS
from jaxworld import episodes
from jaxworld.text.render import STYLES

DEFAULTS: dict[str, Any] = {
    "name": "eval",
    "split": "tdw24-test",
    "episodes": None,
    "start": 0,
    "batch_size": 64,
    "style": "full",
    "seed": 0,
    "agents": [{"planner": "heuristic"}, {"planner": "heuristic"}],
    "backends": {},
    "sampling": {"temperature": 0.7, "top_p": 1.0, "max_tokens": 64},
    "reask": 1,
    "default_action": "explore",
    "max_invalid": 100,
    "trace_prompts": True,
    "trace_jax_prompts": False,
    "round_frames": 32,  # frames one decision round may advance at most (None: until a decision)
    "world": {},
    "prompt_dir": None,
    "output": "runs/eval",
}
BACKEND_TYPES = ("scripted", "hf", "openai")


def _coerce(raw: str):
    try:
        return yaml.safe_load(raw)
    except yaml.YAMLError:
        return raw


def apply_overrides(cfg: dict, overrides: list[str]) -> dict:
    """`a.b=1`, `agents.0.planner=react`: set nested keys (list indices allowed)."""
    cfg = copy.deepcopy(cfg)
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ValueError(f"override must be key=value, got {item!r}")
        node, parts = cfg, key.split(".")
        for i, part in enumerate(parts):
            last = i == len(parts) - 1
            if isinstance(node, list):
                if not part.isdigit() or int(part) >= len(node):
                    raise ValueError(f"override {key!r}: {part!r} is not an index of a list of {len(node)}")
                part = int(part)
            elif not isinstance(node, dict):
                raise ValueError(f"override {key!r}: cannot descend into {type(node).__name__}")
            if last:
                node[part] = _coerce(raw)
            else:
                if isinstance(node, dict) and part not in node:
                    node[part] = {}
                node = node[part]
    return cfg


def load_config(path: str | None, overrides: list[str] = ()) -> dict:
    cfg = copy.deepcopy(DEFAULTS)
    if path:
        with open(path, encoding="utf-8") as f:
            data = yaml.safe_load(f) or {}
        if not isinstance(data, dict):
            raise ValueError(f"{path}: a config must be a mapping")
        cfg.update(data)
        cfg["_path"] = os.path.abspath(path)
    return validate_eval_config(apply_overrides(cfg, list(overrides)))


def validate_eval_config(cfg: dict) -> dict:
    cfg = {**copy.deepcopy(DEFAULTS), **cfg}
    unknown = sorted(set(cfg) - set(DEFAULTS) - {"_path"})
    if unknown:
        raise ValueError(f"unknown config key(s) {unknown}; allowed: {', '.join(DEFAULTS)}")
    episodes.check_split(cfg["split"])
    if cfg["style"] not in STYLES:
        raise ValueError(f"style must be one of {', '.join(STYLES)}, got {cfg['style']!r}")
    if not isinstance(cfg["agents"], list) or not cfg["agents"]:
        raise ValueError("agents must be a non-empty list of seats like {planner: react, backend: tiny}")
    for i, seat in enumerate(cfg["agents"]):
        if not isinstance(seat, dict) or "planner" not in seat:
            raise ValueError(f"agents.{i} must be a mapping with a 'planner'")
        if seat["planner"] not in LLM_PLANNERS + JAX_PLANNERS:
            raise ValueError(f"agents.{i}.planner must be one of {', '.join(LLM_PLANNERS + JAX_PLANNERS)}, "
                             f"got {seat['planner']!r}")
        extra = sorted(set(seat) - {"planner", "backend", "options"})
        if extra:
            raise ValueError(f"agents.{i}: unknown key(s) {extra}; allowed: planner, backend, options")
    for name, b in (cfg.get("backends") or {}).items():
        if not isinstance(b, dict) or b.get("type") not in BACKEND_TYPES:
            raise ValueError(f"backends.{name}.type must be one of {', '.join(BACKEND_TYPES)}")
    if cfg["default_action"] not in ("explore", "wait", "transport"):
        raise ValueError(f"default_action must be explore, wait or transport, got {cfg['default_action']!r}")
    for key, low in (("batch_size", 1), ("reask", 0), ("max_invalid", 0), ("start", 0)):
        if not isinstance(cfg[key], int) or cfg[key] < low:
            raise ValueError(f"{key} must be an integer >= {low}, got {cfg[key]!r}")
    if cfg["round_frames"] is not None and (not isinstance(cfg["round_frames"], int) or cfg["round_frames"] < 1):
        raise ValueError(f"round_frames must be a positive integer or null, got {cfg['round_frames']!r}")
    if cfg["episodes"] is None:
        cfg["episodes"] = episodes.split_size(cfg["split"]) or 100
    return cfg


def _construct(cls, name: str, spec: dict):
    """cls(**spec), with unknown or missing options named in the error."""
    import inspect

    params = inspect.signature(cls.__init__).parameters
    allowed = [p for p in params if p != "self"]
    unknown = sorted(set(spec) - set(allowed))
    if unknown:
        raise ValueError(f"backends.{name}: unknown option(s) {unknown}; allowed: type, cache, {', '.join(allowed)}")
    missing = [p for p, v in params.items() if p != "self" and v.default is inspect.Parameter.empty and p not in spec]
    if missing:
        raise ValueError(f"backends.{name}: missing option(s) {missing}")
    return cls(**spec)


def build_backends(specs: dict) -> dict:
    """Backend objects from config: scripted (a 'module:function'), hf (a local model folder), openai."""
    import importlib

    from agents.llm.cache import CachedBackend

    out = {}
    for name, spec in specs.items():
        spec = dict(spec)
        kind = spec.pop("type")
        cache = spec.pop("cache", None)
        if kind == "scripted":
            from agents.llm.scripted import ScriptedBackend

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
