"""Analysts: who writes failure reasons, laws, alignment verdicts and law-citing thoughts.

- :class:`LLMAnalyst` asks a backend (by default the planner's own backbone, as in the paper) through
  editable templates under `configs/prompts/llawco_*.txt`.
- :class:`RulesAnalyst` reads what the simulator knows and an LLM does not (commands, their results and the
  ground truth recorded in each trace) and writes the same artifacts deterministically: a CPU analyst and
  a baseline.
"""

from __future__ import annotations

import collections
import dataclasses
import re

from agents.llm.base import Request, Sampling
from jaxworld.trace import EpisodeRecord
from agents.planners import load_template
from llawco.laws import Law, laws_text, parse_laws
from llawco.traces import episode_text, history_line

MAX_REASON_CHARS = 600


def _ask(backend, template, sampling, **fields) -> str:
    user = template.safe_substitute(**fields)
    return backend.generate([Request.chat([{"role": "user", "content": user}], sampling, seed=0)])[0].text


@dataclasses.dataclass
class LLMAnalyst:
    backend: object
    sampling: Sampling = Sampling(temperature=0.0, max_tokens=256)
    prompt_dir: str | None = None

    def __post_init__(self):
        self.t_failure = load_template("llawco_failure", self.prompt_dir)
        self.t_success = load_template("llawco_success", self.prompt_dir)
        self.t_laws = load_template("llawco_laws", self.prompt_dir)
        self.t_align = load_template("llawco_align", self.prompt_dir)
        self.t_reflect = load_template("llawco_reflect", self.prompt_dir)

    def failure_reason(self, rec: EpisodeRecord) -> str:
        text = _ask(self.backend, self.t_failure, self.sampling, episode=episode_text(rec))
        return " ".join(text.split())[:MAX_REASON_CHARS]

    def success_lesson(self, rec: EpisodeRecord) -> str:
        """What a successful episode did well and what still cost it (the Mixed Laws variant)."""
        text = _ask(self.backend, self.t_success, self.sampling, episode=episode_text(rec))
        return " ".join(text.split())[:MAX_REASON_CHARS]

    def summarize(self, reasons: list[tuple[str, str]], k: int) -> list[Law]:
        listing = "\n".join(f"- {r}" for _, r in reasons)
        answer = _ask(self.backend, self.t_laws, self.sampling, reasons=listing, k=k)
        return parse_laws(answer, k, tuple(e for e, _ in reasons))

    def aligned(self, rec: EpisodeRecord, laws: list[Law]) -> tuple[bool, str]:
        answer = _ask(self.backend, self.t_align, self.sampling, episode=episode_text(rec), laws=laws_text(laws))
        first = answer.strip().split(None, 1)
        verdict = bool(first) and first[0].strip(".,:;").lower() == "yes"
        return verdict, " ".join(answer.split())[:MAX_REASON_CHARS]

    def reflect(self, history: str, observation: str, action: str, laws: list[Law], attempt: int = 0) -> str:
        s = dataclasses.replace(self.sampling, temperature=self.sampling.temperature if attempt == 0 else 0.7)
        user = self.t_reflect.safe_substitute(history=history, observation=observation, action=action,
                                              laws=laws_text(laws))
        r = Request.chat([{"role": "user", "content": user}], s, seed=attempt)
        return " ".join(self.backend.generate([r])[0].text.split())[:MAX_REASON_CHARS]


