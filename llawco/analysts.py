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
import statistics

from agents.llm.base import Request, Sampling
from jaxworld import types as T
from jaxworld.text.menu import EXPLORE_STATUS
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

    def reflect(self, history: str, observation: str, action: str, laws: list[Law], attempt: int = 0,
                thought: str = "") -> str:
        """A law-citing thought for a step, given the thought the agent wrote then (or `(none)`)."""
        s = dataclasses.replace(self.sampling, temperature=self.sampling.temperature if attempt == 0 else 0.7)
        user = self.t_reflect.safe_substitute(history=history, observation=observation, action=action,
                                              laws=laws_text(laws), thought=thought.strip() or "(none)")
        r = Request.chat([{"role": "user", "content": user}], s, seed=attempt)
        return " ".join(self.backend.generate([r])[0].text.split())[:MAX_REASON_CHARS]


# Failure patterns the rules analyst detects, each with the law it leads to (our own words).
RULE_LAWS = {
    "same_object": ("Split the Targets",
                    "Do not go for an object your partner is already fetching; pick different targets."),
    "redundant_explore": ("Divide the Rooms",
                          "Do not explore a room your partner has explored; split the rooms between you."),
    "re_explore": ("Remember Explored Rooms", "Do not explore a room you have already explored."),
    "wander": ("Go Where the Work Is", "Do not walk into rooms you have fully seen when they hold nothing to fetch."),
    "small_trips": ("Carry Full Loads", "Go to the bed only with full hands or a full container, unless time is short."),
    "no_container": ("Prioritize Containers", "Fetch a container early: one trip then carries four targets."),
    "left_in_hand": ("Deliver Before Time Runs Out", "Head for the bed while there is still time to deliver."),
    "invalid": ("Check Before Acting", "Only choose actions that can start now."),
    "idle": ("Keep Moving", "Do not wait; explore an unexplored room instead."),
    "chatter": ("Talk When Necessary", "Send a message only when it changes your partner's plan."),
}
PATTERNS = tuple(RULE_LAWS)
# Laws whose right action turns on a state, written as one law per state (the rules analyst's and the
# backbone's `state_laws: true`): the name a model writes is then the choice. A 4-layer model acts on the
# law's name, not on the fact beside it (docs/cpu_study/README.md, twenty-second session). Per pattern:
# (name, description, the states it holds in, the one skill it calls for), the law the pattern breaks
# first. A state law bears only on its own skill, so that its name is always followed by that action: a
# step that breaks it (a re-explore, a small trip) cites another law of the set, or none.
STATE_LAWS = {
    "re_explore": (("Leave Explored Rooms", "Do not explore a room you have fully seen; go to another room.",
                    ("all",), "go_to"),
                   ("Explore Unfinished Rooms", "Explore the room you are in until you have seen all of it.",
                    ("part", "none"), "explore")),
    "small_trips": (("Fill Your Hands First", "Carrying fewer than two targets with a hand free, fetch another "
                     "before the bed, unless time is short.", ("free",), "grasp_target"),
                    ("Deliver Full Loads", "With two targets or no hand free, take the load to the bed.", ("full",),
                     "transport")),
}
_STATE_LAW = {name.lower(): (p, states, skill) for p, laws in STATE_LAWS.items() for name, _, states, skill in laws}
# Which laws bear on a skill, in order: a step cites the first whose law is in the set, else the law
# that bears on every action (only choose what can start now), else none.
_ANY_ACTION = ("invalid",)
_SKILL_PATTERNS = {
    "grasp_container": ("no_container",), "grasp_target": ("same_object", "no_container"),
    "explore": ("redundant_explore", "re_explore"), "go_to": ("wander", "redundant_explore"),
    "transport": ("small_trips", "left_in_hand"), "put_in": ("no_container", "small_trips"),
    "send_message": ("chatter", "redundant_explore"), "wait": ("idle",),
}
_INVALID_RESULTS = {"hands_full", "unknown_object", "not_holding", "container_full", "wrong_kind",
                    "nothing_to_transport", "already_delivered", "invalid"}


