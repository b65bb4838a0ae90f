"""LLM planners: how each turns an agent's text observation into model requests and a command.

A planner is host-side and stateless between calls: what it needs (the decision index of the agent,
the observation, the menu) comes in a :class:`Decision`. Two stages per decision:

1. `message_request` (optional): CoELA writes a message first and offers it in the menu; RoCo holds
   `dialog_rounds` rounds of dialogue at the start and sends each message as its action.
2. `action_request`: the menu answer. CommPARTNR may write `send a message: ...` in the same answer.

JAX planners (heuristic, oracle, random) are not here: they run inside the jitted program
(:mod:`jaxworld.policies`) and can fill any seat of a team.

Planners are found by name in a registry: the built-in ones, those added with :func:`register_planner`,
and those other packages declare under the entry-point group `jaxworld.planners` (the law pipeline's
`llawco` planner is one), loaded when first asked for.
"""

from __future__ import annotations

import dataclasses
import os
import re
import string
from importlib import metadata

from agents.llm.base import Request, Sampling
from jaxworld.text.menu import MESSAGE_PREFIX

PROMPT_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs", "prompts")
MAX_MESSAGE_CHARS = 300

# answers -> (the instruction in the prompt, how the answer slot is shown in a format line)
ANSWER_RULES = {
    "letters": ("Answer with the letter of one option.", "<letter>"),
    "texts": ("Answer with one option, written exactly as in the list of options.", "<option>"),
}

_ACTION_LINE = re.compile(r"^[^\S\n]*action\s*:", re.I | re.M)
_THOUGHT_LINE = re.compile(r"^[^\S\n]*thought\s*:", re.I | re.M)


def load_template(name: str, prompt_dir: str | None = None) -> string.Template:
    path = os.path.join(prompt_dir or PROMPT_DIR, name if name.endswith(".txt") else name + ".txt")
    try:
        with open(path, encoding="utf-8") as f:
            return string.Template(f.read())
    except FileNotFoundError:
        raise ValueError(f"prompt template {path!r} not found") from None


def action_line_start(answer: str) -> int | None:
    """Where the answer's first `Action:` line starts (its leading blanks included), as `split_thought`
    reads it; None when there is none."""
    act = _ACTION_LINE.search(answer or "")
    return None if act is None else act.start()


def split_thought(answer: str) -> tuple[str, str]:
    """(thought, action part) of an answer written as `Thought: ... Action: ...`; else ("", answer).

    The action part is all after the first line that starts with `Action:` (case and leading blanks
    ignored); the thought runs from the first `Thought:` line to the next `Action:` line after it (or the
    end), or is all before the action line when there is none. Matches start only at line starts, so the
    work is linear in the answer's length."""
    answer = answer or ""
    act = _ACTION_LINE.search(answer)
    if act is None:
        return "", answer
    th = _THOUGHT_LINE.search(answer)
    if th is None:
        thought = answer[:act.start()]
    else:
        nxt = _ACTION_LINE.search(answer, th.end())
        thought = answer[th.end():nxt.start() if nxt else len(answer)]
    return thought.strip(), answer[act.end():].strip()


def clean_message(text: str) -> str:
    """A model-written message, bounded and on one line; "" when it says nothing."""
    text = " ".join((text or "").split())[:MAX_MESSAGE_CHARS].strip().strip('"').strip()
    return "" if text.lower().rstrip(".") in ("", "nothing", "none", "n/a") else text


@dataclasses.dataclass(frozen=True)
class Decision:
    episode_id: str
    agent: int
    index: int  # how many decisions this agent made before in this episode
    observation: str  # the rendering, menu included
    seed: int