# Failure patterns the rules analyst detects, each with the law it leads to (our own words).
RULE_LAWS = {
    "same_object": ("Split the Targets",
                    "Do not go for an object your partner is already fetching; tell your partner what you "
                    "take and pick different targets."),
    "redundant_explore": ("Divide the Rooms",
                          "Do not explore a room your partner has already explored; split the rooms between you."),
    "small_trips": ("Carry Full Loads",
                    "Go to the bed only when both hands are full or a container is full, unless time is short."),
    "no_container": ("Prioritize Containers",
                     "Fetch a container early; with a container one trip carries four targets instead of two."),
    "left_in_hand": ("Deliver Before Time Runs Out",
                     "Watch the frame budget and head for the bed while there is still time to deliver what "
                     "you hold."),
    "invalid": ("Check Before Acting",
                "Only choose actions that can start now: free hands to grasp, both object and container in hand "
                "to put in, something held to transport."),
    "idle": ("Keep Moving",
             "Do not wait or repeat actions that change nothing; explore an unexplored room instead."),
    "chatter": ("Talk When Necessary",
                "Send a message only when it changes what your partner should do: your plan, what you found, "
                "what you will not do."),
}
_SKILL_TO_PATTERN = {
    "grasp_target": "same_object", "grasp_container": "no_container", "explore": "redundant_explore",
    "go_to": "redundant_explore", "transport": "small_trips", "put_in": "small_trips",
    "send_message": "chatter", "wait": "idle",
}
_INVALID_RESULTS = {"hands_full", "unknown_object", "not_holding", "container_full", "wrong_kind",
                    "nothing_to_transport", "already_delivered", "invalid"}


def detect_patterns(rec: EpisodeRecord) -> collections.Counter:
    """Counts of each failure pattern in an episode record."""
    found = collections.Counter()
    decisions = rec.decisions
    grasps = collections.defaultdict(set)
    explored = collections.defaultdict(set)
    late = _late_frame(rec)
    for d in decisions:
        cmd, truth, result = d.command, d.truth, d.result
        if cmd.skill in ("grasp_target", "grasp_container"):
            grasps[cmd.arg0].add(d.agent)
        if result == "partner_holds":
            found["same_object"] += 1
        if cmd.skill == "explore" and "room" in truth:
            explored[truth["room"]].add(d.agent)
        if cmd.skill == "transport" and truth.get("carrying", 4) < 4 and d.frame < late:
            found["small_trips"] += 1
        if result in _INVALID_RESULTS or d.fallback:
            found["invalid"] += 1
        if cmd.skill == "wait":
            found["idle"] += 1
    found["same_object"] += sum(1 for agents in grasps.values() if len(agents) > 1)
    found["redundant_explore"] += sum(1 for agents in explored.values() if len(agents) > 1)
    if not any(d.command.skill == "grasp_container" for d in decisions):
        found["no_container"] += 1
    last = {}
    for d in decisions:
        last[d.agent] = d
    if any(d.truth.get("carrying", 0) > 0 and d.command.skill != "transport" for d in last.values()):
        found["left_in_hand"] += 1
    messages = sum(1 for d in decisions if d.command.skill == "send_message")
    if messages > 4:
        found["chatter"] += messages - 4
    return +found


def _late_frame(rec: EpisodeRecord) -> int:
    """The frame after which a trip with less than a full load is no fault: the last fifth of the run's
    frame budget (its world params are in the record)."""
    return rec.params["max_frames"] * 4 // 5


_REASON_TEXT = {
    "same_object": "the agents went for the same objects ({n} times), so one of them wasted the trip",
    "redundant_explore": "both agents explored the same rooms ({n} rooms)",
    "small_trips": "they went to the bed with less than a full load ({n} trips)",
    "no_container": "nobody used a container, so every trip carried at most two targets",
    "left_in_hand": "targets were still in hand when time ran out",
    "invalid": "{n} actions could not start (wrong hands or unknown objects)",
    "idle": "agents waited or idled ({n} times)",
    "chatter": "many messages were sent ({n} more than useful) and cost frames",
}


_REASON_PATTERNS = {p: re.compile(re.escape(t).replace(re.escape("{n}"), r"\d+")) for p, t in _REASON_TEXT.items()}