# What a trip to the bed must carry not to count as a small trip (`full_load`): 4, a full container and a
# full hand (what the study's committed tables used), or 2, full hands, as Carry Full Loads says. With 4, a
# team that never fetches a container makes only small trips, so the pattern counts transports more than
# it counts half-empty ones (docs/cpu_study/README.md, eighteenth session).
FULL_LOADS = (2, 4)


def _check_full_load(full_load, field: str = "full_load") -> None:
    if full_load not in FULL_LOADS:
        raise ValueError(f"{field} must be one of {', '.join(map(str, FULL_LOADS))}, got {full_load!r}")


def detect_patterns(rec: EpisodeRecord, agents: tuple[int, ...] | None = None,
                    full_load: int = 4) -> collections.Counter:
    """Counts of each failure pattern that the agents `agents` (None: every agent) show in an episode
    record: what they did, not what their partner did (a partner's slip is not theirs to learn from).
    A transport before the last fifth of the budget that carries fewer than `full_load` targets is a
    small trip."""
    _check_full_load(full_load)
    watched = set(rec.agents() if agents is None else agents)
    found = collections.Counter()
    late = _late_frame(rec)
    grasps = collections.defaultdict(set)
    explorers = collections.defaultdict(set)
    for d in rec.decisions:
        if d.command.skill in ("grasp_target", "grasp_container"):
            grasps[d.command.arg0].add(d.agent)
        if d.command.skill == "explore" and "room" in d.truth:
            explorers[d.truth["room"]].add(d.agent)
    for a in sorted(watched):
        mine = rec.of(a)
        explored_before: set[int] = set()
        messages = 0
        for d in mine:
            cmd, truth, result = d.command, d.truth, d.result
            if result in ("partner_holds", "object_gone"):
                found["same_object"] += 1
            if cmd.skill == "explore" and "room" in truth:
                found["re_explore"] += truth["room"] in explored_before
                if truth["room"] not in explored_before and len(explorers[truth["room"]]) > 1:
                    found["redundant_explore"] += 1
                explored_before.add(truth["room"])
            if cmd.skill == "go_to" and cmd.arg0 in explored_before:
                found["wander"] += 1
            if cmd.skill == "transport" and truth.get("carrying", full_load) < full_load and d.frame < late:
                found["small_trips"] += 1
            if result in _INVALID_RESULTS or d.fallback:
                found["invalid"] += 1
            if cmd.skill == "wait":
                found["idle"] += 1
            messages += cmd.skill == "send_message"
        found["same_object"] += sum(1 for who in grasps.values() if a in who and len(who) > 1)
        if not any(d.command.skill == "grasp_container" for d in mine):
            found["no_container"] += 1
        if mine and mine[-1].truth.get("carrying", 0) > 0 and mine[-1].command.skill != "transport":
            found["left_in_hand"] += 1
        found["chatter"] += max(0, messages - 1)  # one message (a plan, a division) is worth its frames
    return +found


def _late_frame(rec: EpisodeRecord) -> int:
    """The frame after which a trip with less than a full load is no fault: the last fifth of the run's
    frame budget (its world params are in the record)."""
    return rec.params["max_frames"] * 4 // 5


_REASON_TEXT = {
    "same_object": "went for objects the partner was already fetching ({n} times)",
    "redundant_explore": "explored rooms the partner also explored ({n} rooms)",
    "re_explore": "explored rooms it had already explored ({n} times)",
    "wander": "walked into rooms it had fully seen ({n} times)",
    "small_trips": "went to the bed with less than a full load ({n} trips)",
    "no_container": "never used a container, so every trip carried at most two targets",
    "left_in_hand": "still held targets when time ran out",
    "invalid": "chose actions that could not start ({n} times)",
    "idle": "waited ({n} times)",
    "chatter": "sent messages that changed nothing ({n} of them)",
}
_REASON_PATTERNS = {p: re.compile(re.escape(t).replace(re.escape("{n}"), r"\d+")) for p, t in _REASON_TEXT.items()}
RANKS = ("count", "lift")


