"""A backbone that learns on a CPU: a tiny Llama-style model trained from scratch by behaviour cloning.

No pretrained model can be downloaded here, so the CPU backbone starts from random weights: a tokenizer
trained on world text (`agents.tiny_model`), then full fine-tuning on (ReAct prompt with the `compact`
rendering -> the option the heuristic chose), with loss on the prompt text too so that the model learns to
read its observations. It answers with the option's text (`answers: texts`), which a small model learns
far sooner than a letter whose position shifts from menu to menu; the planner scores the menu's options by
log-likelihood (`constrained: true`), so it cannot write an action that is not on the menu.

The same SFT code as the law pipeline's stage 5 trains it. `evaluate` plays it on test episodes.
"""

from __future__ import annotations

import os
import random
from typing import Literal

import pydantic

from agents.config import load_config
from agents.harness import Harness
from agents.planners import LLMPlanner
from jaxworld.config import Section
from jaxworld.text.menu import letters
from llawco import stages
from llawco.sections import RunSection
from llawco.analysts import (ROOM_FACTS, RULE_LAWS, STATE_FACTS, THOUGHT_FORMS, RulesAnalyst, laws_of,
                             write_thought)
from llawco.inference import LLawCoPlanner
from llawco.laws import Law, laws_text, load_laws
from llawco.sft import SFTConfig, SFTSettings, load_rows, train
from llawco.traces import load_records

class ModelShape(Section):
    """The tiny model built from scratch: its tokenizer corpus (episodes, rounds) and size."""

    episodes: int = pydantic.Field(32, ge=1)
    rounds: int = pydantic.Field(30, ge=1)
    vocab_size: int = pydantic.Field(2048, ge=256)
    hidden: int = pydantic.Field(128, ge=8)
    layers: int = pydantic.Field(4, ge=1)


_BACKBONE_SFT = {"epochs": 1, "batch_size": 16, "learning_rate": 2e-3, "max_length": 768, "prompt_loss_weight": 0.5}


class BackboneConfig(Section):
    """The `backbone` section of a pipeline config."""

    dir: str | None = None  # where it is built (default: the pipeline's run_dir/backbone); variants share one
    traces: str | None = None  # heuristic traces with prompts; the pipeline's collection by default
    answers: Literal["letters", "texts"] = "texts"
    agents: list[int] | None = None  # only these agents' decisions (None: all)
    max_examples: int | None = pydantic.Field(6000, ge=1)
    # The share of rows in the law planner's format (a drawn subset of the law pool in the prompt, the
    # answer `Thought: <law> | <fact>` then the action): every row's prompt, SFT and evaluation share then
    # starts from a model that reads law prompts and writes the thought. The rest are ReAct rows.
    law_share: float = pydantic.Field(0.5, ge=0.0, le=1.0)
    # The law-format rows' thoughts follow these rules of the rules analyst (its `room_fact`, `thoughts`):
    # give the study's analyst options here too, so that the backbone writes the thoughts SFT will teach.
    room_fact: Literal[ROOM_FACTS] = "left"
    thoughts: Literal[THOUGHT_FORMS] = "short"
    # Which law a law-format row cites: `pool`, the law of the whole pool that bears on the action (always
    # put in the drawn subset, so the cited law follows from the action alone), or `drawn`, the one of the
    # drawn subset that does (a row where none does stays a ReAct row). Under `pool` an explore always
    # cites Divide the Rooms, so the backbone never sees Remember Explored Rooms before an explore, where
    # SFT on a law set without Divide the Rooms puts it (docs/cpu_study).
    law_choice: Literal["pool", "drawn"] = "pool"
    # The rules analyst's `state_laws`: the pool holds one law per state where a law's right action turns
    # on a state (analysts.STATE_LAWS) instead of the one law; give the analyst's option here too.
    state_laws: bool = False
    # The share of rows whose menu loses a drawn number of the options not chosen (the rest relettered in
    # order), so that how long a menu is no longer tells which kind of answer it gets: a model cloned on the
    # full menus learns that shortcut and explores a fully seen room again and again (docs/cpu_study).
    menu_dropout: float = pydantic.Field(0.0, ge=0.0, le=1.0)
    seed: int = 0
    model: ModelShape = ModelShape()
    sft: SFTSettings = SFTSettings(**_BACKBONE_SFT)
    eval: RunSection | None = None  # the backbone's own transport rate

    @pydantic.field_validator("sft", mode="before")
    @classmethod
    def _sft_defaults(cls, v):
        return {**_BACKBONE_SFT, **v} if isinstance(v, dict) else v


