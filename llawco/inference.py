"""Law-guided inference: the law set in the prompt; one generation writes a law-citing thought, then
the action (`Thought: ... Action: <letter>`).

With `thought_decoding: observed` the thought is not written freely: the model chooses it among the
prompt's laws, each with the fact the observation shows for it (the rules analyst's `<law> | <fact>`, as
reflection wrote the training thoughts), and the action with it, all through one prefix tree of
`Thought: <law> | <fact>` / `Action: <option>` answers. A small model learns which law and action go
together but does not copy a fact from a long prompt: free, it wrote "here part" in rooms its prompt
showed fully seen, and explored them again (docs/cpu_study/README.md, tenth session). Constrained
decoding of the thought, as of the action, keeps the cited fact true; the choice stays the model's.

With `examples` (a file of SFT rows) the prompt also shows the most similar training step and its answer
(the paper's w/o SFT + RAG variant, after PARTNR's ReAct-RAG): similarity is the Jaccard overlap of the
observations' word sets, ties broken by file order, so retrieval is deterministic.
"""

from __future__ import annotations

import dataclasses
import json
import re

from agents.llm.base import Request, Sampling
from agents.planners import Decision, LLMPlanner, load_template, register_planner
from llawco.analysts import check_thought_rule, cite, law_allows, law_holds
from llawco.laws import Law, laws_text, load_laws

THOUGHT_DECODINGS = ("free", "observed")


@dataclasses.dataclass
class LLawCoPlanner(LLMPlanner):
    name: str = "llawco"
    action_template: str = "llawco_inference"
    laws: str | None = None  # path of the law file (or give `law_set`)
    law_set: list[Law] | None = None
    examples: str | None = None  # SFT rows to retrieve an example from (RAG)
    example_template: str = "llawco_example"
    max_example_chars: int = 1500
    sampling: Sampling = Sampling(max_tokens=256)  # CoELA's chain-of-thought budget
    # `free`: the model writes the thought; `observed`: it chooses one of the prompt's laws, with the fact
    # the observation shows (`room_fact` and `thoughts` as the rules analyst's options), among allowed
    # answers (needs `constrained`).
    thought_decoding: str = "free"
    room_fact: str = "left"
    thoughts: str = "short"

    def __post_init__(self):
        super().__post_init__()
        if self.thought_decoding not in THOUGHT_DECODINGS:
            raise ValueError(f"planner llawco option thought_decoding must be one of {', '.join(THOUGHT_DECODINGS)}, "
                             f"got {self.thought_decoding!r}")
        if self.thought_decoding == "observed" and not self.constrained:
            raise ValueError("planner llawco option thought_decoding: observed chooses the thought among allowed "
                             "answers and needs constrained: true")
        check_thought_rule(self.room_fact, self.thoughts, "planner llawco")
        if self.law_set is None:
            if not self.laws:
                raise ValueError("planner llawco needs options.laws: the path of a law file")
            self.law_set = load_laws(self.laws)
        if not self.law_set:
            raise ValueError("planner llawco needs at least one law")
        self._laws_text = laws_text(self.law_set)
        self._index = _ExampleIndex(self.examples, self.max_example_chars) if self.examples else None
        if self._index is not None:
            self._example = load_template(self.example_template, self.prompt_dir)

    def user_prompt(self, observation: str, agent: int = 0, law_set: list[Law] | None = None) -> str:
        """The user turn: laws and observation (reflection writes SFT data with this very prompt).
        `law_set` replaces the planner's laws in this prompt only (the backbone's drawn law subsets)."""
        laws = self._laws_text if law_set is None else laws_text(law_set)
        return self._action.safe_substitute(observation=observation, laws=laws, agent=agent,
                                            answer_rule=self.answer_rule, answer_slot=self.answer_slot)

    def _with_example(self, user: str, observation: str) -> str:
        if self._index is None:
            return user
        obs, answer = self._index.nearest(observation)
        return self._example.safe_substitute(example_observation=obs, example_answer=answer) + user

    def _observed_laws(self, observation: str) -> list[Law]:
        return [law for law in self.law_set if law_holds(law, observation)] or self.law_set

    def observed_thoughts(self, observation: str) -> tuple[str, ...]:
        """The thoughts `thought_decoding: observed` chooses among: each law of the prompt that bears in this
        state (a state law only in its own, analysts.law_holds) cited with the fact the observation shows."""
        return tuple(cite(law, observation, self.room_fact, self.thoughts) for law in self._observed_laws(observation))

    def observed_answers(self, observation: str, menu, allowed: tuple[str, ...]) -> tuple[str, ...]:
        """`Thought: <law> | <fact>` / `Action: <answer>` for each observed thought and each allowed answer
        that the law allows (a state law only its own action, analysts.law_allows, so that the thought
        stays true of the action; every pair when no law allows any)."""
        text = {(o.letter if self.answers == "letters" else o.text): o.text for o in menu if not o.open_message}
        pairs = [(cite(law, observation, self.room_fact, self.thoughts), a, law_allows(law, text.get(a, a)))
                 for law in self._observed_laws(observation) for a in allowed]
        fitting = [(t, a) for t, a, fits in pairs if fits] or [(t, a) for t, a, _ in pairs]
        return tuple(f"Thought: {t}\nAction: {a}" for t, a in fitting)

    def action_request(self, d: Decision, menu=None) -> Request:
        """Thought and action in one generation; when constrained, the action after `Action:` is decoded
        among the menu's answers (the thought free), or with `thought_decoding: observed` thought and
        action together among the observed thoughts and the menu's answers."""
        user = self._with_example(self.user_prompt(d.observation, d.agent), d.observation)
        allowed = self.allowed(menu)
        messages = [{"role": "system", "content": self.system()}, {"role": "user", "content": user}]
        if allowed and self.thought_decoding == "observed":
            return Request.chat(messages, self.sampling, d.seed, self.observed_answers(d.observation, menu, allowed))
        return Request.chat(messages, self.sampling, d.seed, allowed, "Action:" if allowed else None)


register_planner("llawco", LLawCoPlanner)

_WORDS = re.compile(r"[A-Za-z_]+|\d+")


class _ExampleIndex:
    """Training steps (observation, answer) searched by word-set overlap with a new observation."""

    def __init__(self, path: str, max_chars: int):
        self.rows: list[tuple[frozenset, str, str]] = []
        with open(path, encoding="utf-8") as f:
            for line in f:
                if not line.strip():
                    continue
                row = json.loads(line)
                obs = row.get("observation") or row["messages"][1]["content"]
                answer = row["messages"][2]["content"]
                self.rows.append((frozenset(_WORDS.findall(obs)), obs.strip()[:max_chars], answer[:max_chars]))
        if not self.rows:
            raise ValueError(f"{path}: no examples to retrieve from")

    def nearest(self, observation: str) -> tuple[str, str]:
        words = frozenset(_WORDS.findall(observation))
        best, best_score = 0, -1.0
        for i, (w, _, _) in enumerate(self.rows):
            score = len(words & w) / max(1, len(words | w))
            if score > best_score:
                best, best_score = i, score
        return self.rows[best][1], self.rows[best][2]
