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

import copy
import os
import random

from llawco import stages
from llawco.traces import command_text, load_records

DEFAULTS = {
    "dir": None,  # where it is built (default: the pipeline's run_dir/backbone); variants share one
    "traces": None,  # heuristic traces with prompts (a harness folder); the pipeline's collection by default
    "answers": "texts",
    "agents": None,  # only these agents' decisions (None: both)
    "max_examples": 6000,
    "seed": 0,
    "model": {"episodes": 32, "rounds": 30, "vocab_size": 2048, "hidden": 128, "layers": 4},
    "sft": {"epochs": 1, "batch_size": 16, "learning_rate": 2e-3, "max_length": 768, "prompt_loss_weight": 0.5},
    "eval": None,  # {config: eval yaml, overrides: [...]}: the backbone's own transport rate
}


def backbone_config(spec: dict | None) -> dict:
    spec = dict(spec or {})
    unknown = sorted(set(spec) - set(DEFAULTS))
    if unknown:
        raise ValueError(f"backbone: unknown key(s) {unknown}; allowed: {', '.join(DEFAULTS)}")
    cfg = copy.deepcopy(DEFAULTS)
    for key in ("model", "sft"):
        cfg[key].update(spec.pop(key, None) or {})
    cfg.update(spec)
    if cfg["answers"] not in ("letters", "texts"):
        raise ValueError(f"backbone.answers must be letters or texts, got {cfg['answers']!r}")
    return cfg


def imitation_rows(traces: str, answers: str = "texts", agents: tuple[int, ...] | None = None,
                   prompt_dir: str | None = None, max_examples: int | None = None, seed: int = 0) -> list[dict]:
    """SFT rows (system, user = the ReAct prompt, assistant = the option chosen) from every traced
    decision with a prompt whose action is on its menu. At most `max_examples`, drawn with `seed`."""
    from agents.planners import LLMPlanner

    planner = LLMPlanner(answers=answers, prompt_dir=prompt_dir)
    system = planner.system()
    rows = []
    for rec in load_records(traces):
        for d in rec["decisions"]:
            if not d.get("prompt") or (agents is not None and d["agent"] not in agents):
                continue
            answer = stages.answer_of(d["prompt"], command_text(rec["episode_id"], d["command"]), answers)
            if answer is None:
                continue
            rows.append({"episode_id": rec["episode_id"], "agent": d["agent"],
                         "messages": [{"role": "system", "content": system},
                                      {"role": "user", "content": planner.user_prompt(d["prompt"], d["agent"])},
                                      {"role": "assistant", "content": answer}]})
    if not rows:
        raise ValueError(f"{traces}: no decision with a prompt whose action is on its menu "
                         f"(collect with trace_jax_prompts: true)")
    if max_examples and len(rows) > max_examples:
        rows = random.Random(seed).sample(rows, max_examples)
    return rows


def build(cfg: dict, traces: str, out: str, prompt_dir: str | None = None) -> str:
    """Tokenizer + random model, then behaviour cloning; returns the trained model's folder."""
    from agents.tiny_model import make_tiny_model
    from llawco.sft import SFTConfig, train

    m = cfg["model"]
    base = make_tiny_model(os.path.join(out, "init"), episodes=m["episodes"], rounds=m["rounds"],
                           vocab_size=m["vocab_size"], hidden=m["hidden"], layers=m["layers"], seed=cfg["seed"])
    rows = imitation_rows(traces, cfg["answers"], tuple(cfg["agents"]) if cfg["agents"] is not None else None,
                          prompt_dir, cfg["max_examples"], cfg["seed"])
    data = os.path.join(out, "imitation.jsonl")
    stages._write_jsonl(data, rows)
    train(SFTConfig(model=base, data=data, output=out, lora=False, seed=cfg["seed"], **cfg["sft"]))
    return os.path.join(out, "model")


def evaluate(cfg: dict, model: str, out: str, backends=None) -> dict:
    """Play the backbone (ReAct, options scored) as the eval config says; returns the harness results."""
    from agents.config import load_config
    from agents.harness import Harness

    eval_cfg = load_config(cfg["eval"]["config"], list(cfg["eval"].get("overrides", [])) + [f"output={out}"])
    use_model(eval_cfg, model)
    return Harness(eval_cfg, backends).run(progress=True)


def use_model(eval_cfg: dict, model: str) -> None:
    """Point every hf backend of an eval config at `model`."""
    for spec in eval_cfg.get("backends", {}).values():
        if spec.get("type") == "hf":
            spec["model"] = model