@dataclasses.dataclass
class PatternStats:
    """What the rules analyst learns from the whole collection before it judges one episode: each pattern's
    median count over the episodes (a pattern counts in an episode only above it), and in how many failed
    and successful episodes each pattern is above its median."""

    median: dict[str, float]
    failed: dict[str, int]
    successful: dict[str, int]
    failed_episodes: int
    successful_episodes: int

    def lift(self, pattern: str) -> float:
        """How much more often the pattern shows in failed episodes than in successful ones (add-one
        smoothed shares, so a pattern never seen in successes has a finite lift)."""
        f = (self.failed.get(pattern, 0) + 1) / (self.failed_episodes + 2)
        s = (self.successful.get(pattern, 0) + 1) / (self.successful_episodes + 2)
        return f / s


@dataclasses.dataclass
class RulesAnalyst:
    """Deterministic analyst from simulator ground truth.

    It watches the reflected agents only (`agents`; None: every agent). Before judging it is fitted to the
    collection (`fit`): a pattern counts in an episode only when its count is above the pattern's median
    over the collection, so what every episode does (the partner's and the world's normal friction) is no
    cause. A failure reason names every such pattern; an episode with none gets no reason.

    `rank`: laws by the number of failed episodes that show the pattern (`count`, the paper's arm) or by
    how much more failed than successful episodes show it (`lift`).
    `max_breaks`: how many laws an aligned episode may break (a law is broken when its pattern counts).
    `thoughts`: `short` (`<law> | <state fact>`, learnable by a small model), `full` (the law's text too),
    `fact_first` (`<state fact> | <law>`: the fact copied from the observation before the law is chosen,
    so that the law, and the action after it, are written given the fact), or `law` (the law's name
    alone: nothing to copy, the thought is the choice of law; the fact is left to the prompt).
    `full_load`: what a trip to the bed must carry not to be a small trip: 4 (a full container and a
    full hand; the study's) or 2 (full hands, as Carry Full Loads says).
    `room_fact`: what the exploring laws' thoughts state: `left` (how many rooms are left to explore),
    `here` (whether the room the agent is in is fully seen, the `here:` line's word; the exploring laws then
    also bear on leaving a fully seen room, so their thought no longer announces an explore: the fact
    decides it), or `status` (the same, in the explore option's words: `fully explored`; see state_fact).
    `state_laws`: a pattern whose right action turns on a state leads to one law per state (STATE_LAWS:
    Leave Explored Rooms and Explore Unfinished Rooms; Fill Your Hands First and Deliver Full Loads), so
    that the law a thought names is the choice of action.
    """

    agents: tuple[int, ...] | None = None
    rank: str = "count"
    max_breaks: int = 0
    thoughts: str = "short"
    room_fact: str = "left"
    full_load: int = 4
    state_laws: bool = False

    def __post_init__(self):
        if not isinstance(self.state_laws, bool):
            raise ValueError(f"analyst option state_laws must be true or false, got {self.state_laws!r}")
        check_thought_rule(self.room_fact, self.thoughts, "analyst")
        _check_full_load(self.full_load, "analyst option full_load")
        if self.rank not in RANKS:
            raise ValueError(f"analyst option rank must be one of {', '.join(RANKS)}, got {self.rank!r}")
        if not isinstance(self.max_breaks, int) or self.max_breaks < 0:
            raise ValueError(f"analyst option max_breaks must be an integer >= 0, got {self.max_breaks!r}")
        self.agents = None if self.agents is None else tuple(self.agents)
        self.stats: PatternStats | None = None

    def fit(self, records: list[EpisodeRecord], tau: float) -> PatternStats:
        """Learn the pattern medians and the failed / successful counts from the whole collection."""
        counts = [detect_patterns(r, self.agents, self.full_load) for r in records]
        median = {p: float(statistics.median([c.get(p, 0) for c in counts] or [0])) for p in PATTERNS}
        failed, successful = collections.Counter(), collections.Counter()
        n_failed = 0
        for r, c in zip(records, counts):
            bad = float(r.metrics["transport_rate"]) < tau
            n_failed += bad
            for p in PATTERNS:
                if c.get(p, 0) > median[p]:
                    (failed if bad else successful)[p] += 1
        self.stats = PatternStats(median, dict(failed), dict(successful), n_failed, len(records) - n_failed)
        return self.stats

    def _salient(self, rec: EpisodeRecord) -> list[tuple[str, int]]:
        """(pattern, count) of the patterns above their median, most frequent first."""
        if self.stats is None:
            raise ValueError("the rules analyst must be fitted to the collection first (RulesAnalyst.fit)")
        found = detect_patterns(rec, self.agents, self.full_load)
        above = [(p, found[p]) for p in PATTERNS if found.get(p, 0) > self.stats.median[p]]
        return sorted(above, key=lambda pn: (-pn[1], PATTERNS.index(pn[0])))

    def _who(self) -> str:
        return "the agents" if self.agents is None or len(self.agents) != 1 else T.AGENT_NAMES[self.agents[0]]

    def _causes(self, rec: EpisodeRecord, opening: str) -> str | None:
        """`opening`, who, and every salient pattern in words; None when no pattern is salient."""
        salient = self._salient(rec)
        if not salient:
            return None
        parts = [_REASON_TEXT[p].format(n=n) for p, n in salient]
        return (f"{opening} {self._who()} " + "; ".join(parts) + ".")[:MAX_REASON_CHARS]

    def failure_reason(self, rec: EpisodeRecord) -> str | None:
        return self._causes(rec, "The episode failed because")

    def success_lesson(self, rec: EpisodeRecord) -> str | None:
        return self._causes(rec, "The team succeeded, but")

    def summarize(self, reasons: list[tuple[str, str]], k: int) -> list[Law]:
        """Laws for the patterns behind the reasons, ranked by failure count or by lift, with the episodes
        that showed them and the counts and lift that ranked them."""
        by_pattern = collections.defaultdict(list)
        for eid, reason in reasons:
            for p, pattern in _REASON_PATTERNS.items():
                if pattern.search(reason):
                    by_pattern[p].append(eid)
        if not by_pattern:
            raise ValueError("no failure patterns in the reasons: nothing to summarise into laws")
        stats = self.stats

        def evidence(p):
            out = {"failed": len(by_pattern[p])}
            if stats is not None:
                out.update(successful=stats.successful.get(p, 0), failed_episodes=stats.failed_episodes,
                           successful_episodes=stats.successful_episodes, lift=round(stats.lift(p), 4))
            return out

        if self.rank == "lift":
            if stats is None:
                raise ValueError("rank: lift needs the analyst fitted to the collection (RulesAnalyst.fit)")
            key = lambda p: (-stats.lift(p), -len(by_pattern[p]), PATTERNS.index(p))  # noqa: E731
        else:
            key = lambda p: (-len(by_pattern[p]), PATTERNS.index(p))  # noqa: E731
        ranked = sorted(by_pattern, key=key)[:k]
        return [Law(name, description, tuple(by_pattern[p]), evidence(p))
                for p in ranked for name, description in self._laws_of(p)]

    def _laws_of(self, pattern: str) -> list[tuple[str, str]]:
        """(name, description) of the law(s) a pattern leads to: one per state under `state_laws` (they
        count as one of the K laws: K counts failure causes)."""
        return laws_of(pattern, self.state_laws)

    def broken(self, rec: EpisodeRecord, laws: list[Law]) -> dict[str, int]:
        """{law name: count} of the laws whose pattern counts in this episode (above its median)."""
        codes = {}
        for l in laws:
            p = pattern_of(l)
            # Of a pattern's state laws, the one the pattern breaks (a re-explore breaks Leave Explored Rooms).
            if not (p in codes and _breaks_first(codes[p])):
                codes[p] = l.name
        return {codes[p]: n for p, n in self._salient(rec) if p in codes}

    def aligned(self, rec: EpisodeRecord, laws: list[Law]) -> tuple[bool, str]:
        broken = self.broken(rec, laws)
        if not broken:
            return True, "No law is broken."
        names = ", ".join(f"{name} ({n}x)" for name, n in sorted(broken.items()))
        if len(broken) <= self.max_breaks:
            return True, f"Breaks {names}, within the {self.max_breaks} allowed."
        return False, f"Breaks {names}."

    def law_for(self, action: str, observation: str, laws: list[Law]) -> Law | None:
        """The law of the set that bears on the action taken in this observation, under `room_fact`."""
        return relevant_law(action, laws, observation if self.room_fact in _ROOM_WORDS else None,
                            state_observation=observation)

    def reflect(self, history: str, observation: str, action: str, laws: list[Law], attempt: int = 0,
                thought: str = "") -> str:
        """A thought citing the law that bears on the action, `<law> | <state fact>`; a step that no law
        of the set bears on cites none (the stage then asks again, and drops the step)."""
        law = self.law_for(action, observation, laws)
        if law is None:
            return write_thought(NO_LAW, state_fact(observation, None, self.room_fact), self.thoughts)
        return cite(law, observation, self.room_fact, self.thoughts)


