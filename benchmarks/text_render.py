"""Rendered prompts per second: one device-to-host transfer per round, then menu + text per agent.

    python benchmarks/text_render.py --batch 1024 --rounds 40

Each round renders one state in one style (the styles take turns round by round) in each mode: in this
process (`here`), and with a render worker writing part of the texts (`pool`, see jaxworld.text.pool).
Every mode renders the same state just after its own step (the step is run again from the same state for
each mode, untimed, as the harness steps before it renders), with its own caches of per-episode text (a
mode would otherwise find the menus the other built for that state: measured 1.2-1.8x for whichever went
second), and the modes' order alternates every two rounds, so that each style sees both orders. Building
each episode's static text (once per episode and process) falls in the first round, which is not counted.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import jax


def main() -> None:
    from agents.heuristic import heuristic_policy
    from jaxworld import dynamics, episodes
    from jaxworld import types as T
    from jaxworld.text import host as H
    from jaxworld.text import render as R
    from jaxworld.text.pool import RenderPool
    from jaxworld.text.round import render_round

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--rounds", type=int, default=40)
    ap.add_argument("--share", type=float, default=None, help="the worker's share of the texts (default: the pool's)")
    ap.add_argument("--json", default="benchmarks/results/text_render.json")
    args = ap.parse_args()
    params = T.Params()
    specs = episodes.specs(episodes.split_ids("train", args.batch))
    reset = jax.jit(jax.vmap(lambda s: dynamics.reset(s, params)))
    sud = jax.jit(jax.vmap(lambda s: dynamics.step_until_decision(s, heuristic_policy(None, s, params), params)))
    prev = reset(specs)
    pool = RenderPool() if args.share is None else RenderPool(share=args.share)
    modes = ("here", "pool")
    stats = {(mode, style): {"prompts": 0, "chars": 0, "seconds": 0.0, "rounds": []}
             for mode in modes for style in R.STYLES}
    caches = {mode: {} for mode in modes}  # each mode's own StaticText cache (text.host._STATIC)
    for i in range(args.rounds + 1):
        style = R.STYLES[i % len(R.STYLES)]
        for mode in modes if i // 2 % 2 == 0 else modes[::-1]:
            s = jax.block_until_ready(sud(prev))
            H._STATIC = caches[mode]
            t0 = time.perf_counter()
            _, batch = render_round(s, params, style, pool=pool if mode == "pool" else None)
            dt = time.perf_counter() - t0
            if i == 0:
                continue
            st = stats[mode, style]
            st["seconds"] += dt
            st["prompts"] += len(batch)
            st["chars"] += sum(len(p.text) for p in batch)
            st["rounds"].append(len(batch) / dt)
        prev = s
    pool.close()
    rows = [{"style": style, "mode": mode, "worker_share": pool.share if mode == "pool" else 0.0,
             "batch": args.batch, "rounds": len(st["rounds"]), "prompts": st["prompts"],
             "seconds": st["seconds"], "prompts_per_s": st["prompts"] / st["seconds"],
             "median_round_prompts_per_s": statistics.median(st["rounds"]),
             "mean_chars": st["chars"] / max(st["prompts"], 1)} for (mode, style), st in stats.items()]
    print("| style | mode | batch | prompts | prompts/s | median round (prompts/s) | mean chars |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['style']} | {r['mode']} | {r['batch']} | {r['prompts']} | {r['prompts_per_s']:,.0f} | "
              f"{r['median_round_prompts_per_s']:,.0f} | {r['mean_chars']:.0f} |")
    os.makedirs(os.path.dirname(args.json) or ".", exist_ok=True)
    with open(args.json, "w") as f:
        json.dump({"machine": platform.machine(), "cpus": os.cpu_count(), "date": time.strftime("%Y-%m-%d"),
                   "rows": rows}, f, indent=1)
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
