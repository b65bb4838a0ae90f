"""The stages of the law pipeline. Each reads artifacts, writes one, and is skipped when its inputs and
settings are unchanged (a `.meta.json` beside the artifact holds their hash)."""

from __future__ import annotations

import hashlib
import json
import os
import random
import sys
import time
import warnings
from typing import Callable

from agents.planners import LLMPlanner
from jaxworld.files import write_text_atomic
from jaxworld.trace import DecisionRecord
from llawco.analysts import history_for
from llawco.inference import LLawCoPlanner
from llawco.laws import Law, LawWarning, cited_law, load_laws, save_laws
from llawco.traces import load_records, split


# Files in a harness output folder that describe a run (git revision, package versions, table) rather than
# its episodes: rewritten by every resumed run, so they must not invalidate the stages that read the traces.
_RUN_METADATA = frozenset({"results.json", "results.md"})


def _file_hash(path: str) -> str:
    h = hashlib.sha256()
    if os.path.isdir(path):
        for name in sorted(os.listdir(path)):
            if name in _RUN_METADATA:
                continue
            h.update(name.encode())
            h.update(_file_hash(os.path.join(path, name)).encode())
        return h.hexdigest()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def without_defaults(settings: dict, defaults: dict) -> dict:
    """`settings` less the keys of `defaults` that hold their default: options added after a result, left
    at their defaults, stay out of its cache keys and config hashes."""
    return {k: v for k, v in settings.items() if not (k in defaults and v == defaults[k])}


def stage_key(inputs: list[str], settings: dict) -> str:
    """Hash of a stage's input files and settings."""
    return hashlib.sha256(json.dumps({"inputs": [_file_hash(p) for p in inputs], "settings": settings},
                                     sort_keys=True, default=str).encode()).hexdigest()


def cached_stage(out: str, inputs: list[str], settings: dict, build: Callable[[], None]) -> bool:
    """Run `build` unless `out` exists with the same inputs and settings. Returns True when it ran.
    Prints the stage's time (or that it was skipped) on stderr, as `[reasons.jsonl: 1.2 s]`."""
    key = stage_key(inputs, settings)
    meta = out.rstrip("/") + ".meta.json"
    name = os.path.basename(out.rstrip("/"))
    if os.path.exists(out) and os.path.exists(meta):
        with open(meta) as f:
            if json.load(f).get("key") == key:
                print(f"[{name}: skipped, inputs and settings unchanged]", file=sys.stderr)
                return False
    t0 = time.perf_counter()
    build()
    write_text_atomic(meta, json.dumps({"key": key, "settings": settings}, default=str))
    print(f"[{name}: {time.perf_counter() - t0:.1f} s]", file=sys.stderr)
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


def fit(analyst, records, tau: float) -> None:
    """Let an analyst that learns from the whole collection (the rules analyst's pattern medians) see it."""
    if hasattr(analyst, "fit"):
        analyst.fit(records, tau)


def analyze(traces: str, out: str, analyst, tau: float, mixed: bool = False) -> dict:
    """Stage 1: a failure reason for each failed episode (rho < tau); with `mixed`, also a lesson from each
    successful one (the Mixed Laws variant). An episode in which the analyst finds no cause gets none (its
    row has `reason: null`). Returns {rows, no_reason}."""
    records = load_records(traces)
    fit(analyst, records, tau)
    failed, good = split(records, tau)
    rows = [{"episode_id": r.episode_id, "rho": r.metrics["transport_rate"], "failed": True,
             "reason": analyst.failure_reason(r)} for r in failed]
    if mixed:
        rows += [{"episode_id": r.episode_id, "rho": r.metrics["transport_rate"], "failed": False,
                  "reason": analyst.success_lesson(r)} for r in good]
    _write_jsonl(out, rows)
    return {"rows": len(rows), "no_reason": sum(r["reason"] is None for r in rows)}


def summarize(reasons_path: str, out: str, analyst, k: int, seed: int | None = None,
              sample: float = 0.8, traces: str | None = None, tau: float = 1.0) -> list[Law]:
    """Stage 2: at most k laws from all failure reasons, saved as an editable law file.

    `seed`: a law-induction seed. The analyst then sees a random share `sample` of the reasons (drawn with
    that seed, in their original order), so that seeds give law sets whose stability can be compared.
    `traces`: the collection, for an analyst that ranks laws against it (the rules analyst's lift).
    """
    if traces is not None:
        fit(analyst, load_records(traces), tau)
    reasons = [(r["episode_id"], r["reason"]) for r in read_jsonl(reasons_path) if r["reason"] is not None]
    if seed is not None and reasons:
        keep = sorted(random.Random(seed).sample(range(len(reasons)), max(1, round(sample * len(reasons)))))
        reasons = [reasons[i] for i in keep]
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


