"""Frames per second of whole heuristic episodes, batched (and sharded over local devices).

    python benchmarks/world_throughput.py --batch 1024 4096 --devices 1 2
    python benchmarks/world_throughput.py --batch 4096 --devices 1 --peers   # beside JaxMARL Overcooked

`--peers` (needs jaxmarl: `pip install -e '.[bench]'`) also times JaxMARL's Overcooked in the same
process, at the same batch, with random actions for its 400-step episodes (auto-reset), alternating
with the world's runs. Units differ: a world frame is 1/17 of a move in tw1, an Overcooked step is one
action of each agent; so it reports both frames/s against env steps/s and agent actions/s (the world's
decisions, Overcooked's two actions a step).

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


def world_program(batch: int, agents: str):
    """The world's whole-episode program for `batch` train episodes, compiled, with its inputs and the
    first call's times: trace (lowering), compile, and the first run (as the world issue counts them)."""
    import jax

    from jaxworld import policies, rollout
    from jaxworld import batch as batching
    from jaxworld import episodes
    from jaxworld import types as T

    params = policies.with_oracle_seats(T.Params(), (agents,))
    specs, _ = batching.pad_to_devices(episodes.specs(episodes.split_ids("train", batch)))
    specs = batching.shard(specs)
    t0 = time.perf_counter()
    lowered = rollout.run_batch.lower(specs, (agents,), params)
    t1 = time.perf_counter()
    program = lowered.compile()
    t2 = time.perf_counter()
    jax.block_until_ready(program(specs, params))
    times = {"trace_s": t1 - t0, "compile_s": t2 - t1, "first_call_s": time.perf_counter() - t0}
    return program, specs, params, times


def measure(batch: int, agents: str, repeats: int, world=None) -> dict:
    """Best of `repeats` runs of the world's program (`world`: world_program's result, else built here)."""
    import jax
    import numpy as np

    from jaxworld import rollout

    program, specs, params, times = world or world_program(batch, agents)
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
        "episodes_per_s": batch / best, **times, "trace_compile_s": times["trace_s"] + times["compile_s"],
        "compiler_options": rollout.compiler_options(),
        "transport_rate": float(np.asarray(m["transport_rate"]).mean()),
    }


OVERCOOKED_STEPS = 400  # JaxMARL Overcooked's episode length


def overcooked_program(batch: int):
    """A jitted run of `batch` Overcooked environments for OVERCOOKED_STEPS steps with random actions
    (auto-reset), returning the summed reward so every step's outputs stay alive. It takes one key per
    environment; keys placed with `batch.shard` spread the environments over the devices, as the
    world's episodes are."""
    import jax
    import jax.numpy as jnp

    try:
        import jaxmarl
    except ImportError as e:
        raise SystemExit(f"--peers needs jaxmarl (pip install -e '.[bench]'): {e}") from None
    env = jaxmarl.make("overcooked")
    n_actions = [env.action_space(a).n for a in env.agents]

    @jax.jit
    def run(keys):
        _, state = jax.vmap(env.reset)(keys)

        def one(carry, _):
            state, keys, total = carry
            split = jax.vmap(lambda k: jax.random.split(k, len(env.agents) + 2))(keys)
            actions = {a: jax.vmap(lambda k, n=n: jax.random.randint(k, (), 0, n))(split[:, i])
                       for i, (a, n) in enumerate(zip(env.agents, n_actions))}
            _, state, reward, _, _ = jax.vmap(env.step)(split[:, -1], state, actions)
            return (state, split[:, -2], total + sum(reward.values()).sum()), None

        (_, _, total), _ = jax.lax.scan(one, (state, keys, jnp.float32(0)), None, length=OVERCOOKED_STEPS)
        return total

    return run, len(env.agents)


