"""Trace records (schema 2): what each agent of an episode was shown, what it answered, what it did.

The world's own format for played episodes, whoever played them (the harness of :mod:`agents` writes
them; the law pipeline and the viewers read them), so every layer reads the same records.

One JSON line per finished episode, in `traces-NNNNN.jsonl` files of a run folder. :class:`TraceWriter`
is the only writer and :func:`read_records` the only reader; everything downstream (resuming, the law
pipeline, studies) reads :class:`EpisodeRecord` objects and never re-runs the world to recover labels.

A decision record carries the menu the agent was asked on (its lines), the option it chose (letter, text
and command), its thought, the raw answers, the messages it had received since its previous decision,
and the outcome of the skill (filled in when the skill ends). An episode record carries the world
version and the world params of the run, so that analyses use the world the run had.
"""

from __future__ import annotations

import dataclasses
import glob
import json
import os
from typing import Iterator, NamedTuple

SCHEMA = 2
STATUSES = ("completed", "frame_limit", "aborted", "backend_error")
UNSCORED = ("backend_error",)  # statuses that end an episode for a reason outside the agents' play


class Command(NamedTuple):
    """A skill command as traced: the skill's name, its arguments and a message's text. (Tuples of plain
    values: the garbage collector stops tracking them, and a long run holds millions.)"""

    skill: str
    arg0: int = 0
    arg1: int = 0
    text: str = ""

    def to_json(self) -> dict:
        return {"skill": self.skill, "arg0": self.arg0, "arg1": self.arg1, "text": self.text}

    @classmethod
    def from_json(cls, d: dict) -> "Command":
        return cls(d["skill"], d.get("arg0", 0), d.get("arg1", 0), d.get("text", ""))


class Choice(NamedTuple):
    """The option taken: its letter on the menu (None when the action is not on the menu shown, or no menu
    was built), its text in the menu's words, and the command it ran."""

    letter: str | None
    text: str
    command: Command

    def to_json(self) -> dict:
        return {"letter": self.letter, "text": self.text, "command": self.command.to_json()}

    @classmethod
    def from_json(cls, d: dict) -> "Choice":
        return cls(d.get("letter"), d["text"], Command.from_json(d["command"]))


class Message(NamedTuple):
    """A message an agent received: who sent it, in which frame, and its text."""

    sender: int
    frame: int
    text: str

    def to_json(self) -> dict:
        return {"sender": self.sender, "frame": self.frame, "text": self.text}

    @classmethod
    def from_json(cls, d: dict) -> "Message":
        return cls(d["sender"], d["frame"], d["text"])


@dataclasses.dataclass(slots=True)
class DecisionRecord:
    """One decision of one agent. `truth` is what the simulator knew then (room, carrying, delivered,
    explored): for analysts that may read it, never shown to the agent."""

    agent: int
    index: int  # how many decisions this agent made before in this episode
    frame: int
    planner: str
    choice: Choice
    # The option lines the agent was asked on, one string (`menu` splits them); None: no menu was built.
    menu_lines: str | None = None
    prompt: str | None = None  # the whole observation, menu included (when the run traces prompts)
    thought: str = ""
    raw: str | None = None  # the answer as the model wrote it (LLM seats)
    message_raw: str | None = None  # the message stage's answer (CoELA, RoCo)
    received: tuple[Message, ...] = ()
    parse_status: str | None = None
    reasks: int = 0
    fallback: bool = False
    result: str | None = None  # the skill's outcome; None while it runs (the episode ended first)
    truth: dict = dataclasses.field(default_factory=dict)

    @property
    def command(self) -> Command:
        return self.choice.command

    @property
    def menu(self) -> list[str] | None:
        """The option lines the agent was asked on (`A. go to <Kitchen> (2000)`, ...)."""
        return self.menu_lines.split("\n") if self.menu_lines is not None else None

    def to_json(self) -> dict:
        return {
            "agent": self.agent, "index": self.index, "frame": self.frame, "planner": self.planner,
            "choice": self.choice.to_json(), "menu": self.menu, "prompt": self.prompt, "thought": self.thought,
            "raw": self.raw, "message_raw": self.message_raw, "received": [m.to_json() for m in self.received],
            "parse_status": self.parse_status, "reasks": self.reasks, "fallback": self.fallback,
            "result": self.result, "truth": self.truth,
        }

    @classmethod
    def from_json(cls, d: dict) -> "DecisionRecord":
        menu = d.get("menu")
        return cls(d["agent"], d["index"], d["frame"], d["planner"], Choice.from_json(d["choice"]),
                   "\n".join(menu) if menu is not None else None, d.get("prompt"), d.get("thought", ""),
                   d.get("raw"), d.get("message_raw"), tuple(Message.from_json(m) for m in d.get("received", ())),
                   d.get("parse_status"),
                   d.get("reasks", 0), d.get("fallback", False), d.get("result"), d.get("truth") or {})


