"""Config sections shared by the pipeline's stages."""

from __future__ import annotations

from typing import Literal

import pydantic

from jaxworld.config import ConfigPath, Section


class RunSection(Section):
    """A harness run of the pipeline: an eval config (relative to the config that names it) and overrides."""

    config: ConfigPath
    overrides: list[str] = []


# name -> (label as in the paper, config keys changed from Full)
VARIANTS: dict[str, tuple[str, dict]] = {
    "population": ("Population (behaviour policies)", {"sft": None, "student": "population"}),
    "base": ("Backbone before SFT", {"sft": None, "with_laws": False}),
    "full": ("LLawCo (Full)", {}),
    "no_sft": ("w/o SFT", {"sft": None}),
    "no_sft_rag": ("w/o SFT + RAG", {"sft": None, "rag": True}),
    "no_laws": ("w/o Laws", {"with_laws": False}),
    "manual_laws": ("w/ Manual Laws", {"laws_mode": "manual"}),
    "plus_manual_laws": ("+ Manual Laws", {"laws_mode": "induced+manual"}),
    "no_filter": ("w/o Filter", {"filter": False}),
    "no_thought": ("Law filter w/o thought", {"thought": False}),
    # Full's data and prompts, its thoughts shown in training but not learned: what writing them costs.
    "no_thought_loss": ("Full, thought out of the loss", {"sft": {"thought_loss": False}}),
    "manual_laws_inf": ("Manual Laws Inf.", {"inference_laws": "manual"}),
    "mixed_laws": ("Mixed Laws", {"law_source": "mixed"}),
}


# The LLM planners that play the backbone before SFT beside LLawCo (the second table of the ablations).
PLANNERS: dict[str, str] = {"react": "ReAct", "roco": "RoCo", "coela": "CoELA", "commpartnr": "CommPARTNR"}


class AblateConfig(Section):
    """The `ablate` section: which variants, K values and law-induction seeds run beside Full."""

    variants: list[Literal[tuple(VARIANTS)]] = list(VARIANTS)  # type: ignore[valid-type]
    k: list[pydantic.PositiveInt] = [3, 5, 10]
    seeds: list[int] = []
    # Planners on the same backbone (before SFT) beside LLawCo, on the same test episodes: a second table.
    planners: list[Literal[tuple(PLANNERS)]] = []  # type: ignore[valid-type]
    output: str | None = None  # default: <run_dir>/ablations
    study_queries: int = pydantic.Field(20, ge=0)
