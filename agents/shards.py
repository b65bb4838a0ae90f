"""Runs split over machines: shard I of N of a config's episodes, and the merge of the shards' folders into
the results of one run (for Slurm array jobs that share vLLM endpoints; see the README)."""

from __future__ import annotations

import json
import os

from agents import results as R
from jaxworld import episodes
from jaxworld import types as T
from jaxworld.trace import TraceWriter, read_records


def check_shard(shard) -> tuple[int, int] | None:
    """A shard (i, n) with 0 <= i < n, or None; ValueError naming the allowed values otherwise."""
    if shard is None:
        return None
    try:
        i, n = (int(v) for v in shard)
    except (TypeError, ValueError):
        raise ValueError(f"shard must be a pair (i, n) of integers, got {shard!r}") from None
    if n < 1 or not 0 <= i < n:
        raise ValueError(f"shard {i}/{n}: the shard count n must be >= 1 and the index i in [0, n - 1]")
    return i, n


def parse_shard(text: str) -> tuple[int, int]:
    """'I/N' -> (I, N): shard I (0-based, as Slurm's SLURM_ARRAY_TASK_ID with --array=0-N-1) of N."""
    parts = text.split("/")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise ValueError(f"--shard must be I/N with integers 0 <= I < N, e.g. 0/4, got {text!r}")
    return check_shard((int(parts[0]), int(parts[1])))


def shard_folder(output: str, shard: tuple[int, int]) -> str:
    """Where shard (i, n) of a run writes: its own folder under the run's output."""
    return os.path.join(output, f"shard-{shard[0]}-of-{shard[1]}")


def merge(folders: list[str], out: str) -> dict:
    """Join the folders of a run's shards (or of any runs of one config) into the results of one run in
    `out`: every episode's final record copied into one trace file there (a scored record wins over a
    backend error), and results.json / results.md over the config's whole episode list, as one unsharded
    run writes them. The config comes from the folders' results.json and must be the same in all."""
    if not folders:
        raise ValueError("merge: give at least one run folder")
    cfgs = []
    for f in folders:
        path = os.path.join(f, "results.json")
        try:
            with open(path, encoding="utf-8") as fh:
                cfgs.append(json.load(fh)["config"])
        except FileNotFoundError:
            raise ValueError(f"merge: {path} is missing: run `agents eval` (with --shard) there first") from None
        except (json.JSONDecodeError, KeyError):
            raise ValueError(f"merge: {path} is not a results file of agents eval") from None
        if os.path.abspath(f) == os.path.abspath(out):
            raise ValueError(f"merge: the output {out!r} is one of the folders to merge; choose another")
    digests = {R.config_hash(c) for c in cfgs}
    if len(digests) > 1:
        raise ValueError(f"merge: the folders hold runs of {len(digests)} different configs (hashes "
                         f"{sorted(digests)}); merge only the shards of one run")
    digest = digests.pop()
    cfg = dict(cfgs[0], output=out)
    records = {}
    for f in folders:
        for eid, rec in read_records(f, digest).items():
            old = records.get(eid)
            if old is None or not old.scored:
                records[eid] = rec
    os.makedirs(out, exist_ok=True)
    done = read_records(out, digest)  # (refuses an output folder of another config)
    new = [records[e] for e in sorted(records) if e not in done or done[e].to_json() != records[e].to_json()]
    if new:
        with TraceWriter(out) as writer:
            for rec in new:
                writer.write(rec)
    ids = episodes.split_ids(cfg["split"], cfg["episodes"], cfg["start"])
    team = [s["planner"] for s in cfg["agents"]]
    return R.write_results(cfg, digest, team, T.WORLD_VERSION, ids, read_records(out, digest))
