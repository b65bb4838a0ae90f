"""A run's results: the summary table over its episodes and the provenance that makes it reproducible
(config and its hash, git revision, package versions, world version), written atomically."""

from __future__ import annotations

import hashlib
import json
import os
import platform
import subprocess
from importlib import metadata

import numpy as np

from jaxworld.trace import STATUSES, EpisodeRecord
from jaxworld import report
from jaxworld.files import write_json_atomic, write_text_atomic

HARNESS_COLUMNS = report.COLUMNS + (
    ("tokens", "Tokens", 0),
    ("parse_failures", "Parse fail", 2),
    ("llm_calls", "LLM calls", 1),
)
# Keys that say how many episodes run, where and how fast: not what decides their outcomes.
_NOT_HASHED = ("episodes", "start", "output", "batch_size", "name", "round_frames", "_path")


# Keys added after results were committed, left out at their defaults: the configs that made those results
# keep their hashes.
_NEW_AT_DEFAULT = {"explore_status": False}


def config_hash(cfg: dict) -> str:
    """Hash of what determines the episodes' outcomes (not how many, nor where they are written)."""
    keep = {k: v for k, v in cfg.items()
            if k not in _NOT_HASHED and not (k in _NEW_AT_DEFAULT and v == _NEW_AT_DEFAULT[k])}
    return hashlib.sha256(json.dumps(keep, sort_keys=True, default=str).encode()).hexdigest()[:16]


def git_revision(where: str | None = None) -> str | None:
    """The commit of the checkout the code runs from (or of `where`), with `-dirty` appended when tracked
    files differ from it: a result made by uncommitted code must not name a commit as if it were that
    commit's. Untracked files (run folders, a virtualenv) do not count. None outside a git checkout."""
    here = where or os.path.dirname(os.path.abspath(__file__))

    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=here, capture_output=True, text=True, timeout=5).stdout.strip()

    try:
        revision = git("rev-parse", "HEAD")
        if not revision:
            return None
        return revision + "-dirty" if git("status", "--porcelain", "--untracked-files=no") else revision
    except (OSError, subprocess.SubprocessError):
        return None


def package_versions() -> dict[str, str]:
    """The versions of the packages a result's numbers depend on (the tokenizer trainer and the trainer's
    helpers included: a model trained here depends on them too)."""
    out = {}
    for name in ("jaxworld", "jax", "jaxlib", "numpy", "torch", "transformers", "tokenizers", "peft", "accelerate",
                 "safetensors", "openai", "gymnasium"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


def machine() -> dict[str, str | int]:
    """The CPU a result was made on: training is deterministic on one machine, and the same code and
    packages on another CPU (other vector units, other float kernels) trained a different model."""
    out: dict[str, str | int] = {"arch": platform.machine(), "cpus": os.cpu_count() or 0}
    try:
        with open("/proc/cpuinfo") as f:
            info = f.read()
    except OSError:
        return out
    for line in info.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "model name":
            out["cpu"] = value.strip()
        elif key.strip() == "flags":
            out["vector"] = " ".join(f for f in value.split() if f in ("avx2", "avx512f", "avx512_bf16", "amx_tile"))
        if "cpu" in out and "vector" in out:
            break
    return out


def describe_machine(m: dict) -> str:
    """One line naming a machine as `machine()` records it: the line a committed table carries so that a
    check can tell the table made on this kind of CPU from those made on others."""
    vector = m.get("vector") or "no wide vectors"
    return f"{m.get('cpu', 'unknown CPU')} ({m.get('arch', '?')}; {vector}), {m.get('cpus', '?')} CPUs"


def write_results(cfg: dict, digest: str, team: list[str], world_version: int, ids: list[str],
                  records: dict[str, EpisodeRecord]) -> dict:
    """results.json and results.md of the episodes `ids` found in `records`; returns the results with the
    Markdown table under "table".

    Only scored episodes enter the summary: an episode that ended for a reason outside the agents' play
    (a backend error) or has no record yet is listed under "unscored" and counted in "asked" only, so a run
    whose server was down reports "scored 0 of N", never a score of 0."""
    rows = [records[e] for e in ids if e in records]
    scored = [r for r in rows if r.scored]
    unscored = [e for e in ids if e not in records or not records[e].scored]
    present = [r.episode_id for r in scored]
    keys = [k for k, _, _ in HARNESS_COLUMNS]
    metrics = {k: np.array([r.metrics.get(k, 0) for r in scored], float) for k in keys}
    summary = report.summarize(present, metrics, HARNESS_COLUMNS) if present else {}
    label = "+".join(team)
    results = {
        "config": cfg, "config_hash": digest, "git_revision": git_revision(),
        "packages": package_versions(), "machine": machine(), "world_version": world_version,
        "asked": len(ids), "scored": len(scored), "unscored": unscored,
        "statuses": {s: sum(r.status == s for r in rows) for s in STATUSES},
        "summary": summary,
        "episodes": [{"episode_id": r.episode_id, "status": r.status, "scored": r.scored,
                      **r.metrics} for r in rows],
    }
    out = cfg["output"]
    write_json_atomic(os.path.join(out, "results.json"), results)
    table = report.markdown_table({label: summary}, HARNESS_COLUMNS) if summary else "(no scored episodes)"
    table += "\n\n" + scored_line(results)
    write_text_atomic(os.path.join(out, "results.md"),
                      f"# {cfg['name']}\n\n{table}\n\nStatuses: {results['statuses']}\n")
    results["table"] = table
    return results


def scored_line(results: dict) -> str:
    """"scored 22 of 24 episodes (2 unscored: 1 backend_error, 1 not run)"."""
    n, asked = results["scored"], results["asked"]
    line = f"scored {n} of {asked} episodes"
    if n < asked:
        errors = results["statuses"].get("backend_error", 0)
        missing = asked - n - errors
        why = [f"{errors} backend_error"] * bool(errors) + [f"{missing} not run"] * bool(missing)
        line += f" ({asked - n} unscored: {', '.join(why)}; run the same command again to finish them)"
    return line
