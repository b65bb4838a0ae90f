"""Analyses of laws: how often each law is cited in the reflected data, law sets side by side and
first-step action agreement across runs (law stability), and the intervention study (replace one law,
ask N times in one state, count the actions chosen).

    python -m llawco.studies frequency runs/llawco/NAME/sft.jsonl
"""

from __future__ import annotations

import collections
import dataclasses
import json
import re
import sys

from agents.llm.base import Sampling
from agents.planners import Decision, split_thought
from jaxworld import types as T
from jaxworld.text import parse as P
from jaxworld.text.menu import MESSAGE_PREFIX, Command, Option
from llawco.inference import LLawCoPlanner
from llawco.laws import Law, cited_law, load_laws
from llawco.traces import load_records


def law_frequency(sft_path: str) -> dict[str, int]:
    """{law name: number of SFT examples whose thought cites it}, most cited first."""
    counts = collections.Counter()
    with open(sft_path, encoding="utf-8") as f:
        for line in f:
            if line.strip():
                counts[json.loads(line)["law"]] += 1
    return dict(counts.most_common())


@dataclasses.dataclass
class InterventionResult:
    laws: list[str]
    queries: int
    actions: dict[str, int]  # action text (or parse status) -> count
    cited: dict[str, int]  # law name (or "none") -> count

    def share(self, action_prefix: str) -> float:
        return sum(n for a, n in self.actions.items() if a.startswith(action_prefix)) / max(1, self.queries)


def intervention(backend, laws: list[Law], observation: str, menu: list[Option], n: int = 100,
                 sampling: Sampling = Sampling(temperature=0.7, max_tokens=256), seed: int = 0,
                 planner: LLawCoPlanner | None = None) -> InterventionResult:
    """Ask the law-guided planner `n` times (seeds seed..seed+n-1) in one state under one law set."""
    planner = planner or LLawCoPlanner(law_set=list(laws), sampling=sampling)
    requests = [planner.action_request(Decision("study", 0, 0, observation, seed + i), menu) for i in range(n)]
    actions, cited = collections.Counter(), collections.Counter()
    for resp in backend.generate(requests):
        thought, action = split_thought(resp.text)
        result = P.parse(menu, action)
        actions[result.option.text if result.ok else f"<{result.status.value}>"] += 1
        law = cited_law(thought, laws)
        cited[law.name if law else "none"] += 1
    return InterventionResult([l.name for l in laws], n, dict(actions), dict(cited))


_LINE = re.compile(r"^([A-Z]{1,2})\. (.+)$")
_LABEL = re.compile(r"<[^<>]+> \(\d+\)")


def options_from_lines(lines: list[str]) -> list[Option]:
    """A traced menu (its `A. ...` lines) as options that answers can be parsed against. Lines do not say
    which command each option runs, so every option carries a no-op command: for studies that count the
    options chosen, never for acting."""
    out = []
    for line in lines:
        m = _LINE.match(line)
        if m is None:
            raise ValueError(f"not a menu line: {line!r}")
        letter, text = m.groups()
        out.append(Option(letter, text, Command(T.Skill.NONE), tuple(_LABEL.findall(text)),
                          text == f"{MESSAGE_PREFIX} <your message>"))
    return out


def law_sets_side_by_side(paths: list[str]) -> str:
    """A Markdown table of several law files (e.g. from different induction seeds), one column each."""
    sets = [load_laws(p) for p in paths]
    rows = max(len(s) for s in sets)
    head = "| # | " + " | ".join(paths) + " |\n|---|" + "---|" * len(paths)
    body = [f"| {i + 1} | " + " | ".join(s[i].name if i < len(s) else "" for s in sets) + " |" for i in range(rows)]
    return "\n".join([head] + body)


def first_step_agreement(trace_folders: list[str]) -> dict[tuple[int, int], float]:
    """Pairwise share of (episode, agent) whose first command is the same in two runs (e.g. runs with law
    sets from different induction seeds, on the same test episodes)."""
    firsts = []
    for folder in trace_folders:
        first = {}
        for rec in load_records(folder):
            for d in rec.decisions:
                key = (rec.episode_id, d.agent)
                if key not in first:
                    first[key] = d.command
        firsts.append(first)
    out = {}
    for i in range(len(firsts)):
        for j in range(i + 1, len(firsts)):
            shared = firsts[i].keys() & firsts[j].keys()
            if not shared:
                raise ValueError(f"{trace_folders[i]} and {trace_folders[j]} share no episodes")
            out[i, j] = sum(firsts[i][k] == firsts[j][k] for k in shared) / len(shared)
    return out


def replace_law(laws: list[Law], old_name: str, new: Law) -> list[Law]:
    """The law set with law `old_name` replaced by `new` (ValueError if there is no such law)."""
    if not any(l.name == old_name for l in laws):
        raise ValueError(f"no law named {old_name!r}; laws: {', '.join(l.name for l in laws)}")
    return [new if l.name == old_name else l for l in laws]


def thought_counts(eval_dir: str, laws: list[Law] | None = None) -> dict[str, int]:
    """How the LLM seats' answers in an evaluation's traces were formed: `answers` (decisions with a model
    answer); for a row that thinks (`laws` given), `truncated` (no `Action:`: the thought ran out of
    tokens before the action) and `citing` (thoughts that cite exactly one law of the set)."""
    answers = truncated = citing = 0
    for rec in load_records(eval_dir):
        for d in rec.decisions:
            if d.raw is None:
                continue
            answers += 1
            if laws:
                truncated += "Action:" not in d.raw
                citing += cited_law(split_thought(d.raw)[0], laws) is not None
    return {"answers": answers, **({"truncated": truncated, "citing": citing} if laws else {})}


BEHAVIOUR = ("explores", "re_explores", "loops", "goes", "grasps", "puts", "transports", "messages")
_SKILL_COUNT = {"explore": "explores", "go_to": "goes", "grasp_target": "grasps", "grasp_container": "grasps",
                "put_in": "puts", "transport": "transports", "send_message": "messages"}


def behaviour_counts(eval_dir: str, agents: tuple[int, ...] | list[int] | None = None) -> dict:
    """What the agents (`agents`: seats, None for all) decided in an evaluation's traces, per episode:
    explores; `re_explores`, explores of a room the agent had explored before in the episode; `loops`, those
    right after its own explore of the same room; goes, grasps, puts, transports, messages. `episodes`, and
    `per_episode` the means (an agent's counts summed over the seats asked)."""
    totals, episodes = collections.Counter(), 0
    for rec in load_records(eval_dir):
        episodes += 1
        explored, last = {}, {}
        for d in rec.decisions:
            if agents is not None and d.agent not in agents:
                continue
            skill = d.command.skill
            if skill in _SKILL_COUNT:
                totals[_SKILL_COUNT[skill]] += 1
            room = d.truth.get("room")
            if skill == "explore" and room is not None:
                seen = explored.setdefault(d.agent, set())
                if room in seen:
                    totals["re_explores"] += 1
                    totals["loops"] += last.get(d.agent) == ("explore", room)
                seen.add(room)
            last[d.agent] = (skill, room)
    return {"episodes": episodes, "per_episode": {k: totals[k] / episodes if episodes else 0.0 for k in BEHAVIOUR}}


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "frequency":
        for name, count in law_frequency(sys.argv[2]).items():
            print(f"{count:6d}  {name}")
    else:
        print(__doc__)