THOUGHT_FORMS = ("full", "short", "fact_first", "law")
NO_LAW = "No law bears on this"


def check_thought_rule(room_fact: str, thoughts: str, owner: str) -> None:
    """The options that say how a thought is written (`room_fact`, `thoughts`), checked where they are given
    (the analyst that writes thoughts, the planner that offers them): a ValueError naming `owner`'s option."""
    if room_fact not in ROOM_FACTS:
        raise ValueError(f"{owner} option room_fact must be one of {', '.join(ROOM_FACTS)}, got {room_fact!r}")
    if thoughts not in THOUGHT_FORMS:
        raise ValueError(f"{owner} option thoughts must be one of {', '.join(THOUGHT_FORMS)}, got {thoughts!r}")


def cite(law: Law, observation: str, room_fact: str = "left", thoughts: str = "short") -> str:
    """The thought citing `law` in a state: `<law> | <the fact the observation shows for it>` (`short`),
    with the law's text too (`full`), the fact first (`fact_first`), or the name alone (`law`). Reflection
    writes it for the law that bears on the action; the law planner's `thought_decoding: observed` offers it
    for every law of its prompt."""
    fact = state_fact(observation, pattern_of(law), room_fact)
    return write_thought(law.name if thoughts != "full" else f"{law.name}: {law.description}", fact, thoughts)


