"""Harness overhead and batched generation.

    python benchmarks/harness_overhead.py --batch 1024 --rounds 30

1. decisions/s of the whole loop (render, parse, trace, step) with a scripted backend that answers at once;
2. the `hf` backend on a tiny model: batched generation against one-by-one, at batch 64.
Prints tables and writes JSON.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import tempfile
import time


def scripted_answer(request):
    text = request.messages[-1][1]
    m = re.search(r"^([A-Z]+)\. go grasp", text, re.M)
    return m.group(1) if m else "A"


def harness_rates(batch: int, rounds: int, lanes: int = 1) -> list[dict]:
    """`rounds` rounds of the harness's own loop (`Harness.rounds`: render, parse, trace, step, write
    finished episodes) after one round of warm-up (compiling). A round is one pass over all lanes; a round
    begins by waiting for the previous step, so the rounds' total leaves out only the last step."""
    from agents.harness import Harness
    from agents.llm.scripted import ScriptedBackend
    from jaxworld.trace import TraceWriter
    from jaxworld import episodes

    with tempfile.TemporaryDirectory() as out:
        cfg = {"name": "overhead", "split": "train", "episodes": batch, "batch_size": batch, "style": "full",
               "agents": [{"planner": "react", "backend": "s"}], "output": out, "trace_prompts": False}
        h = Harness(cfg, {"s": ScriptedBackend(scripted_answer)}, lanes=lanes)
        with TraceWriter(out) as writer:
            loop = h.rounds(episodes.split_ids("train", batch), writer)
            for _ in range(lanes):  # warm-up: the first round compiles the step
                next(loop)
            decisions = 0
            t0 = time.perf_counter()
            for _ in range(rounds * lanes):
                decisions += next(loop)
            seconds = time.perf_counter() - t0
            loop.close()
    return [{"mode": "here", "batch": batch, "rounds": rounds, "lanes": lanes, "decisions": decisions,
             "seconds": seconds, "decisions_per_s": decisions / seconds}]


def hf_speedup(batch: int, max_tokens: int) -> dict:
    from agents.llm.base import Request, Sampling
    from agents.llm.hf import HFBackend
    from agents.tiny_model import make_tiny_model

    with tempfile.TemporaryDirectory() as d:
        path = make_tiny_model(d, episodes=8, rounds=10, vocab_size=2048, hidden=128, layers=4)
        corpus = open(os.path.join(path, "corpus.txt")).read().split("\n\n")
        hf = HFBackend(path, batch_size=batch)
        s = Sampling(temperature=0.0, max_tokens=max_tokens)
        reqs = [Request.chat([{"role": "user", "content": corpus[i % len(corpus)][:1500]}], s) for i in range(batch)]
        hf.generate(reqs[:2])
        t_batch = float("inf")
        for _ in range(3):  # best of three: the first large batch also pays for memory growth
            t0 = time.perf_counter()
            batched = hf.generate(reqs)
            t_batch = min(t_batch, time.perf_counter() - t0)
        t0 = time.perf_counter()
        single = [hf.generate([r])[0] for r in reqs]
        t_single = time.perf_counter() - t0
        same = [a.text for a in batched] == [b.text for b in single]
        tokens = sum(r.completion_tokens for r in batched)
    return {"batch": batch, "max_tokens": max_tokens, "batched_s": t_batch, "one_by_one_s": t_single,
            "speedup": t_single / t_batch, "same_outputs": same, "batched_tokens_per_s": tokens / t_batch}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--rounds", type=int, default=30)
    ap.add_argument("--lanes", type=int, default=1, help="harness lanes")
    ap.add_argument("--hf-batch", type=int, default=64)
    ap.add_argument("--max-tokens", type=int, default=32)
    ap.add_argument("--json", default="benchmarks/results/harness_overhead.json")
    args = ap.parse_args()
    rates = harness_rates(args.batch, args.rounds, args.lanes)
    print("| mode | batch | lanes | rounds | decisions | decisions/s |\n|---|---|---|---|---|---|")
    for h in rates:
        print(f"| {h['mode']} | {h['batch']} | {h['lanes']} | {h['rounds']} | {h['decisions']} | "
              f"{h['decisions_per_s']:,.0f} |")
    g = hf_speedup(args.hf_batch, args.max_tokens)
    print("| hf batch | new tokens | batched (s) | one by one (s) | speedup | same outputs |\n|---|---|---|---|---|---|")
    print(f"| {g['batch']} | {g['max_tokens']} | {g['batched_s']:.2f} | {g['one_by_one_s']:.2f} | "
          f"{g['speedup']:.1f}x | {g['same_outputs']} |")
    from jaxworld.files import write_json_atomic

    write_json_atomic(args.json, {"machine": platform.machine(), "cpus": os.cpu_count(),
                                  "date": time.strftime("%Y-%m-%d"), "harness": rates, "hf": g})
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