# Options added after the committed study: at these defaults they stay out of the backbone's cache key and
# the pipeline's config hash, so that what the study built and recorded keeps its key and hash.
ADDED_AT_DEFAULT = {"menu_dropout": 0.0, "thoughts": "short", "law_choice": "pool", "state_laws": False}


def law_pool(manual_laws: str | None = None, state_laws: bool = False) -> list[Law]:
    """The laws a backbone learns to read: the rules analyst's laws (with `state_laws`, one per state where
    the right action turns on a state, as the analyst's option writes them) and the hand-written ones."""
    pool = [Law(name, description) for p in RULE_LAWS for name, description in laws_of(p, state_laws)]
    if manual_laws:
        names = {l.name.lower() for l in pool}
        pool += [l for l in load_laws(manual_laws) if l.name.lower() not in names]
    return pool


def drop_options(prompt: str, menu_lines: str, letter: str, rng: random.Random) -> tuple[str, str] | None:
    """The prompt with a drawn number (1 to all but one) of its menu's options other than `letter`'s
    removed, the rest relettered in their order; and the chosen option's new letter. None when the prompt
    does not end with its menu or the menu has fewer than three options."""
    lines = menu_lines.split("\n")
    chosen = next((i for i, line in enumerate(lines) if line.startswith(f"{letter}. ")), None)
    if chosen is None or len(lines) < 3 or not prompt.endswith(menu_lines):
        return None
    others = [i for i in range(len(lines)) if i != chosen]
    dropped = set(rng.sample(others, rng.randint(1, len(others) - 1)))
    kept = [line.split(". ", 1)[1] for i, line in enumerate(lines) if i not in dropped]
    new = letters(len(kept))
    at = sum(1 for i in range(chosen) if i not in dropped)
    return (prompt[:len(prompt) - len(menu_lines)] + "\n".join(f"{l}. {t}" for l, t in zip(new, kept)), new[at])


def imitation_rows(traces: str, answers: str = "texts", agents: tuple[int, ...] | None = None,
                   prompt_dir: str | None = None, max_examples: int | None = None, seed: int = 0,
                   law_share: float = 0.0, laws: list[Law] | None = None, room_fact: str = "left",
                   menu_dropout: float = 0.0, thoughts: str = "short", law_choice: str = "pool") -> list[dict]:
    """SFT rows (system, user, assistant) from every traced decision with a prompt whose action is on its
    menu: the ReAct prompt and the option chosen; or, for a drawn share `law_share` of the decisions, the
    law planner's prompt with a drawn subset of `laws` and the answer `Thought: <law> | <fact>` then the
    option (when a law of the subset bears on the action; the rules analyst's thought with `room_fact` and
    `thoughts`). `law_choice`: the law of the whole pool that bears on the action, put in the subset
    (`pool`), or the law of the drawn subset that does (`drawn`).
    A drawn share `menu_dropout` of the rows shows a shorter menu that still lists the option chosen
    (drop_options). At most `max_examples`, drawn with `seed`."""
    react = LLMPlanner(answers=answers, prompt_dir=prompt_dir)
    system = react.system()
    rng = random.Random(seed)
    # Its own stream, drawn only when asked: rows without dropout stay those of the configs before it.
    dropout_rng = random.Random(f"menu-dropout-{seed}")
    thinker = RulesAnalyst(room_fact=room_fact, thoughts=thoughts)
    law_planner = LLawCoPlanner(law_set=laws, answers=answers, prompt_dir=prompt_dir) if laws else None
    rows = []
    for rec in load_records(traces):
        for d in rec.decisions:
            if not d.prompt or (agents is not None and d.agent not in agents):
                continue
            answer = stages.answer_of(d, answers)
            if answer is None:
                continue
            prompt = d.prompt
            if menu_dropout and d.choice.letter and d.menu_lines and dropout_rng.random() < menu_dropout:
                shorter = drop_options(prompt, d.menu_lines, d.choice.letter, dropout_rng)
                if shorter is not None:
                    prompt = shorter[0]
                    answer = shorter[1] if answers == "letters" else answer
            user, content = react.user_prompt(prompt, d.agent), answer
            if laws and rng.random() < law_share:
                if law_choice == "drawn":
                    # One to five laws of the pool in a drawn order, and the one of them that bears on the action.
                    subset = rng.sample(laws, rng.randint(1, min(5, len(laws))))
                    law = thinker.law_for(d.choice.text, prompt, subset)
                else:
                    # The law that bears on the action, among up to four others, in a drawn order.
                    law = thinker.law_for(d.choice.text, prompt, laws)
                    others = [l for l in laws if l is not law]
                    subset = rng.sample(others, rng.randint(0 if law else 1, min(4, len(others))))
                    if law is not None:
                        subset.insert(rng.randint(0, len(subset)), law)
                if law is not None:
                    user = law_planner.user_prompt(prompt, d.agent, subset)
                    content = f"Thought: {thinker.reflect('', prompt, d.choice.text, subset)}\nAction: {answer}"
            rows.append({"episode_id": rec.episode_id, "agent": d.agent,
                         "messages": [{"role": "system", "content": system},
                                      {"role": "user", "content": user},
                                      {"role": "assistant", "content": content}]})
    if not rows:
        raise ValueError(f"{traces}: no decision with a prompt whose action is on its menu "
                         f"(collect with trace_jax_prompts: true)")
    if max_examples and len(rows) > max_examples:
        rows = random.Random(seed).sample(rows, max_examples)
    return rows