def write_thought(law: str, fact: str, thoughts: str = "short") -> str:
    """A thought from a law's name (or name and text) and a fact, in the order `thoughts` writes them
    (`law`: the name alone, the fact left out)."""
    if thoughts == "law":
        return law
    return f"{fact} | {law}" if thoughts == "fact_first" else f"{law} | {fact}"


def pattern_of(law: Law) -> str | None:
    """The pattern a law is about: the rules' own law of that name, else the rules law whose description
    shares the most words with it (at least three), else None (a law the rules cannot check). A state law
    (STATE_LAWS) is about its pattern."""
    if law.name.lower() in _STATE_LAW:
        return _STATE_LAW[law.name.lower()][0]
    for p, (name, _) in RULE_LAWS.items():
        if name.lower() == law.name.lower():
            return p
    words = set(re.findall(r"[a-z]+", (law.name + " " + law.description).lower())) - _STOP
    best, best_overlap = None, 2
    for p, (name, description) in RULE_LAWS.items():
        overlap = len(words & (set(re.findall(r"[a-z]+", (name + " " + description).lower())) - _STOP))
        if overlap > best_overlap:
            best, best_overlap = p, overlap
    return best


_STOP = frozenset("a an the to of and or do not you your is it in on at for with one when only then what".split())
_SKILL_PREFIXES = (("grasp_container", "go grasp container"), ("grasp_target", "go grasp target"),
                   ("explore", "explore"), ("go_to", "go to"), ("transport", "transport"), ("put_in", "put "),
                   ("send_message", "send a message"), ("wait", "wait"))


def relevant_law(action: str, laws: list[Law], observation: str | None = None,
                 state_observation: str | None = None) -> Law | None:
    """The law of the set that bears on an action (by the action's skill, see _SKILL_PATTERNS), or None.
    Given the `observation`, leaving a fully seen room is what the exploring laws bear on first (the
    choice not to explore it again). A state law (STATE_LAWS) bears only on its own skill in the state it
    names, read from `state_observation` (default `observation`); with state laws in the set, leaving a
    fully seen room is what Leave Explored Rooms bears on first, and fetching a target with a hand free is
    what Fill Your Hands First bears on after Split the Targets."""
    skill = next((s for s, prefix in _SKILL_PREFIXES if action.startswith(prefix)), None)
    state_observation = observation if state_observation is None else state_observation
    stated = any(law.name.lower() in _STATE_LAW for law in laws)
    by_pattern: dict[str | None, Law] = {}
    for law in laws:
        if law_holds(law, state_observation) and _STATE_LAW.get(law.name.lower(), (None, None, skill))[2] == skill:
            by_pattern[pattern_of(law)] = law
    first = ()
    seen_from = observation if observation is not None else (state_observation if stated else None)
    if skill == "go_to" and seen_from is not None and _here_status(seen_from) == "all":
        first = _EXPLORING
    patterns = _SKILL_PATTERNS.get(skill, ())
    if stated and skill == "grasp_target":
        patterns = patterns[:1] + ("small_trips",) + patterns[1:]
    for p in first + patterns + _ANY_ACTION:
        if p in by_pattern:
            return by_pattern[p]
    return None


