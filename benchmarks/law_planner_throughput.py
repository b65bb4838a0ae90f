"""Law planner decisions/s on the CPU backbone's shape: what the law study's evaluation costs per decision.

    python benchmarks/law_planner_throughput.py                       # a random model of the backbone's shape
    python benchmarks/law_planner_throughput.py --model runs/llawco/cpu_study/backbone/model --batches 16,32,64
    python benchmarks/law_planner_throughput.py --thought observed --decoding score --batches 16

A decision is one request as the study's evaluation sends it: the `compact` observation of a real test
state (JAX rollout), the law prompt with five of the rules analyst's laws, the planner options of
`configs/eval/llawco_study.yaml` (its fixed messages among the answers), a thought of at most
`--max-tokens` tokens and the action decoded through the prefix tree of the menu's options
(`allowed_decoding: greedy`). Random weights seldom end the thought early, so their rate is a lower bound
for a trained backbone. Each batch runs three backends side by side in one process: the default (the
shared prompt prefix run once, a static KV cache), whole prompts, and a dynamic KV cache.
`--thought observed` makes the thought one of the prompt's laws with its observed fact, chosen with the
action among about 42 answers (`thought_decoding: observed`), and `--decoding score` picks the answer of
highest summed log-likelihood instead of walking the answers' prefix tree greedily.
Goal (the law-study issue): >= 50 decisions/s at batch 64. Prints a table and writes JSON under
benchmarks/results/.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from llm_throughput import measure  # noqa: E402  (the same timing: best of repeats after a warm-up call)


STUDY_EVAL = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "configs", "eval", "llawco_study.yaml")


def study_planner_options() -> dict:
    """The law planner's options in the law study's evaluation config."""
    from agents.config import load_config

    seat = load_config(STUDY_EVAL)["agents"][0]
    return dict(seat.get("options", {}))


def law_requests(n: int, max_tokens: int, laws: int = 5, thought: str = "free"):
    """`n` law-planner requests (with their menus) on real compact observations of test episodes, taken
    at several decision rounds of a heuristic team so that states vary."""
    import jax

    from agents.llm.base import Sampling
    from agents.planners import Decision
    from jaxworld import dynamics, episodes
    from jaxworld import types as T
    from jaxworld.policies import get_policy
    from jaxworld.text.round import render_round
    from llawco.analysts import RULE_LAWS
    from llawco.inference import LLawCoPlanner
    from llawco.laws import Law

    params = T.Params()
    ids = episodes.split_ids("test", 32)
    state = jax.jit(jax.vmap(lambda s: dynamics.reset(s, params)))(episodes.specs(ids))
    policy = get_policy("heuristic")
    step = jax.jit(jax.vmap(lambda s: dynamics.step_until_decision(s, policy(None, s, params), params)))
    law_set = [Law(name, text) for name, text in list(RULE_LAWS.values())[:laws]]
    # The study's planner options (its fixed messages among them): without them a menu's open message
    # would make the request free text, and no action would be decoded on the menu.
    planner = LLawCoPlanner(law_set=law_set, **study_planner_options(), thought_decoding=thought,
                            sampling=Sampling(temperature=0.0, max_tokens=max_tokens))
    out = []
    while len(out) < n:
        _, prompts = render_round(state, params, style="compact")
        for p in prompts:
            out.append(planner.action_request(Decision(ids[p.episode], p.agent, 0, p.text, len(out)), p.menu))
        state = step(state)
    return out[:n]


def run(args) -> dict:
    from agents.config import build_backends
    from agents.tiny_model import make_tiny_model

    batches = [int(b) for b in args.batches.split(",")]
    requests = law_requests(max(batches), args.max_tokens, thought=args.thought)
    with tempfile.TemporaryDirectory() as tmp:
        model = args.model or make_tiny_model(os.path.join(tmp, "model"), episodes=8, rounds=8)
        spec = {"type": "hf", "model": model, "batch_size": max(batches), "allowed_decoding": args.decoding}
        # The default (prefix shared, static cache) beside whole prompts and beside a dynamic cache.
        backends = build_backends({"shared": spec, "whole": {**spec, "share_prefix": False},
                                   "dynamic": {**spec, "kv_cache": "dynamic"}})
        prompts = [backends["shared"].tokenizer(backends["shared"].prompt_text(r), add_special_tokens=False)["input_ids"]
                   for r in requests]
        rows = []
        for b in batches:
            # Side by side in one process, the order rotating by batch.
            modes = ("shared", "whole", "dynamic")[len(rows) % 3:] + ("shared", "whole", "dynamic")[:len(rows) % 3]
            got = {m: measure(backends[m], requests, b, args.repeats) for m in modes}
            head = len(os.path.commonprefix([tuple(p) for p in prompts[:b]]))
            rate = {m: got[m]["decisions_per_s"] for m in modes}
            rows.append({**got["shared"], "shared_tokens": head,
                         "whole_decisions_per_s": rate["whole"], "ratio": rate["shared"] / rate["whole"],
                         "dynamic_decisions_per_s": rate["dynamic"], "static_ratio": rate["shared"] / rate["dynamic"]})
            print(f"batch {b}: {rate['shared']:.1f} decisions/s; whole prompts {rate['whole']:.1f}, "
                  f"dynamic cache {rate['dynamic']:.1f}", file=sys.stderr)
    return {"date": time.strftime("%Y-%m-%d"), "device": f"{platform.processor() or platform.machine()} CPU",
            "cpus": os.cpu_count(), "model": args.model or "random weights, backbone shape (128 x 4)",
            "max_tokens": args.max_tokens, "thought": args.thought, "decoding": args.decoding,
            "answers": sum(len(r.allowed) for r in requests) / len(requests), "rows": rows,
            "goal": {"batch": 64, "decisions_per_s": 50}}


def table(result: dict) -> str:
    thought = (f"thought of at most {result['max_tokens']} tokens, action decoded on the menu"
               if result["thought"] == "free" else "thought and action chosen together")
    lines = [f"Law planner on {result['model']}, {result['device']} ({result['cpus']} cores); {thought} "
             f"({result['answers']:.1f} answers a decision, `allowed_decoding: {result['decoding']}`)", "",
             "| batch | prompt tokens | shared prefix tokens | new tokens | decisions/s | whole prompts | ratio "
             "| dynamic cache | ratio |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in result["rows"]:
        lines.append(f"| {r['batch']} | {r['prompt_tokens']:.0f} | {r['shared_tokens']} | {r['new_tokens']:.1f} | "
                     f"{r['decisions_per_s']:.1f} | {r['whole_decisions_per_s']:.1f} | {r['ratio']:.2f}x | "
                     f"{r['dynamic_decisions_per_s']:.1f} | {r['static_ratio']:.2f}x |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=None, help="a trained backbone folder (default: random weights)")
    ap.add_argument("--batches", default="16,32,64")
    ap.add_argument("--max-tokens", type=int, default=24)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--thought", choices=("free", "observed"), default="free", help="the planner's thought_decoding")
    ap.add_argument("--decoding", choices=("greedy", "score"), default="greedy", help="the backend's allowed_decoding")
    ap.add_argument("--json", default=os.path.join(os.path.dirname(__file__), "results", "law_planner_throughput.json"))
    args = ap.parse_args(argv)
    result = run(args)
    print(table(result))
    os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
    tmp = args.json + ".tmp"
    with open(tmp, "w") as f:
        json.dump(result, f, indent=1)
    os.replace(tmp, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
