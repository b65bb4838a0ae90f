"""The batch's episode loop, three ways, side by side in one process: a while loop per episode under vmap
(`jax.vmap(rollout.run_episode)`, which selects every episode's whole state at every round); one loop
of vmapped rounds over the batch (`jax.vmap(rollout.decision_round)`, each round held for its slowest
episode); and `rollout.play_batch` (what `run_batch` runs), whose rounds end at a quorum, at each
`--quorum`. Runs alternate, so all see the same machine; the final states are checked equal bit for
bit first.

    python benchmarks/episode_loop.py --batch 1024 4096 --repeats 4 --quorum 0.5 0.75 1

Prints a table, writes JSON.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time


def compiled_loops(batch: int, agents: str, quorums: list[float]):
    """The compiled loops for `batch` train episodes (one device), with their inputs and compile
    times (the first compiled also pays the process's first trace: compare them with care)."""
    import jax
    import jax.numpy as jnp

    from jaxworld import dynamics, episodes, policies, rollout
    from jaxworld import types as T

    params = policies.with_oracle_seats(T.Params(), (agents,))
    policy = policies.team_policy((agents,))
    specs = episodes.specs(episodes.split_ids("train", batch))
    def vmapped_rounds(sp, p):
        start = jax.vmap(lambda s: dynamics.reset(s, p))(sp)
        return jax.lax.while_loop(lambda s: ~jnp.all(s.done), jax.vmap(rollout.decision_round(policy, p)), start)

    loops = {"per_episode": lambda sp, p: jax.vmap(lambda s: rollout.run_episode(s, policy, p))(sp),
             "vmapped_rounds": vmapped_rounds}
    for q in quorums:
        loops[f"play_batch@{q:g}"] = lambda sp, p, q=q: rollout.play_batch(sp, policy, p, quorum=q)
    compiled, compile_s = {}, {}
    for name, loop in loops.items():
        t0 = time.perf_counter()
        compiled[name] = jax.jit(loop, compiler_options=rollout.compiler_options()).lower(specs, params).compile()
        compile_s[name] = time.perf_counter() - t0
    return compiled, specs, params, compile_s


def measure(batch: int, agents: str, repeats: int, quorums: list[float]) -> dict:
    import jax
    import numpy as np

    from jaxworld import rollout

    compiled, specs, params, compile_s = compiled_loops(batch, agents, quorums)
    finals = {name: jax.block_until_ready(f(specs, params)) for name, f in compiled.items()}
    for name, final in finals.items():
        if not all(np.array_equal(np.asarray(a), np.asarray(b))
                   for a, b in zip(jax.tree.leaves(finals["per_episode"]), jax.tree.leaves(final))):
            raise RuntimeError(f"{name}'s final states differ from per_episode's: the comparison would be meaningless")
    seconds: dict[str, list[float]] = {name: [] for name in compiled}
    for r in range(repeats):
        order = list(compiled) if r % 2 == 0 else list(compiled)[::-1]
        for name in order:
            t0 = time.perf_counter()
            jax.block_until_ready(compiled[name](specs, params))
            seconds[name].append(time.perf_counter() - t0)
    median = {name: statistics.median(v) for name, v in seconds.items()}
    return {"agents": agents, "batch": batch, "default_quorum": rollout.ROUND_QUORUM,
            "seconds": seconds, "median_s": median, "compile_s": compile_s,
            "speedup_over_per_episode": {n: median["per_episode"] / m for n, m in median.items()},
            "speedup_over_vmapped_rounds": {n: median["vmapped_rounds"] / m for n, m in median.items()}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, nargs="+", default=[1024, 4096])
    ap.add_argument("--agents", default="heuristic")
    ap.add_argument("--repeats", type=int, default=4)
    ap.add_argument("--quorum", type=float, nargs="+", default=[0.75],
                    help="play_batch's round quorums to time (shares in [0, 1])")
    ap.add_argument("--json", default="benchmarks/results/episode_loop.json")
    args = ap.parse_args()
    bad = [q for q in args.quorum if not 0.0 <= q <= 1.0]
    if bad:
        raise SystemExit(f"--quorum: each value must be a share in [0, 1], got {bad[0]}")
    try:
        rows = [measure(b, args.agents, args.repeats, args.quorum) for b in args.batch]
    except RuntimeError as e:
        raise SystemExit(str(e)) from None
    print("| agents | batch | loop | s (median) | x per-episode | x vmapped rounds | compile (s) |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        for name, m in r["median_s"].items():
            print(f"| {r['agents']} | {r['batch']} | {name} | {m:.2f} | {r['speedup_over_per_episode'][name]:.3f}x | "
                  f"{r['speedup_over_vmapped_rounds'][name]:.3f}x | {r['compile_s'][name]:.1f} |")
    from jaxworld.files import write_json_atomic

    write_json_atomic(args.json, {"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
                                  "date": time.strftime("%Y-%m-%d"), "rows": rows})
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
