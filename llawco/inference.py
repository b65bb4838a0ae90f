"""Law-guided inference: the law set in the prompt; one generation writes a law-citing thought, then
the action (`Thought: ... Action: <letter>`)."""

from __future__ import annotations

import dataclasses

from agents.llm.base import Request, Sampling
from agents.planners import Decision, LLMPlanner
from llawco.laws import Law, laws_text, load_laws


@dataclasses.dataclass
class LLawCoPlanner(LLMPlanner):
    name: str = "llawco"
    action_template: str = "llawco_inference"
    laws: str | None = None  # path of the law file (or give `law_set`)
    law_set: list[Law] | None = None
    sampling: Sampling = Sampling(max_tokens=256)  # CoELA's chain-of-thought budget

    def __post_init__(self):
        super().__post_init__()
        if self.law_set is None:
            if not self.laws:
                raise ValueError("planner llawco needs options.laws: the path of a law file")
            self.law_set = load_laws(self.laws)
        if not self.law_set:
            raise ValueError("planner llawco needs at least one law")
        self._laws_text = laws_text(self.law_set)

    def action_request(self, d: Decision, letters: list[str] | None = None) -> Request:
        user = self._action.safe_substitute(observation=d.observation, laws=self._laws_text, agent=d.agent)
        return Request.chat([{"role": "system", "content": self.system()}, {"role": "user", "content": user}],
                            self.sampling, d.seed)