def select(traces: str, laws_path: str, out: str, analyst, tau: float, use_filter: bool = True,
           use_laws: bool = True) -> int:
    """Stage 3: keep successful episodes that follow the laws (all episodes when `use_filter` is False;
    every successful one when `use_laws` is False, the w/o Laws variant)."""
    laws = load_laws(laws_path) if use_laws else []
    records = load_records(traces)
    if use_filter and use_laws:
        fit(analyst, records, tau)
    _, good = split(records, tau)
    rows = []
    for r in (good if use_filter else records):
        if not use_filter:
            aligned, why = True, "not filtered"
        elif not use_laws:
            aligned, why = True, "successful (laws not used)"
        else:
            aligned, why = analyst.aligned(r, laws)
        rows.append({"episode_id": r.episode_id, "aligned": aligned, "reason": why})
    _write_jsonl(out, rows)
    return sum(r["aligned"] for r in rows)


def reflect(traces: str, laws_path: str, retained_path: str, out: str, analyst, prompt_dir: str | None = None,
            agents: tuple[int, ...] | None = None, answers: str = "letters", with_laws: bool = True) -> dict:
    """Stage 4: for every step of every retained episode, a thought citing exactly one law by its exact name.

    A thought that cites none or an unknown law is asked for once more, then dropped and counted.
    Each row is an SFT example in the law planner's own prompt: system, user (laws + observation),
    assistant (`Thought: ...` then `Action: ` and the option's letter or text, as `answers` says).
    `with_laws=False` writes the w/o Laws data instead: the ReAct prompt, the action alone.
    """
    laws = load_laws(laws_path) if with_laws else []
    keep = {r["episode_id"] for r in read_jsonl(retained_path) if r["aligned"]}
    planner = (LLawCoPlanner(law_set=laws, answers=answers, prompt_dir=prompt_dir) if with_laws
               else LLMPlanner(answers=answers, prompt_dir=prompt_dir))
    system = planner.system()
    rows, dropped, regenerated, unlisted = [], 0, 0, 0
    for rec in load_records(traces):
        if rec.episode_id not in keep:
            continue
        for d in rec.decisions:
            a = d.agent
            if agents is not None and a not in agents:
                continue
            if not d.prompt:
                continue  # no observation recorded for this step (e.g. a JAX seat without prompts)
            action = d.choice.text
            answer = answer_of(d, answers)
            if answer is None:
                unlisted += 1  # the action taken is not on the menu shown (e.g. a wait): nothing to imitate
                continue
            if not with_laws:
                rows.append({"episode_id": rec.episode_id, "agent": a, "index": d.index, "law": None,
                             "messages": [{"role": "system", "content": system},
                                          {"role": "user", "content": planner.user_prompt(d.prompt, a)},
                                          {"role": "assistant", "content": answer}]})
                continue
            history = history_for(rec, a, d.index)
            thought, law = None, None
            for attempt in range(2):
                thought = analyst.reflect(history, d.prompt, action, laws, attempt, thought=d.thought)
                law = cited_law(thought, laws)
                if law is not None:
                    break
                regenerated += attempt == 0
            if law is None:
                dropped += 1
                continue
            rows.append({"episode_id": rec.episode_id, "agent": a, "index": d.index, "law": law.name,
                         "observation": d.prompt, "messages": [{"role": "system", "content": system},
                                      {"role": "user", "content": planner.user_prompt(d.prompt, a)},
                                      {"role": "assistant", "content": f"Thought: {thought}\nAction: {answer}"}]})
    if not rows:
        raise ValueError(f"reflect: no SFT examples from {len(keep)} retained episodes of {traces} (none was "
                         f"aligned with the laws, or none had prompts): lower tau, raise the rules analyst's "
                         f"max_breaks, or set filter: false")
    _write_jsonl(out, rows)
    return {"examples": len(rows), "dropped": dropped, "regenerated": regenerated, "unlisted": unlisted}


def answer_of(d: DecisionRecord, answers: str = "letters") -> str | None:
    """How a traced decision's choice is answered on the menu it was shown: its letter or its option
    text; a message written out (`send a message: ...`, which the parser reads as such); None when the
    menu does not list it (a fallback, a JAX seat's wait)."""
    if d.choice.letter is None:
        return d.choice.text if d.command.skill == "send_message" else None
    return d.choice.letter if answers == "letters" else d.choice.text
