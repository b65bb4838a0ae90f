"""Rendered prompts per second: one device-to-host transfer per round, then menu + text per agent.

    python benchmarks/text_render.py --batch 1024 --rounds 20
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import jax


def main() -> None:
    from agents.heuristic import heuristic_policy
    from jaxworld import dynamics, episodes
    from jaxworld import types as T
    from jaxworld.text import render as R
    from jaxworld.text.round import render_round

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--json", default="benchmarks/results/text_render.json")
    args = ap.parse_args()
    params = T.Params()
    specs = episodes.specs(episodes.split_ids("train", args.batch))
    reset = jax.jit(jax.vmap(lambda s: dynamics.reset(s, params)))
    sud = jax.jit(jax.vmap(lambda s: dynamics.step_until_decision(s, heuristic_policy(None, s, params), params)))
    state = reset(specs)
    rows = []
    for style in R.STYLES:
        s = state
        prompts, chars, seconds = 0, 0, 0.0
        for _ in range(args.rounds):
            s = jax.block_until_ready(sud(s))
            t0 = time.perf_counter()
            _, batch = render_round(s, params, style)
            seconds += time.perf_counter() - t0
            prompts += len(batch)
            chars += sum(len(p.text) for p in batch)
        rows.append({"style": style, "batch": args.batch, "prompts": prompts, "seconds": seconds,
                     "prompts_per_s": prompts / seconds, "mean_chars": chars / max(prompts, 1)})
    print("| style | batch | prompts | prompts/s | mean chars |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['style']} | {r['batch']} | {r['prompts']} | {r['prompts_per_s']:,.0f} | {r['mean_chars']:.0f} |")
    os.makedirs(os.path.dirname(args.json) or ".", exist_ok=True)
    with open(args.json, "w") as f:
        json.dump({"machine": platform.machine(), "cpus": os.cpu_count(), "date": time.strftime("%Y-%m-%d"),
                   "rows": rows}, f, indent=1)
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