def measure_peers(batch: int, agents: str, repeats: int, world=None) -> dict:
    """The world's whole episodes and Overcooked's steps, alternated in one process (best of `repeats`;
    `world`: world_program's result, else built here)."""
    import jax
    import numpy as np

    from jaxworld import batch as batching

    world, specs, params, _ = world or world_program(batch, agents)
    overcooked, n_agents = overcooked_program(batch)
    keys, _ = batching.pad_to_devices(jax.random.split(jax.random.key(0), batch))
    keys, n_envs = batching.shard(keys), keys.shape[0]
    jax.block_until_ready(overcooked(keys))
    best = {"world": float("inf"), "overcooked": float("inf")}
    for r in range(repeats):
        for name in (("world", "overcooked") if r % 2 == 0 else ("overcooked", "world")):
            t0 = time.perf_counter()
            if name == "world":
                _, m = world(specs, params)
                frames, decisions = int(np.asarray(m["frames"]).sum()), int(np.asarray(m["decisions"]).sum())
            else:
                jax.block_until_ready(overcooked(keys))
            best[name] = min(best[name], time.perf_counter() - t0)
    frames_s, steps_s = frames / best["world"], n_envs * OVERCOOKED_STEPS / best["overcooked"]
    decisions_s, actions_s = decisions / best["world"], n_agents * steps_s
    return {"agents": agents, "batch": batch, "devices": jax.device_count(), "world_frames_per_s": frames_s,
            "overcooked_steps_per_s": steps_s, "frames_vs_steps": frames_s / steps_s,
            "world_decisions_per_s": decisions_s, "overcooked_actions_per_s": actions_s,
            "actions_ratio": decisions_s / actions_s}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, nargs="+", default=[1024, 4096])
    ap.add_argument("--devices", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--agents", default="heuristic")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--json", default="benchmarks/results/world_throughput.json")
    ap.add_argument("--peers", action="store_true", help="also time JaxMARL Overcooked beside the world")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        rows, peers = [], []
        for b in args.batch:
            world = world_program(b, args.agents)  # compiled once, for both measurements
            rows.append(measure(b, args.agents, args.repeats, world))
            if args.peers:
                peers.append(measure_peers(b, args.agents, args.repeats, world))
        print(json.dumps({"rows": rows, "peers": peers}))
        return
    rows, peers = [], []
    for d in args.devices:
        env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={d}")
        cmd = [sys.executable, __file__, "--worker", "--agents", args.agents, "--repeats", str(args.repeats),
               "--batch", *map(str, args.batch)] + (["--peers"] if args.peers else [])
        done = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if done.returncode:
            raise SystemExit(done.stderr.strip().splitlines()[-1] if done.stderr.strip() else f"worker failed ({done.returncode})")
        got = json.loads(done.stdout.strip().splitlines()[-1])
        rows += got["rows"]
        peers += got["peers"]
    print("| agents | devices | batch | frames/s | episodes/s | s per batch | trace + compile (s) | first call (s) "
          "| state bytes/episode | Comp. |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['agents']} | {r['devices']} | {r['batch']} | {r['frames_per_s']:,.0f} | "
              f"{r['episodes_per_s']:.1f} | {r['seconds_per_batch']:.2f} | {r['trace_compile_s']:.1f} | "
              f"{r['first_call_s']:.1f} | "
              f"{r['state_bytes_per_episode']:,} | {r['transport_rate']:.3f} |")
    if peers:
        print("\nBeside JaxMARL Overcooked, alternated in one process (random Overcooked actions):\n")
        print("| devices | batch | world frames/s | Overcooked steps/s | ratio | world decisions/s "
              "| Overcooked agent actions/s | ratio |")
        print("|---|---|---|---|---|---|---|---|")
        for r in peers:
            print(f"| {r['devices']} | {r['batch']} | {r['world_frames_per_s']:,.0f} | {r['overcooked_steps_per_s']:,.0f} | "
                  f"{r['frames_vs_steps']:.2f}x | {r['world_decisions_per_s']:,.0f} | "
                  f"{r['overcooked_actions_per_s']:,.0f} | {r['actions_ratio']:.3f}x |")
    from jaxworld.files import write_json_atomic

    write_json_atomic(args.json, {"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
                                  "date": time.strftime("%Y-%m-%d"), "rows": rows, "peers": peers})
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
