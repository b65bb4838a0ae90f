"""Rendered prompts per second: one device-to-host transfer per round, then menu + text per agent.

    python benchmarks/text_render.py --batch 1024 --rounds 40

Each round steps the batch of heuristic episodes to their next decision (untimed) and renders the
deciding agents' prompts (timed), the two styles taking turns round by round. Building each episode's
static text (once per episode and process) falls in the first round, which is not counted.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import jax


def main() -> None:
    from jaxworld import dynamics, episodes
    from jaxworld import types as T
    from jaxworld.files import write_json_atomic
    from jaxworld.policies.heuristic import heuristic_policy
    from jaxworld.text import render as R
    from jaxworld.text.round import render_round

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--rounds", type=int, default=40)
    ap.add_argument("--json", default="benchmarks/results/text_render.json")
    args = ap.parse_args()
    params = T.Params()
    specs = episodes.specs(episodes.split_ids("train", args.batch))
    reset = jax.jit(jax.vmap(lambda s: dynamics.reset(s, params)))
    sud = jax.jit(jax.vmap(lambda s: dynamics.step_until_decision(s, heuristic_policy(None, s, params), params)))
    state = reset(specs)
    stats = {style: {"prompts": 0, "chars": 0, "seconds": 0.0, "rounds": []} for style in R.STYLES}
    for i in range(args.rounds + 1):
        style = R.STYLES[i % len(R.STYLES)]
        state = jax.block_until_ready(sud(state))
        t0 = time.perf_counter()
        _, batch = render_round(state, params, style)
        dt = time.perf_counter() - t0
        if i == 0:
            continue
        st = stats[style]
        st["seconds"] += dt
        st["prompts"] += len(batch)
        st["chars"] += sum(len(p.text) for p in batch)
        st["rounds"].append(len(batch) / dt)
    rows = [{"style": style, "batch": args.batch, "rounds": len(st["rounds"]), "prompts": st["prompts"],
             "seconds": st["seconds"], "prompts_per_s": st["prompts"] / st["seconds"],
             "median_round_prompts_per_s": statistics.median(st["rounds"]),
             "mean_chars": st["chars"] / max(st["prompts"], 1)} for style, st in stats.items()]
    print("| style | batch | prompts | prompts/s | median round (prompts/s) | mean chars |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['style']} | {r['batch']} | {r['prompts']} | {r['prompts_per_s']:,.0f} | "
              f"{r['median_round_prompts_per_s']:,.0f} | {r['mean_chars']:.0f} |")
    write_json_atomic(args.json, {"machine": platform.machine(), "cpus": os.cpu_count(),
                                  "date": time.strftime("%Y-%m-%d"), "rows": rows})
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