def laws_of(pattern: str, state_laws: bool = False) -> list[tuple[str, str]]:
    """(name, description) of the rules' law(s) for a pattern: its RULE_LAWS entry, or with `state_laws`
    one law per state where the pattern has them (STATE_LAWS)."""
    if state_laws and pattern in STATE_LAWS:
        return [(name, description) for name, description, _, _ in STATE_LAWS[pattern]]
    return [RULE_LAWS[pattern]]


def law_holds(law: Law, observation: str | None) -> bool:
    """Whether a law bears in the state an observation shows: a state law (STATE_LAWS) in its own state
    only (never without an observation), every other law always."""
    stated = _STATE_LAW.get(law.name.lower())
    if stated is None:
        return True
    pattern, states, _ = stated
    return observation is not None and _law_state(pattern, observation) in states


def law_allows(law: Law, action: str) -> bool:
    """Whether a thought citing `law` may precede `action` (an option's text): a state law (STATE_LAWS)
    only its own skill's actions, every other law any action."""
    stated = _STATE_LAW.get(law.name.lower())
    return stated is None or next((s for s, prefix in _SKILL_PREFIXES if action.startswith(prefix)), None) == stated[2]


def _breaks_first(name: str) -> bool:
    """Whether a law's name is the state law its pattern breaks (the first of its pattern's STATE_LAWS)."""
    stated = _STATE_LAW.get(name.lower())
    return stated is not None and STATE_LAWS[stated[0]][0][0].lower() == name.lower()


def _law_state(pattern: str, observation: str) -> str | None:
    """The state a pattern's state laws turn on: the room the agent is in (`all`, `part`, `none`), or the
    load (`full`: two targets carried, a full load as `full_load: 2` counts it, or no hand free; else
    `free`)."""
    if pattern == "re_explore":
        return _here_status(observation)
    hold = _HOLD.search(observation)
    if hold is None:
        return None
    hands = hold.group(1).split("|")
    carried = sum(_held(h)[0] for h in hands)
    return "free" if carried < 2 and any(h.strip() in ("", "-") for h in hands) else "full"


_FRAME = re.compile(r"frame (\d+)/(\d+)")
_HOLD = re.compile(r"^hold: (.*)$", re.M)
_ROOM_STATUS = re.compile(r"\) (all|part|none):")
_HERE_STATUS = re.compile(r"^here: [^\n]*?\) (all|part|none):", re.M)
# The `here:` line's own word, so that the fact is a copy, not a rewording (docs/cpu_study/README.md
# compares the two).
_HERE_FACT = {"all": "here all", "part": "here part", "none": "here none"}
# The explore option's words for the same status (a menu with the explore option's status ends that option
# with them): they occur once in such a prompt, where the `here:` word is one of a line of status words.
_STATUS_FACT = {s.name.lower(): EXPLORE_STATUS[s] for s in T.RoomStatus}
_OBJECT = re.compile(r"<[^<>\[\]]+>")
_EXPLORING = ("re_explore", "redundant_explore")
# The room facts that state the room the agent is in, and the words each writes for its status.
_ROOM_WORDS = {"here": _HERE_FACT, "status": _STATUS_FACT}
ROOM_FACTS = ("left", *_ROOM_WORDS)


def _here_status(observation: str) -> str | None:
    """`all`, `part` or `none`: how much of the room the agent is in it has seen (the `here:` line)."""
    m = _HERE_STATUS.search(observation)
    return m.group(1) if m else None