def build(cfg: dict, traces: str, out: str, prompt_dir: str | None = None, manual_laws: str | None = None) -> str:
    """Tokenizer (its corpus: world text and the law pool) + random model, then behaviour cloning on a mix
    of ReAct and law-format rows; returns the trained model's folder."""
    from agents.tiny_model import make_tiny_model

    m = cfg["model"]
    laws = law_pool(manual_laws, cfg.get("state_laws", False))
    thoughts = cfg.get("thoughts", "short")
    law_lines = [laws_text(laws)] + [f"Thought: {write_thought(l.name, fact, thoughts)}" for l in laws for fact in STATE_FACTS]
    base = make_tiny_model(os.path.join(out, "init"), episodes=m["episodes"], rounds=m["rounds"],
                           vocab_size=m["vocab_size"], hidden=m["hidden"], layers=m["layers"], seed=cfg["seed"],
                           extra_texts=tuple(law_lines))
    rows = imitation_rows(traces, cfg["answers"], tuple(cfg["agents"]) if cfg["agents"] is not None else None,
                          prompt_dir, cfg["max_examples"], cfg["seed"], cfg["law_share"], laws, cfg["room_fact"],
                          cfg.get("menu_dropout", 0.0), thoughts, cfg.get("law_choice", "pool"))
    data = imitation_data(out)
    stages._write_jsonl(data, rows)
    train(SFTConfig(**{**cfg["sft"], "model": base, "data": data, "output": out, "lora": False, "seed": cfg["seed"]}))
    return os.path.join(out, "model")


def imitation_data(backbone_dir: str) -> str:
    """The rows a backbone built in `backbone_dir` was cloned from."""
    return os.path.join(backbone_dir, "imitation.jsonl")


def replay_rows(backbone_dir: str, n: int, seed: int = 0) -> list[dict]:
    """`n` of the backbone's imitation rows (all of them when it has fewer), drawn with `seed`."""
    rows = load_rows(imitation_data(backbone_dir))
    return random.Random(seed).sample(rows, min(n, len(rows)))


def evaluate(cfg: dict, model: str, out: str, backends=None) -> dict:
    """Play the backbone (ReAct, options scored) as the eval config says; returns the harness results."""
    eval_cfg = load_config(cfg["eval"]["config"], list(cfg["eval"].get("overrides", [])) + [f"output={out}"])
    use_model(eval_cfg, model)
    return Harness(eval_cfg, backends).run(progress=True)


def use_model(eval_cfg: dict, model: str) -> None:
    """Point every hf backend of an eval config at `model`."""
    for spec in eval_cfg.get("backends", {}).values():
        if spec.get("type") == "hf":
            spec["model"] = model