@dataclasses.dataclass(slots=True)
class EpisodeRecord:
    """A finished episode: its status, metrics (dynamics.metrics plus token and parse counts), every
    decision of every agent in order, and the world it was played in."""

    episode_id: str
    config_hash: str
    world_version: int
    params: dict  # the world's Params of the run (dataclasses.asdict)
    team: list[str]
    status: str
    metrics: dict
    decisions: list[DecisionRecord]
    error: str | None = None
    habits: list[list[str]] | None = None  # per agent, the habits a population seat drew (None: no such seat)

    @property
    def scored(self) -> bool:
        """Whether the agents played the episode to its end (else it runs again and is not scored)."""
        return self.status not in UNSCORED

    def agents(self) -> list[int]:
        """The agents that decided at least once, in order."""
        return sorted({d.agent for d in self.decisions})

    def of(self, agent: int) -> list[DecisionRecord]:
        """Agent `agent`'s decisions, in order."""
        return [d for d in self.decisions if d.agent == agent]

    def to_json(self) -> dict:
        return {"schema": SCHEMA, "episode_id": self.episode_id, "config_hash": self.config_hash,
                "world_version": self.world_version, "params": self.params, "team": self.team,
                "status": self.status, "metrics": self.metrics,
                "decisions": [d.to_json() for d in self.decisions], "error": self.error, "habits": self.habits}

    @classmethod
    def from_json(cls, d: dict, where: str = "") -> "EpisodeRecord":
        schema = d.get("schema")
        if schema != SCHEMA:
            raise ValueError(
                f"{where or 'trace'}: episode {d.get('episode_id')!r} has trace schema {schema}, this version "
                f"reads schema {SCHEMA} only (schema 1 kept no menus or choices); run `agents eval` again into "
                f"a new output folder")
        return cls(d["episode_id"], d["config_hash"], d["world_version"], d["params"], d["team"], d["status"],
                   d["metrics"], [DecisionRecord.from_json(x) for x in d["decisions"]], d.get("error"),
                   d.get("habits"))


class EpisodeTrace:
    """An episode's trace while it runs: its decisions so far, and what the harness counts per episode."""

    __slots__ = ("episode_id", "decisions", "count", "last", "heard", "llm_calls", "tokens", "parse_failures",
                 "error")

    def __init__(self, episode_id: str, num_agents: int):
        self.episode_id = episode_id
        self.decisions: list[DecisionRecord] = []
        self.count = [0] * num_agents  # decisions per agent
        self.last: list[DecisionRecord | None] = [None] * num_agents  # whose outcome comes with the next one
        self.heard: list[set[int]] = [set() for _ in range(num_agents)]  # message numbers already traced
        self.llm_calls = self.tokens = self.parse_failures = 0
        self.error: str | None = None

    def close_previous(self, agent: int, outcome: str) -> None:
        """Record the outcome of the agent's previous skill (it just ended) on its last decision."""
        rec = self.last[agent]
        if rec is not None:
            rec.result = outcome

    def add(self, rec: DecisionRecord) -> None:
        self.decisions.append(rec)
        self.last[rec.agent] = rec
        self.count[rec.agent] += 1

    def finish(self, status: str, metrics: dict, config_hash: str, world_version: int, params: dict,
               team: list[str], habits: list[list[str]] | None = None) -> EpisodeRecord:
        m = dict(metrics, tokens=self.tokens, parse_failures=self.parse_failures, llm_calls=self.llm_calls)
        return EpisodeRecord(self.episode_id, config_hash, world_version, params, team, status, m,
                             self.decisions, self.error, habits)


class TraceWriter:
    """Appends finished episodes to a new shard of a run folder, one flushed line each (a line cut by an
    interruption is skipped by the reader, and that episode runs again)."""

    def __init__(self, folder: str):
        os.makedirs(folder, exist_ok=True)
        n = len(glob.glob(os.path.join(folder, "traces-*.jsonl")))
        self.path = os.path.join(folder, f"traces-{n:05d}.jsonl")
        self._file = open(self.path, "a", encoding="utf-8")

    def write(self, record: EpisodeRecord) -> None:
        self._file.write(json.dumps(record.to_json()) + "\n")
        self._file.flush()

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> "TraceWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _lines(folder: str) -> Iterator[tuple[str, dict]]:
    for path in sorted(glob.glob(os.path.join(folder, "traces-*.jsonl"))):
        with open(path, encoding="utf-8") as f:
            for line in f:
                line = line.strip()
                if not line:
                    continue
                try:
                    yield path, json.loads(line)
                except json.JSONDecodeError:
                    continue  # a line cut by an interruption: that episode runs again


def read_records(folder: str, config_hash: str | None = None, scored_only: bool = False) -> dict[str, EpisodeRecord]:
    """The final record of every episode in a run folder (the last line per episode wins), by episode id.

    `config_hash`: refuse a folder that holds episodes of another configuration. `scored_only`: leave out
    episodes that ended for a reason outside the agents' play (backend errors)."""
    out: dict[str, EpisodeRecord] = {}
    for path, raw in _lines(folder):
        rec = EpisodeRecord.from_json(raw, path)
        if config_hash is not None and rec.config_hash != config_hash:
            raise ValueError(f"{path} holds episodes of another configuration (hash {rec.config_hash} != "
                             f"{config_hash}); use a new output folder")
        out[rec.episode_id] = rec
    if scored_only:
        out = {k: r for k, r in out.items() if r.scored}
    return out


def load_records(folder: str) -> list[EpisodeRecord]:
    """The scored episodes of a run folder, in id order (ValueError when the folder has no traces)."""
    if not glob.glob(os.path.join(folder, "traces-*.jsonl")):
        raise ValueError(f"no traces-*.jsonl in {folder!r}: run `agents eval` there first")
    recs = read_records(folder, scored_only=True)
    return [recs[k] for k in sorted(recs)]