def _held(hand: str) -> tuple[int, bool]:
    """(targets, is a container) of one hand as the compact rendering writes it: `-`, `<apple> (9)` or
    `<plate> (3)[<apple> <bread>]`."""
    hand = hand.strip()
    if not hand or hand == "-":
        return 0, False
    if "[" in hand:
        return len(_OBJECT.findall(hand.split("[", 1)[1])), True
    return 1, False


def state_fact(observation: str, pattern: str | None, room_fact: str = "left") -> str:
    """One short fact read from an observation (the `compact` rendering) that the law's pattern turns on:
    what the hands hold (what can start now depends on it), how many rooms are left to explore, or
    whether time is short (the last fifth of the budget, as the `left_in_hand` detector counts it). Facts
    are read or compared, never computed: a small model copies "holding 1 target" from the hands it is
    shown, but a frame count to subtract came out as one memorised number for every state. With
    `room_fact: here` the exploring laws state whether the room the agent is in is fully seen instead, as
    the `here:` line's word (`here all`); with `status`, in the explore option's words (`fully explored`),
    which occur once in a prompt whose menu names the explore option's status, next to the answer (the
    `here:` word is one of a line of status words; docs/cpu_study/README.md)."""
    if room_fact not in ROOM_FACTS:
        raise ValueError(f"room_fact must be one of {', '.join(ROOM_FACTS)}, got {room_fact!r}")
    hold = _HOLD.search(observation)
    frame = _FRAME.search(observation)
    rooms_line = observation.split("rooms:", 1)[1].split("\n", 1)[0] if "rooms:" in observation else ""
    statuses = _ROOM_STATUS.findall(rooms_line)
    if pattern in ("small_trips", "no_container", "same_object", "invalid") and hold:
        hands = [_held(h) for h in hold.group(1).split("|")]
        n, container = sum(t for t, _ in hands), any(c for _, c in hands)
        if not n and not container:
            return "hands empty"
        return f"holding {n} target{'s' if n != 1 else ''}" + (" in a container" if container else "")
    here = _here_status(observation) if room_fact in _ROOM_WORDS and pattern in _EXPLORING else None
    if here:
        return _ROOM_WORDS[room_fact][here]
    if pattern in ("redundant_explore", "re_explore", "wander", "idle", "chatter") and statuses:
        left = sum(s != "all" for s in statuses)
        return f"{left} room{'s' if left != 1 else ''} left to explore"
    if frame:
        late = int(frame.group(1)) >= int(frame.group(2)) * 4 // 5
        return "time is short" if late else "time enough"
    return "no state fact"


# Every form state_fact writes (counts up to a full load, rooms up to a large house): a tokenizer's corpus
# takes them so that a fact costs few tokens.
STATE_FACTS = (("hands empty", "time is short", "time enough")
               + tuple(f"holding {n} target{'s' if n != 1 else ''}{c}" for n in range(5) for c in ("", " in a container"))
               + tuple(f"{n} room{'s' if n != 1 else ''} left to explore" for n in range(13)))


def history_for(rec: EpisodeRecord, agent: int, upto: int) -> str:
    """The agent's last (at most 10) decisions before its decision number `upto`, one line each."""
    return "\n".join(history_line(d) for d in rec.of(agent)[max(0, upto - 10):upto]) or "(none)"


def make_analyst(kind: str, backend=None, prompt_dir: str | None = None, sampling: Sampling | None = None,
                 **options):
    if kind == "rules":
        allowed = {f.name for f in dataclasses.fields(RulesAnalyst)}
        unknown = sorted(set(options) - allowed)
        if unknown:
            raise ValueError(f"analyst rules: unknown option(s) {unknown}; allowed: {', '.join(sorted(allowed))}")
        return RulesAnalyst(**options)
    if kind == "llm":
        if backend is None:
            raise ValueError("analyst 'llm' needs a backend")
        return LLMAnalyst(backend, sampling or Sampling(temperature=0.0, max_tokens=256), prompt_dir)
    raise ValueError(f"unknown analyst {kind!r}; allowed: rules, llm")


__all__ = ["LLMAnalyst", "PatternStats", "RulesAnalyst", "RULE_LAWS", "STATE_FACTS", "STATE_LAWS", "detect_patterns",
           "law_allows", "law_holds", "laws_of", "make_analyst", "relevant_law", "state_fact"]
