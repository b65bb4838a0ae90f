"""Reading harness traces for the law pipeline: records, the success split, and action histories as text."""

from __future__ import annotations

import functools
import glob
import json
import os

import jax

from jaxworld import episodes
from jaxworld.gym_env import compiled
from jaxworld import types as T
from jaxworld.text.host import HostBatch
from jaxworld.text.render import action_text


def load_records(folder: str) -> list[dict]:
    """The final record of every episode in a harness output folder (later lines win), in id order."""
    paths = sorted(glob.glob(os.path.join(folder, "traces-*.jsonl")))
    if not paths:
        raise ValueError(f"no traces-*.jsonl in {folder!r}: run `agents eval` there first")
    recs = {}
    for path in paths:
        with open(path, encoding="utf-8") as f:
            for line in f:
                try:
                    rec = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if rec.get("status") != "backend_error":
                    recs[rec["episode_id"]] = rec
    return [recs[k] for k in sorted(recs)]


def rho(rec: dict) -> float:
    """Transport rate of an episode record."""
    return float(rec["metrics"]["transport_rate"])


def split(records: list[dict], tau: float) -> tuple[list[dict], list[dict]]:
    """(failed, successful): rho < tau fails."""
    return [r for r in records if rho(r) < tau], [r for r in records if rho(r) >= tau]


@functools.lru_cache(maxsize=4096)
def host_episode(episode_id: str) -> dict:
    """The host episode of `episode_id` at reset (labels, first menu and observation), cached."""
    spec = jax.tree.map(lambda x: x[0], episodes.specs([episode_id]))
    return HostBatch(compiled(T.Params())["reset"](spec), T.Params(), batched=False).episode(0)


_SKILL_CODE = {s.name.lower(): int(s) for s in T.Skill}


def command_text(episode_id: str, command: dict) -> str:
    """A traced command in the menu's words, with `<name> (id)` labels of that episode."""
    if command["skill"] == "send_message":
        return f"send a message: {command.get('text', '')}"
    code = _SKILL_CODE.get(command["skill"])
    if code is None:
        return "an invalid action"
    return action_text(host_episode(episode_id), code, command.get("arg0", 0), command.get("arg1", 0))


def action_history(rec: dict, agent: int) -> list[str]:
    """One line per decision of `agent`: `frame F: <action> (result)`."""
    return [f"frame {d['frame']}: {command_text(rec['episode_id'], d['command'])} ({d.get('result', 'running')})"
            for d in rec["decisions"] if d["agent"] == agent]


def agents_of(rec: dict) -> list[int]:
    return sorted({d["agent"] for d in rec["decisions"]})


def episode_text(rec: dict) -> str:
    """Both agents' histories and the outcome, as the failure and alignment prompts show them."""
    lines = [f"Episode {rec['episode_id']}: delivered {rec['metrics']['delivered']} of {T.NUM_TARGETS} "
             f"in {rec['metrics']['frames']} frames ({rec['status']})."]
    for a in agents_of(rec):
        lines.append(f"{T.AGENT_NAMES[a]}'s actions:")
        lines += ["  " + line for line in action_history(rec, a)[:80]]
    return "\n".join(lines)
