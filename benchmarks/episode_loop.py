"""The batch's episode loop, two ways, side by side in one process: a while loop per episode under vmap
(`jax.vmap(rollout.run_episode)`, which selects every episode's whole state at every round) against
one loop over the batch (`rollout.play_batch`, what `run_batch` runs). Runs alternate, so both see the
same machine; the final states are checked equal bit for bit first.

    python benchmarks/episode_loop.py --batch 1024 4096 --repeats 4

Prints a table, writes JSON.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time


def compiled_loops(batch: int, agents: str):
    """The two compiled loops for `batch` train episodes (one device), with their inputs and compile
    times (the first compiled also pays the process's first trace: compare them with care)."""
    import jax

    from jaxworld import episodes, policies, rollout
    from jaxworld import types as T

    params = policies.with_oracle_seats(T.Params(), (agents,))
    policy = policies.team_policy((agents,))
    specs = episodes.specs(episodes.split_ids("train", batch))
    loops = {"per_episode": lambda sp, p: jax.vmap(lambda s: rollout.run_episode(s, policy, p))(sp),
             "play_batch": lambda sp, p: rollout.play_batch(sp, policy, p)}
    compiled, compile_s = {}, {}
    for name, loop in loops.items():
        t0 = time.perf_counter()
        compiled[name] = jax.jit(loop, compiler_options=rollout.compiler_options()).lower(specs, params).compile()
        compile_s[name] = time.perf_counter() - t0
    return compiled, specs, params, compile_s


def measure(batch: int, agents: str, repeats: int) -> dict:
    import jax
    import numpy as np

    compiled, specs, params, compile_s = compiled_loops(batch, agents)
    finals = {name: jax.block_until_ready(f(specs, params)) for name, f in compiled.items()}
    equal = all(np.array_equal(np.asarray(a), np.asarray(b))
                for a, b in zip(jax.tree.leaves(finals["per_episode"]), jax.tree.leaves(finals["play_batch"])))
    if not equal:
        raise RuntimeError("the two loops' final states differ: the comparison would be meaningless")
    seconds: dict[str, list[float]] = {name: [] for name in compiled}
    for r in range(repeats):
        order = list(compiled) if r % 2 == 0 else list(compiled)[::-1]
        for name in order:
            t0 = time.perf_counter()
            jax.block_until_ready(compiled[name](specs, params))
            seconds[name].append(time.perf_counter() - t0)
    median = {name: statistics.median(v) for name, v in seconds.items()}
    return {"agents": agents, "batch": batch,
            "seconds": seconds, "median_s": median, "compile_s": compile_s,
            "speedup": median["per_episode"] / median["play_batch"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, nargs="+", default=[1024, 4096])
    ap.add_argument("--agents", default="heuristic")
    ap.add_argument("--repeats", type=int, default=4)
    ap.add_argument("--json", default="benchmarks/results/episode_loop.json")
    args = ap.parse_args()
    try:
        rows = [measure(b, args.agents, args.repeats) for b in args.batch]
    except RuntimeError as e:
        raise SystemExit(str(e)) from None
    print("| agents | batch | per-episode loops (s, median) | one loop (s, median) | speedup | compile (s): per-episode, one |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        m, c = r["median_s"], r["compile_s"]
        print(f"| {r['agents']} | {r['batch']} | {m['per_episode']:.2f} | {m['play_batch']:.2f} | {r['speedup']:.3f}x | "
              f"{c['per_episode']:.1f}, {c['play_batch']:.1f} |")
    from jaxworld.files import write_json_atomic

    write_json_atomic(args.json, {"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
                                  "date": time.strftime("%Y-%m-%d"), "rows": rows})
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