@dataclasses.dataclass
class RulesAnalyst:
    """Deterministic analyst from simulator ground truth.

    `max_break_rate`: an episode counts as law-aligned while its breaks of the laws stay at or below this
    share of its decisions (every real team slips now and then; zero tolerance keeps nothing).
    """

    max_break_rate: float = 0.15
    thoughts: str = "full"  # full: the law's name and description; short: its name and the action (small models)

    def __post_init__(self):
        if self.thoughts not in ("full", "short"):
            raise ValueError(f"analyst option thoughts must be full or short, got {self.thoughts!r}")

    def failure_reason(self, rec: EpisodeRecord) -> str:
        found = detect_patterns(rec)
        if not found:
            return "The team ran out of time without a clear coordination error; exploration was too slow."
        top = [p for p, _ in found.most_common(3)]
        parts = [_REASON_TEXT[p].format(n=found[p]) for p in top]
        return ("The episode failed because " + "; ".join(parts) + ".")[:MAX_REASON_CHARS]

    def success_lesson(self, rec: EpisodeRecord) -> str:
        found = detect_patterns(rec)
        if not found:
            return "The team succeeded without a coordination error."
        parts = [_REASON_TEXT[p].format(n=found[p]) for p, _ in found.most_common(3)]
        return ("The team succeeded, but " + "; ".join(parts) + ".")[:MAX_REASON_CHARS]

    def summarize(self, reasons: list[tuple[str, str]], k: int) -> list[Law]:
        """Laws for the most frequent patterns behind the reasons, with the episodes that showed them."""
        by_pattern = collections.defaultdict(list)
        for eid, reason in reasons:
            for p, pattern in _REASON_PATTERNS.items():
                if pattern.search(reason):
                    by_pattern[p].append(eid)
        if not by_pattern:
            raise ValueError("no failure patterns in the reasons: nothing to summarise into laws")
        ranked = sorted(by_pattern, key=lambda p: (-len(by_pattern[p]), list(RULE_LAWS).index(p)))[:k]
        return [Law(*RULE_LAWS[p], tuple(by_pattern[p])) for p in ranked]

    def aligned(self, rec: EpisodeRecord, laws: list[Law]) -> tuple[bool, str]:
        codes = {code for code, (name, _) in RULE_LAWS.items() if any(l.name == name for l in laws)}
        found = detect_patterns(rec)
        broken = {c: found[c] for c in codes if found.get(c)}
        if not broken:
            return True, "No law is broken."
        names = ", ".join(f"{RULE_LAWS[c][0]} ({n}x)" for c, n in sorted(broken.items()))
        rate = sum(broken.values()) / max(1, len(rec.decisions))
        if rate <= self.max_break_rate:
            return True, f"Mostly follows the laws; breaks {names} in {rate:.0%} of its decisions."
        return False, f"Breaks {names} in {rate:.0%} of its decisions."

    def reflect(self, history: str, observation: str, action: str, laws: list[Law], attempt: int = 0) -> str:
        law = relevant_law(action, laws)
        if self.thoughts == "short":
            return f"{law.name}: {action}."
        return f"According to the law {law.name}: {law.description} So the best next action is: {action}."


def relevant_law(action: str, laws: list[Law]) -> Law:
    """The law that bears most on an action: by the rules' skill -> pattern map, else by word overlap."""
    skill = next((s for s, key in (("grasp_container", "go grasp container"), ("grasp_target", "go grasp target"),
                                   ("explore", "explore"), ("go_to", "go to"), ("transport", "transport"),
                                   ("put_in", "put "), ("send_message", "send a message"), ("wait", "wait"))
                  if action.startswith(key)), None)
    pattern = _SKILL_TO_PATTERN.get(skill)
    if pattern:
        for law in laws:
            if law.name == RULE_LAWS[pattern][0]:
                return law
    words = set(re.findall(r"[a-z]+", action.lower()))
    return max(laws, key=lambda l: (len(words & set(re.findall(r"[a-z]+", l.description.lower()))), -laws.index(l)))


def history_for(rec: EpisodeRecord, agent: int, upto: int) -> str:
    """The agent's last (at most 10) decisions before its decision number `upto`, one line each."""
    return "\n".join(history_line(d) for d in rec.of(agent)[max(0, upto - 10):upto]) or "(none)"


def make_analyst(kind: str, backend=None, prompt_dir: str | None = None, sampling: Sampling | None = None,
                 **options):
    if kind == "rules":
        return RulesAnalyst(**options)
    if kind == "llm":
        if backend is None:
            raise ValueError("analyst 'llm' needs a backend")
        return LLMAnalyst(backend, sampling or Sampling(temperature=0.0, max_tokens=256), prompt_dir)
    raise ValueError(f"unknown analyst {kind!r}; allowed: rules, llm")


__all__ = ["LLMAnalyst", "RulesAnalyst", "RULE_LAWS", "detect_patterns", "make_analyst", "relevant_law"]