@dataclasses.dataclass
class LLMPlanner:
    """Base: ReAct (no communication; replans when its last action ends)."""

    name: str = "react"
    sampling: Sampling = Sampling()
    prompt_dir: str | None = None
    system_template: str = "system"
    action_template: str = "react"
    constrained: bool = False  # send the menu's answers as allowed answers (hf scoring, vLLM `choice`)
    answers: str = "letters"  # how an option is answered: its letter, or its text as the menu writes it
    talks: bool = False  # the menu has an open send-message option
    # Fixed messages the planner may send: with `constrained`, each is an allowed answer beside the menu's
    # (`send a message: TEXT`), so a scored model can talk without writing free text.
    messages: tuple[str, ...] = ()

    def __post_init__(self):
        self.messages = tuple(clean_message(str(m)) for m in self.messages)
        if any(not m for m in self.messages):
            raise ValueError("planner option messages: each message must be a non-empty text")
        if self.answers not in ANSWER_RULES:
            raise ValueError(f"planner option answers must be one of {', '.join(ANSWER_RULES)}, got {self.answers!r}")
        self._system = load_template(self.system_template, self.prompt_dir).safe_substitute()
        self._action = load_template(self.action_template, self.prompt_dir)
        self.answer_rule, self.answer_slot = ANSWER_RULES[self.answers]
        self._action_parts: dict[int, list[str]] = {}  # agent -> the template's text around each $observation
        # One character found nowhere in the template or the other values: splitting at it is exact.
        held = self._action.template + self.answer_rule + self.answer_slot
        self._mark = next(chr(c) for c in range(0xE000, 0xF900) if chr(c) not in held)

    def allowed(self, menu) -> tuple[str, ...] | None:
        """The allowed answers for a menu: its options, and the fixed messages when the planner has some
        (None when unconstrained, or when the menu's open message takes free text)."""
        if not (self.constrained and menu):
            return None
        if any(o.open_message for o in menu) and not self.messages:
            return None
        options = tuple(o.letter if self.answers == "letters" else o.text for o in menu if not o.open_message)
        return options + tuple(f"{MESSAGE_PREFIX} {m}" for m in self.messages)

    def system(self) -> str:
        return self._system.strip()

    def message_request(self, d: Decision) -> Request | None:
        return None

    def has_message_stage(self, index: int) -> bool:
        """Whether decision number `index` starts with a message request."""
        return False

    def message_is_action(self, d: Decision) -> bool:
        """True when the message stage's text is sent as this decision's action (RoCo's dialogue)."""
        return False

    def menu_has_message(self, d: Decision | None = None) -> bool:
        """Whether the menu offers a send-message option (open, or the planner's fixed messages)."""
        return self.talks or bool(self.messages)

    def user_prompt(self, observation: str, agent: int = 0) -> str:
        """The user turn of the action request (behaviour cloning writes its data with this very prompt).

        The template is filled once per agent around a marker, then the observation is joined in: the same
        text as substituting it each time, since substitution never looks inside what it inserts."""
        parts = self._action_parts.get(agent)
        if parts is None:
            filled = self._action.safe_substitute(observation=self._mark, agent=agent,
                                                  answer_rule=self.answer_rule, answer_slot=self.answer_slot)
            parts = self._action_parts[agent] = filled.split(self._mark)
        return observation.join(parts)

    def action_request(self, d: Decision, menu=None) -> Request:
        """The menu answer's request; `menu` (the options shown) gives the allowed answers when constrained."""
        user = self.user_prompt(d.observation, d.agent)
        return Request.chat([{"role": "system", "content": self.system()}, {"role": "user", "content": user}],
                            self.sampling, d.seed, self.allowed(menu))


@dataclasses.dataclass
class CommPARTNRPlanner(LLMPlanner):
    """ReAct with a talk action whose message is written in the same generation."""

    name: str = "commpartnr"
    action_template: str = "commpartnr"
    talks: bool = True


@dataclasses.dataclass
class CoELAPlanner(LLMPlanner):
    """Each planning step first writes a message (communication module), then picks an action from a
    menu that offers sending it."""

    name: str = "coela"
    action_template: str = "coela_action"
    message_template: str = "coela_message"

    def __post_init__(self):
        super().__post_init__()
        self._message = load_template(self.message_template, self.prompt_dir)

    def has_message_stage(self, index: int) -> bool:
        return True

    def message_request(self, d: Decision) -> Request | None:
        user = self._message.safe_substitute(observation=d.observation, agent=d.agent)
        return Request.chat([{"role": "system", "content": self.system()}, {"role": "user", "content": user}],
                            self.sampling, d.seed + 1)


@dataclasses.dataclass
class RoCoPlanner(LLMPlanner):
    """Three rounds of dialogue at the start, then acting without talking."""

    name: str = "roco"
    dialog_template: str = "roco_dialog"
    dialog_rounds: int = 3

    def __post_init__(self):
        super().__post_init__()
        self._dialog = load_template(self.dialog_template, self.prompt_dir)

    def message_is_action(self, d: Decision) -> bool:
        return d.index < self.dialog_rounds

    def has_message_stage(self, index: int) -> bool:
        return index < self.dialog_rounds

    def message_request(self, d: Decision) -> Request | None:
        if not self.message_is_action(d):
            return None
        user = self._dialog.safe_substitute(observation=d.observation, agent=d.agent, round=d.index + 1,
                                            rounds=self.dialog_rounds)
        return Request.chat([{"role": "system", "content": self.system()}, {"role": "user", "content": user}],
                            self.sampling, d.seed + 1)


ENTRY_POINT_GROUP = "jaxworld.planners"
_REGISTRY: dict[str, type[LLMPlanner]] = {"react": LLMPlanner, "roco": RoCoPlanner, "coela": CoELAPlanner,
                                          "commpartnr": CommPARTNRPlanner}


def register_planner(name: str, cls: type[LLMPlanner]) -> None:
    """Make `cls` the planner called `name` (a subclass of LLMPlanner)."""
    if not (isinstance(cls, type) and issubclass(cls, LLMPlanner)):
        raise TypeError(f"planner {name!r} must be an LLMPlanner subclass, got {cls!r}")
    _REGISTRY[name] = cls


def _entry_points() -> dict[str, metadata.EntryPoint]:
    return {ep.name: ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}


def planner_names() -> tuple[str, ...]:
    """Every LLM planner that can be asked for by name (registered or declared by an installed package)."""
    return tuple(dict.fromkeys([*_REGISTRY, *_entry_points()]))


def planner_class(name: str) -> type[LLMPlanner]:
    if name not in _REGISTRY:
        ep = _entry_points().get(name)
        if ep is None:
            raise ValueError(f"unknown planner {name!r}; allowed: {', '.join(planner_names())}")
        register_planner(name, ep.load())
    return _REGISTRY[name]


def make_planner(name: str, **kwargs) -> LLMPlanner:
    """The planner called `name` with its options (ValueError for an unknown name)."""
    return planner_class(name)(name=name, **kwargs)
