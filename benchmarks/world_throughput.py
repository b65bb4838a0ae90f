"""Frames per second of whole heuristic episodes, batched (and sharded over local devices).

    python benchmarks/world_throughput.py --batch 1024 4096 --devices 1 2

Each device count runs in its own process (XLA fixes it at start-up). Prints a table, writes JSON.
Outputs of every frame stay alive: the final states feed the metrics that are read back. The first call
is timed in parts: trace (lowering) and compile with `rollout.compiler_options()`, then its run; no
persistent compilation cache is used (that is the CLIs').
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time


def measure(batch: int, agents: str, repeats: int) -> dict:
    import jax
    import numpy as np

    from jaxworld import policies, rollout
    from jaxworld import batch as batching
    from jaxworld import episodes
    from jaxworld import types as T

    params = policies.with_oracle_seats(T.Params(), (agents,))
    ids = (episodes.split_ids("train", batch))
    specs, _ = batching.pad_to_devices(episodes.specs(ids))
    specs = batching.shard(specs)
    # The first call, split as the world issue counts it: trace (lowering) and compile, then the run.
    t0 = time.perf_counter()
    lowered = rollout.run_batch.lower(specs, (agents,), params)
    t1 = time.perf_counter()
    program = lowered.compile()
    t2 = time.perf_counter()
    final, m = program(specs, params)
    jax.block_until_ready(m)
    first_s = time.perf_counter() - t0
    trace_s, compile_s = t1 - t0, t2 - t1
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        final, m = program(specs, params)
        frames = int(np.asarray(m["frames"]).sum())
        best = min(best, time.perf_counter() - t0)
    state_bytes = sum(x.nbytes for x in jax.tree.leaves(final)) // batch
    return {
        "agents": agents, "batch": batch, "devices": jax.device_count(), "state_bytes_per_episode": state_bytes,
        "seconds_per_batch": best,
        "episode_frames": frames, "seconds": best, "frames_per_s": frames / best,
        "episodes_per_s": batch / best, "first_call_s": first_s, "trace_s": trace_s, "compile_s": compile_s,
        "trace_compile_s": trace_s + compile_s, "compiler_options": rollout.compiler_options(),
        "transport_rate": float(np.asarray(m["transport_rate"]).mean()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, nargs="+", default=[1024, 4096])
    ap.add_argument("--devices", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--agents", default="heuristic")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--json", default="benchmarks/results/world_throughput.json")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        print(json.dumps([measure(b, args.agents, args.repeats) for b in args.batch]))
        return
    rows = []
    for d in args.devices:
        env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={d}")
        cmd = [sys.executable, __file__, "--worker", "--agents", args.agents, "--repeats", str(args.repeats),
               "--batch", *map(str, args.batch)]
        out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout
        rows += json.loads(out.strip().splitlines()[-1])
    print("| agents | devices | batch | frames/s | episodes/s | s per batch | trace + compile (s) | first call (s) "
          "| state bytes/episode | Comp. |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['agents']} | {r['devices']} | {r['batch']} | {r['frames_per_s']:,.0f} | "
              f"{r['episodes_per_s']:.1f} | {r['seconds_per_batch']:.2f} | {r['trace_compile_s']:.1f} | "
              f"{r['first_call_s']:.1f} | "
              f"{r['state_bytes_per_episode']:,} | {r['transport_rate']:.3f} |")
    from jaxworld.files import write_json_atomic

    write_json_atomic(args.json, {"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
                                  "date": time.strftime("%Y-%m-%d"), "rows": rows})
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
