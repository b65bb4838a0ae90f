"""The config layer of the three command lines: YAML files, one override syntax, one validator.

- A config is a YAML mapping validated by a pydantic model (unknown keys are refused everywhere).
- Overrides are positional dotted `key=value` items, values read as YAML: `episodes=4`,
  `sampling.temperature=0`, `agents.0.planner=react`, `world.move_frames=10`.
- Paths that name another config file, a law file or a prompt folder (fields typed :data:`ConfigPath`)
  are relative to the config file that holds them, so a shipped config works from any folder; paths of
  runs, models and caches are relative to the working directory, where runs are written.
- Every error is one line that names the file and the field (:class:`ConfigError`, a ValueError); the
  command lines print it and exit with code 2 (`--debug` shows the traceback).
"""

from __future__ import annotations

import copy
import dataclasses
import os
from typing import Annotated, Any, TypeVar

import pydantic
import yaml

from jaxworld import types as T


class ConfigError(ValueError):
    """A config that cannot be used; its message is one line naming the file, the field and what is allowed."""


def resolve_path(value: str | None, info: pydantic.ValidationInfo) -> str | None:
    """A relative path made relative to the config file being validated (the validation context's base)."""
    base = (info.context or {}).get("base")
    if value is None or base is None or os.path.isabs(value):
        return value
    return os.path.normpath(os.path.join(base, value))


# A path to another config-like input (a config, a law file, a prompt folder): relative to the config file.
ConfigPath = Annotated[str, pydantic.AfterValidator(resolve_path)]


class Section(pydantic.BaseModel):
    """A config section: unknown keys refused, values checked on assignment too."""

    model_config = pydantic.ConfigDict(extra="forbid", validate_assignment=True)


M = TypeVar("M", bound=pydantic.BaseModel)


def read_yaml(path: str) -> dict:
    """A YAML mapping from a file ({} for an empty file); ConfigError for a missing file, bad YAML or a
    file that is not a mapping."""
    try:
        with open(path, encoding="utf-8") as f:
            data = yaml.safe_load(f)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a folder, not a config file") from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
        raise ConfigError(f"{path}: not valid YAML{where}: {getattr(e, 'problem', None) or e}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a config must be a mapping of keys to values, got {type(data).__name__}")
    return data


def _value(raw: str) -> Any:
    try:
        return yaml.safe_load(raw)
    except yaml.YAMLError:
        return raw


def apply_overrides(data: dict, overrides: list[str] | tuple[str, ...]) -> dict:
    """A copy of `data` with dotted `key=value` overrides set (list indices allowed: `agents.0.planner`)."""
    data = copy.deepcopy(data)
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key or any(not p for p in key.split(".")):
            raise ConfigError(f"override must be key=value (dotted keys for nested fields), got {item!r}")
        node: Any = data
        parts = key.split(".")
        for i, part in enumerate(parts):
            last = i == len(parts) - 1
            if isinstance(node, list):
                if not part.isdigit() or int(part) >= len(node):
                    raise ConfigError(f"override {key!r}: {part!r} is not an index of a list of {len(node)}")
                part = int(part)
            elif not isinstance(node, dict):
                raise ConfigError(f"override {key!r}: {'.'.join(parts[:i])} is a {type(node).__name__}, "
                                  f"not a section")
            if last:
                node[part] = _value(raw)
            else:
                if isinstance(node, dict) and node.get(part) is None:
                    node[part] = {}
                node = node[part]
    return data


def _error_line(err: pydantic.ValidationError, source: str) -> str:
    first = err.errors(include_url=False)[0]
    loc = ".".join(str(p) for p in first["loc"]) or "(top level)"
    msg = first["msg"]
    if first["type"] == "extra_forbidden":
        msg = "unknown key"
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, "):]
    got = first.get("input")
    shown = "" if first["type"] in ("missing", "extra_forbidden") or isinstance(got, (dict, list)) else f" (got {got!r})"
    more = f" (and {err.error_count() - 1} more)" if err.error_count() > 1 else ""
    return f"{source}: {loc}: {msg}{shown}{more}"


def validate(model: type[M], data: dict, source: str = "config", base: str | None = None) -> M:
    """`model` from `data`, or a one-line ConfigError naming `source` and the field. `base`: the folder that
    relative ConfigPath fields are resolved against (the config file's folder)."""
    try:
        return model.model_validate(data, context={"base": base})
    except pydantic.ValidationError as e:
        raise ConfigError(_error_line(e, source)) from None


def load(model: type[M], path: str | None, overrides: list[str] | tuple[str, ...] = (),
         defaults: dict | None = None) -> M:
    """A config file (or only `defaults` when `path` is None) with overrides, validated by `model`."""
    data = dict(defaults or {})
    if path:
        data.update(read_yaml(path))
    data = apply_overrides(data, list(overrides))
    base = os.path.dirname(os.path.abspath(path)) if path else None
    return validate(model, data, path or "config", base)


_PARAM_FIELDS = {f.name: f for f in dataclasses.fields(T.Params)}


def world_params(changes: dict | None, base: T.Params | None = None, where: str = "world") -> T.Params:
    """World Params with `changes` (field -> value) applied: unknown fields and values of the wrong type or
    out of range raise a ConfigError naming `where.field` and what is allowed."""
    base = base or T.Params()
    changes = dict(changes or {})
    out = {}
    for key, value in changes.items():
        if key not in _PARAM_FIELDS:
            raise ConfigError(f"{where}.{key}: unknown world parameter; allowed: {', '.join(_PARAM_FIELDS)}")
        current = getattr(base, key)
        if isinstance(current, bool):
            if not isinstance(value, bool):
                raise ConfigError(f"{where}.{key}: must be true or false (got {value!r})")
        elif isinstance(current, tuple):
            if isinstance(value, int) and not isinstance(value, bool):
                value = (value,)
            elif isinstance(value, str):
                try:
                    value = tuple(int(v) for v in value.split(",") if v.strip())
                except ValueError:
                    raise ConfigError(f"{where}.{key}: must be a list of integers (got {value!r})") from None
            elif isinstance(value, (list, tuple)) and all(isinstance(v, int) and not isinstance(v, bool) for v in value):
                value = tuple(value)
            else:
                raise ConfigError(f"{where}.{key}: must be a list of integers (got {value!r})")
        elif not isinstance(value, int) or isinstance(value, bool):
            raise ConfigError(f"{where}.{key}: must be an integer (got {value!r})")
        out[key] = value
    try:
        return base.replace(**out)
    except ValueError as e:
        raise ConfigError(f"{where}: {e}") from None
