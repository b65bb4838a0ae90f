"""The stages of the law pipeline. Each reads artifacts, writes one, and is skipped when its inputs and
settings are unchanged (a `.meta.json` beside the artifact holds their hash)."""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from typing import Callable

from agents.planners import load_template
from llawco.analysts import history_for
from llawco.laws import Law, LawWarning, cited_law, laws_text, load_laws, save_laws
from llawco.traces import command_text, load_records, split


def _file_hash(path: str) -> str:
    h = hashlib.sha256()
    if os.path.isdir(path):
        for name in sorted(os.listdir(path)):
            h.update(name.encode())
            h.update(_file_hash(os.path.join(path, name)).encode())
        return h.hexdigest()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def cached_stage(out: str, inputs: list[str], settings: dict, build: Callable[[], None]) -> bool:
    """Run `build` unless `out` exists with the same inputs and settings. Returns True when it ran."""
    key = hashlib.sha256(json.dumps({"inputs": [_file_hash(p) for p in inputs], "settings": settings},
                                    sort_keys=True, default=str).encode()).hexdigest()
    meta = out.rstrip("/") + ".meta.json"
    if os.path.exists(out) and os.path.exists(meta):
        with open(meta) as f:
            if json.load(f).get("key") == key:
                return False
    build()
    with open(meta, "w") as f:
        json.dump({"key": key, "settings": settings}, f, default=str)
    return True


def _write_jsonl(path: str, rows: list[dict]) -> None:
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        for r in rows:
            f.write(json.dumps(r) + "\n")
    os.replace(tmp, path)  # an interrupted stage leaves no half-written artifact


def read_jsonl(path: str) -> list[dict]:
    with open(path, encoding="utf-8") as f:
        return [json.loads(line) for line in f if line.strip()]


def analyze(traces: str, out: str, analyst, tau: float) -> int:
    """Stage 1: a failure reason for each failed episode (rho < tau). Returns how many."""
    failed, _ = split(load_records(traces), tau)
    rows = [{"episode_id": r["episode_id"], "rho": r["metrics"]["transport_rate"],
             "reason": analyst.failure_reason(r)} for r in failed]
    _write_jsonl(out, rows)
    return len(rows)


def summarize(reasons_path: str, out: str, analyst, k: int) -> list[Law]:
    """Stage 2: at most k laws from all failure reasons, saved as an editable law file."""
    reasons = [(r["episode_id"], r["reason"]) for r in read_jsonl(reasons_path)]
    if not reasons:
        raise ValueError(f"{reasons_path}: no failed episodes, so no failure reasons to learn laws from "
                         f"(lower tau or collect more episodes)")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", LawWarning)
        laws = analyst.summarize(reasons, k)
    for w in caught:
        print(f"warning: {w.message}")
    save_laws(out, laws)
    return laws


def select(traces: str, laws_path: str, out: str, analyst, tau: float, use_filter: bool = True) -> int:
    """Stage 3: keep successful episodes that follow the laws (all episodes when `use_filter` is False)."""
    laws = load_laws(laws_path)
    records = load_records(traces)
    _, good = split(records, tau)
    rows = []
    for r in (good if use_filter else records):
        aligned, why = analyst.aligned(r, laws) if use_filter else (True, "not filtered")
        rows.append({"episode_id": r["episode_id"], "aligned": aligned, "reason": why})
    _write_jsonl(out, rows)
    return sum(r["aligned"] for r in rows)


def reflect(traces: str, laws_path: str, retained_path: str, out: str, analyst, system_prompt: str,
            inference_template: str = "llawco_inference", prompt_dir: str | None = None,
            agents: tuple[int, ...] | None = None) -> dict:
    """Stage 4: for every step of every retained episode, a thought citing exactly one law by its exact name.

    A thought that cites none or an unknown law is asked for once more, then dropped and counted.
    Each row is an SFT example: system, user (observation + laws), assistant (thought + action).
    """
    laws = load_laws(laws_path)
    keep = {r["episode_id"] for r in read_jsonl(retained_path) if r["aligned"]}
    template = load_template(inference_template, prompt_dir)
    rows, dropped, regenerated = [], 0, 0
    for rec in load_records(traces):
        if rec["episode_id"] not in keep:
            continue
        seen: dict[int, int] = {}
        for d in rec["decisions"]:
            a = d["agent"]
            seen[a] = seen.get(a, 0) + 1
            if agents is not None and a not in agents:
                continue
            if not d.get("prompt"):
                continue  # no observation recorded for this step (e.g. a JAX seat without prompts)
            action = command_text(rec["episode_id"], d["command"])
            history = history_for(rec, a, seen[a] - 1)
            thought, law = None, None
            for attempt in range(2):
                thought = analyst.reflect(history, d["prompt"], action, laws, attempt)
                law = cited_law(thought, laws)
                if law is not None:
                    break
                regenerated += attempt == 0
            if law is None:
                dropped += 1
                continue
            letter = _letter_of(d["prompt"], action)
            user = template.safe_substitute(laws=laws_text(laws), observation=d["prompt"])
            rows.append({"episode_id": rec["episode_id"], "agent": a, "index": d.get("index"), "law": law.name,
                         "messages": [{"role": "system", "content": system_prompt},
                                      {"role": "user", "content": user},
                                      {"role": "assistant", "content": f"Thought: {thought}\nAction: {letter}"}]})
    _write_jsonl(out, rows)
    return {"examples": len(rows), "dropped": dropped, "regenerated": regenerated}


def _letter_of(prompt: str, action: str) -> str:
    """The menu letter of `action` in a rendered prompt (the action text itself if it is not listed)."""
    action = action.strip()
    for line in prompt.splitlines():
        letter, _, text = line.partition(". ")
        if not (letter.isalpha() and letter.isupper() and len(letter) <= 2):
            continue
        text = text.strip()
        if text == action or text.startswith(action + " <"):  # `explore current room <Kitchen> (2000)`
            return letter
    return action  # e.g. a written-out message: the parser reads it as such
