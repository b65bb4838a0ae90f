"""The evaluation harness and trace collector: many episodes in lock-step decision rounds.

Each round: one device-to-host transfer, menus and texts of the deciding agents only, every pending
request of the batch sent to its backend together, answers parsed (re-asked once, then a stated default),
one jitted step of the whole batch. Finished episodes are written out at once (one JSON line each, in
sharded files) and their slots refilled with the next episodes.

Running the same command again finishes only the missing episodes (those without a final record, and
those that ended in a backend error); the results equal an uninterrupted run's, since every answer
depends only on (seed, episode, agent, decision) and the world is batch invariant.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import glob
import hashlib
import json
import logging
import os
import subprocess
import time
import zlib
from importlib import metadata
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from agents import rollout
from agents.llm.base import BackendError, Sampling
from agents.planners import JAX_PLANNERS, Decision, clean_message, make_planner, split_thought
from jaxworld import dynamics, episodes, report
from jaxworld import types as T
from jaxworld.text import parse as P
from jaxworld.text.host import HostBatch, no_gc_pauses
from jaxworld.text.menu import Command, build_menu, build_menu_with_lines, command_arrays
from jaxworld.text.pool import RenderPool
from jaxworld.text.render import render, render_body, with_lines

log = logging.getLogger(__name__)

TRACE_SCHEMA = 1
REFILL_CHUNK = 64  # new episodes reset at once when finished ones leave their slots
STATUSES = ("completed", "frame_limit", "aborted", "backend_error")
DEFAULT_ACTIONS = {"explore": Command(T.Skill.EXPLORE), "wait": Command(T.Skill.WAIT),
                   "transport": Command(T.Skill.TRANSPORT)}
HARNESS_COLUMNS = report.COLUMNS + (
    ("tokens", "Tokens", 0),
    ("parse_failures", "Parse fail", 2),
    ("llm_calls", "LLM calls", 1),
)


def _seed(*parts) -> int:
    return zlib.crc32("/".join(str(p) for p in parts).encode()) & 0x7FFFFFFF


@dataclasses.dataclass
class Seat:
    """One agent of the team: a JAX planner, or an LLM planner on a backend."""

    planner: str
    backend: str | None = None
    options: dict = dataclasses.field(default_factory=dict)


class Harness:
    def __init__(self, config: dict, backends: dict[str, Any] | None = None, lanes: int | None = None,
                 render_pool: RenderPool | None = None):
        """`config`: see configs/eval/*.yaml. `backends`: ready backend objects by name (else built from
        config['backends']). `lanes`: how many lanes the batch steps in (default 1; more overlap a lane's
        step with the others' decisions, which pays only with a free core; results do not depend on it).
        `render_pool`: a jaxworld.text.pool.RenderPool whose worker writes part of each round's prompts
        (the same prompts; the caller closes it)."""
        from agents.config import build_backends, validate_eval_config

        self.config = validate_eval_config(config)
        cfg = self.config
        self.params = dynamics_params(cfg)
        self.config_hash = config_hash(cfg)
        # Copies: planners take their options apart, the config must stay as written (it is hashed, saved).
        self.seats = [Seat(s["planner"], s.get("backend"), dict(s.get("options") or {})) for s in cfg["agents"]]
        seat_names = tuple(s.planner for s in self.seats)
        self.params = rollout.with_oracle_seats(self.params, seat_names)
        self.style = cfg["style"]
        self.sampling = Sampling(**cfg["sampling"])
        self.backends = backends if backends is not None else build_backends(cfg.get("backends", {}))
        for s in self.seats:
            if s.planner not in JAX_PLANNERS and s.backend not in self.backends:
                raise ValueError(f"agents: seat {s.planner!r} names backend {s.backend!r}; "
                                 f"defined backends: {sorted(self.backends)}")
        self.planners = {
            i: make_planner(s.planner, sampling=self._seat_sampling(s), prompt_dir=cfg.get("prompt_dir"),
                            **s.options)
            for i, s in enumerate(self.seats) if s.planner not in JAX_PLANNERS
        }
        self.jax_seats = [i for i, s in enumerate(self.seats) if s.planner in JAX_PLANNERS]
        self.out = cfg["output"]
        A = self.params.num_agents
        names = tuple(self.seats[i % len(self.seats)].planner if self.seats[i % len(self.seats)].planner in JAX_PLANNERS
                      else "heuristic" for i in range(A))
        self.lanes = lanes
        self.render_pool = render_pool
        (self._reset, self._step, self._jax_actions, self._outcomes, self._batch_metrics,
         self._refill) = _compiled(self.params, names, cfg["round_frames"])

    def _seat_sampling(self, seat: Seat) -> Sampling:
        over = seat.options.pop("sampling", None) if seat.options else None
        return Sampling(**{**self.config["sampling"], **(over or {})})

    def seat_of(self, agent: int) -> int:
        return agent % len(self.seats)

    # -- files
    def _records(self) -> dict[str, dict]:
        """Final records already written (the last one per episode wins)."""
        done = {}
        for path in sorted(glob.glob(os.path.join(self.out, "traces-*.jsonl"))):
            with open(path, encoding="utf-8") as f:
                for line in f:
                    line = line.strip()
                    if not line:
                        continue
                    try:
                        rec = json.loads(line)
                    except json.JSONDecodeError:
                        continue  # a line cut by an interruption: that episode runs again
                    if rec.get("config_hash") != self.config_hash:
                        raise ValueError(
                            f"{path} holds episodes of another configuration (hash {rec.get('config_hash')} != "
                            f"{self.config_hash}); use a new output folder"
                        )
                    done[rec["episode_id"]] = rec
        return done

    def _open_shard(self):
        os.makedirs(self.out, exist_ok=True)
        n = len(glob.glob(os.path.join(self.out, "traces-*.jsonl")))
        return open(os.path.join(self.out, f"traces-{n:05d}.jsonl"), "a", encoding="utf-8")

    # -- the loop
    def run(self, progress: bool = True) -> dict:
        cfg = self.config
        ids = episodes.split_ids(cfg["split"], cfg["episodes"], cfg["start"])
        records = self._records()
        todo = [e for e in ids if e not in records or records[e]["status"] == "backend_error"]
        if todo:
            with self._open_shard() as shard:
                self._run_episodes(todo, shard, progress)
            records = self._records()
        return self.write_results(ids, records)

    def _run_episodes(self, todo: list[str], shard, progress: bool) -> None:
        for _ in self._rounds(todo, shard, progress):
            pass

    def _rounds(self, todo: list[str], shard, progress: bool = False):
        """The decision loop, as a generator: yields the decisions of each lane round (so that a
        benchmark can run a few rounds of the real loop).

        The batch is split in `self.lanes` lanes of episodes that step separately. JAX dispatches a step
        asynchronously, so one lane's step runs while the host renders and parses the other's decisions.
        Every episode sees the same decisions and steps as in one batch (the world is batch invariant);
        only the order in which finished episodes are written changes.
        """
        from tqdm import tqdm

        B = self.config["batch_size"]
        n = max(1, min(self.lanes or 1, B))
        size = -(-B // n)  # equal lanes: one compiled step (the last lane may have idle rows)
        queue = collections.deque(todo)
        self._lanes = lanes = []  # (kept for benchmarks and tests)
        for _ in range(n):
            slots = [queue.popleft() for _ in range(min(size, len(queue)))]
            if not slots:
                break
            live = np.arange(size) < len(slots)
            slots += [slots[-1]] * (size - len(slots))  # padding rows stay idle
            lanes.append(_Lane(self._reset(episodes.specs(slots)), slots, [self._new_trace(e) for e in slots], live))
        bar = tqdm(total=len(todo), desc="episodes", disable=not progress, unit="ep", mininterval=2.0)
        stats = {"t0": time.perf_counter(), "decisions": 0, "tokens": 0}
        try:
            while any(lane.live.any() for lane in lanes):
                for lane in lanes:
                    if lane.live.any():
                        # The whole lane round runs with the cyclic collector paused (it builds ~10^5
                        # small objects); its temporaries are gone before the collector runs again.
                        with no_gc_pauses():
                            decided = self._lane_round(lane, queue, shard, bar, stats)
                        yield decided
                elapsed = time.perf_counter() - stats["t0"]
                bar.set_postfix(decisions_s=f"{stats['decisions'] / elapsed:.0f}",
                                tokens_s=f"{stats['tokens'] / elapsed:.0f}")
        finally:
            bar.close()
            self._lanes = []  # the traces must not outlive the loop (the collector would walk them)

    def _lane_round(self, lane: "_Lane", queue, shard, bar, stats: dict) -> int:
        """Close the lane's last step (write finished episodes, refill their slots), then decide and
        dispatch the next step without waiting for it. Returns how many agents decided."""
        live, traces = lane.live, lane.traces
        if lane.stepped:
            self._close_step(lane, shard, bar)
        # Refill free slots with the next episodes.
        free = [int(e) for e in np.flatnonzero(~live)]
        if queue and free:
            take = free[: len(queue)]
            new_ids = [queue.popleft() for _ in take]
            # The new episodes are reset in chunks of one fixed size (the last one padded with repeats) and
            # scattered into their rows (padding rows point past the lane and are dropped): fixed shapes, so
            # one compiled reset and refill serve every round (slicing `len(take)` rows compiled anew for
            # every new count), and a round resets only as many episodes as it starts, in chunks (a full
            # lane of 1024 takes ~0.16 s, a round's whole step ~0.03 s).
            size = min(lane.size, REFILL_CHUNK)
            for lo in range(0, len(take), size):
                rows, ids = take[lo:lo + size], new_ids[lo:lo + size]
                pad = size - len(rows)
                fresh = self._reset(episodes.specs(ids + [ids[-1]] * pad))
                lane.state = self._refill(lane.state, fresh, np.asarray(rows + [lane.size] * pad, np.int32))
            for e, eid in zip(take, new_ids):
                lane.slots[e], traces[e], live[e] = eid, self._new_trace(eid), True
        if not live.any():
            return 0
        state = lane.state
        host = HostBatch(state, self.params)
        deciding = host.needs_decision() & live[:, None]
        jax_act = jax.device_get(self._jax_actions(state)) if self.jax_seats else None
        commands: dict[tuple[int, int], Command] = {}
        truth = _Truth(host)
        if jax_act is not None:
            self._record_jax(host, deciding, jax_act, traces, truth)
        try:
            n_tok = self._decide(host, deciding, traces, commands, truth)
        except BackendError as err:
            # The whole round failed after the backend's retries: these episodes end as backend errors.
            rows = np.flatnonzero(deciding.any(1))
            m = self._metrics(state, rows)
            for e in rows:
                traces[e]["error"] = str(err)[:500]
                self._finish(e, m[e], traces, shard, "backend_error")
                live[e] = False
            n_tok = 0
        decided = int(deciding.sum())
        stats["tokens"] += n_tok
        stats["decisions"] += decided
        action = self._batch_action(commands, jax_act, deciding)
        lane.state, lane.stepped = self._step(state, action), True
        return decided

    def _close_step(self, lane: "_Lane", shard, bar) -> None:
        """Write the episodes that the lane's last step finished (waits for that step)."""
        live, state = lane.live, lane.state
        done, invalid, delivered = jax.device_get(self._outcomes(state))
        lane.stepped = False
        rows = np.flatnonzero(live & (done | (invalid > self.config["max_invalid"])))
        if not len(rows):
            return
        m = self._metrics(state, rows)
        for e in rows:
            status = ("aborted" if invalid[e] > self.config["max_invalid"] and not done[e] else
                      "completed" if delivered[e] >= T.NUM_TARGETS else "frame_limit")
            self._finish(e, m[e], lane.traces, shard, status)
            live[e] = False
            bar.update(1)

    def _metrics(self, state, rows) -> dict[int, dict]:
        """dynamics.metrics of the given rows of a batched state, as Python scalars (one transfer)."""
        got = jax.device_get(self._batch_metrics(state))
        return {int(e): {k: v[e].item() for k, v in got.items()} for e in rows}

    def _new_trace(self, eid: str) -> dict:
        A = self.params.num_agents
        # "last": each agent's latest decision record (its outcome is filled in when the next one comes).
        return {"episode_id": eid, "decisions": [], "count": [0] * A, "last": [None] * A, "llm_calls": 0,
                "tokens": 0, "parse_failures": 0}

    def _lose_render_pool(self, error: RuntimeError) -> int:
        """A failed render worker costs no episode: the run goes on writing every prompt here (the same
        texts). Returns the new split (0)."""
        log.warning("the render worker failed; writing all prompts in this process from now on: %s", error)
        self.render_pool = None
        return 0

    def _prompts(self, host: HostBatch, pairs: list[tuple[int, int]], traces: list[dict], truth: "_Truth",
                 pool: RenderPool | None, split: int) -> dict:
        """Each deciding pair's menu, prompt body and first Decision (the worker's bodies for pairs[:split])."""
        with no_gc_pauses():
            host.prefetch({e for e, _ in pairs})
            ctx = {}
            for e, a in pairs:  # menus first, then texts (as text.round.render_round; 1.03-1.17x side by side)
                ep = host.episode(e)
                planner = self.planners[self.seat_of(a)]
                staged = planner.has_message_stage(traces[e]["count"][a])
                # Without a message stage the final menu is known now: render once.
                menu, lines = build_menu_with_lines(ep, a, allow_message=not staged and planner.talks)
                ctx[e, a] = {"ep": ep, "planner": planner, "menu": menu, "lines": lines, "staged": staged}
            bodies = [render_body(host.episode(e), a, self.params, self.style) for e, a in pairs[split:]]
            if split:
                try:
                    bodies[:0] = pool.collect()
                except RuntimeError as err:  # the same bodies, written here
                    self._lose_render_pool(err)
                    bodies[:0] = [render_body(host.episode(e), a, self.params, self.style) for e, a in pairs[:split]]
            for ((e, a), c), body in zip(ctx.items(), bodies):
                tr = traces[e]
                index = tr["count"][a]
                c["body"] = body  # what the prompt says before its menu: the same after a message stage
                c["decision"] = Decision(tr["episode_id"], a, index, with_lines(body, c["lines"]),
                                         _seed(self.config["seed"], tr["episode_id"], a, index))
                self._close_previous(tr, truth, e, a)
        return ctx

    def _decide(self, host: HostBatch, deciding: np.ndarray, traces: list[dict],
                commands: dict[tuple[int, int], Command], truth: "_Truth") -> int:
        """Fill `commands` for the deciding LLM seats of every episode; returns tokens used."""
        pairs = [(int(e), int(a)) for e, a in zip(*deciding.nonzero()) if self.seat_of(int(a)) in self.planners]
        if not pairs:
            return 0
        tokens = 0
        pool = self.render_pool
        split = pool.split(len(pairs)) if pool is not None else 0
        if split:  # the worker writes these bodies while this process builds the menus (as text.round.render_round)
            try:
                pool.submit(host.arrays, self.params, pairs[:split], self.style)
            except RuntimeError as err:
                split = self._lose_render_pool(err)
        try:
            ctx = self._prompts(host, pairs, traces, truth, pool, split)
        except BaseException:
            if split:
                pool.discard()  # a failed round leaves nothing in flight: the pool serves the next one
            raise
        # Stage 1: messages (CoELA, RoCo's opening dialogue).
        stage1 = [(k, c["planner"].message_request(c["decision"])) for k, c in ctx.items()]
        stage1 = [(k, r) for k, r in stage1 if r is not None]
        tokens += self._ask(stage1, ctx, "message")
        # Stage 2: the action, for everyone whose message is not the action itself.
        stage2 = []
        for (e, a), c in ctx.items():
            planner, d = c["planner"], c["decision"]
            if planner.message_is_action(d):
                text = clean_message(c.get("message_raw", ""))
                c["command"] = Command(T.Skill.SEND_MESSAGE, text=text) if text else DEFAULT_ACTIONS["wait"]
                c["status"], c["answer"] = ("ok" if text else "empty_message"), c.get("message_raw", "")
                continue
            if c["staged"]:
                msg = clean_message(c.get("message_raw", ""))
                allow = planner.menu_has_message(d) or bool(msg)
                menu, lines = build_menu_with_lines(c["ep"], a, allow_message=allow, message=msg or None)
                c["menu"] = menu
                c["decision"] = d = dataclasses.replace(d, observation=with_lines(c["body"], lines))
            stage2.append(((e, a), planner.action_request(d, c["menu"])))
        tokens += self._ask(stage2, ctx, "action")
        # Parse, re-ask the failures once, then fall back.
        for attempt in range(self.config["reask"] + 1):
            retry = []
            for k, r in stage2:
                c = ctx[k]
                if "command" in c:
                    continue
                thought, action_text = split_thought(c["answer"])
                result = P.parse(c["menu"], action_text)
                c["thought"], c["status"] = thought, result.status.value
                if result.ok:
                    c["command"] = result.command
                elif attempt < self.config["reask"]:
                    retry.append((k, dataclasses.replace(r, seed=(r.seed or 0) + 7919 * (attempt + 1))))
                    c.setdefault("reasks", 0)
                    c["reasks"] += 1
                else:
                    c["command"] = DEFAULT_ACTIONS[self.config["default_action"]]
                    c["fallback"] = True
            if not retry:
                break
            tokens += self._ask(retry, ctx, "action")
            stage2 = retry
        frames = truth.frame
        trace_prompts = self.config["trace_prompts"]
        for (e, a), c in ctx.items():
            tr = traces[e]
            cmd = c["command"]
            commands[e, a] = cmd
            tr["parse_failures"] += int(c.get("fallback", False)) + c.get("reasks", 0)
            tr["tokens"] += c.get("tokens", 0)
            tr["llm_calls"] += 1 + (c.get("message_raw") is not None) + c.get("reasks", 0)
            rec = {
                "agent": a, "frame": frames[e], "index": c["decision"].index,
                "planner": self.seats[self.seat_of(a)].planner,
                "prompt": c["decision"].observation if trace_prompts else None,
                "message_raw": c.get("message_raw"), "raw": c.get("answer"), "thought": c.get("thought", ""),
                "command": {"skill": _SKILL_NAMES[cmd.skill], "arg0": cmd.arg0, "arg1": cmd.arg1,
                            "text": cmd.text},
                "parse_status": c.get("status"), "reasks": c.get("reasks", 0), "fallback": c.get("fallback", False),
                # Ground truth at the decision, for analysts that may read what the simulator knows.
                "truth": truth(e, a),
            }
            tr["decisions"].append(rec)
            tr["last"][a] = rec
            tr["count"][a] += 1
        return tokens

    def _record_jax(self, host: HostBatch, deciding: np.ndarray, jax_act, traces: list[dict],
                    truth: "_Truth") -> None:
        """Trace the decisions of JAX seats too, so that both agents' action histories are complete."""
        for e, a in zip(*deciding.nonzero()):
            e, a = int(e), int(a)
            if self.seat_of(a) not in self.jax_seats:
                continue
            tr = traces[e]
            self._close_previous(tr, truth, e, a)
            skill = int(jax_act.skill[e, a])
            prompt = None
            if self.config["trace_jax_prompts"]:  # observations for behaviour cloning and the law pipeline
                ep = host.episode(e)
                prompt = render(ep, a, self.params, build_menu(ep, a, allow_message=False), self.style)
            tr["decisions"].append(rec := {
                "agent": a, "frame": truth.frame[e], "index": tr["count"][a],
                "planner": self.seats[self.seat_of(a)].planner, "prompt": prompt,
                "command": {"skill": T.Skill(skill).name.lower() if 0 <= skill < T.NUM_SKILLS else "invalid",
                            "arg0": int(jax_act.arg0[e, a]), "arg1": int(jax_act.arg1[e, a]), "text": ""},
                "truth": truth(e, a),
            })
            tr["last"][a] = rec
            tr["count"][a] += 1

    @staticmethod
    def _close_previous(tr: dict, truth: "_Truth", e: int, a: int) -> None:
        """Record the outcome of agent a's previous skill (it just ended) on its last decision."""
        rec = tr["last"][a]
        if rec is not None:
            rec["result"] = _OUTCOME_NAMES[truth.outcome[e][a]]

    def _ask(self, items, ctx, stage: str) -> int:
        """Send requests grouped by backend; store answers in ctx. Returns tokens used."""
        by_backend: dict[str, list] = {}
        for k, r in items:
            seat = self.seats[self.seat_of(k[1])]
            by_backend.setdefault(seat.backend, []).append((k, r))
        tokens = 0
        for name, group in by_backend.items():
            responses = self.backends[name].generate([r for _, r in group])
            for (k, _), resp in zip(group, responses):
                ctx[k]["message_raw" if stage == "message" else "answer"] = resp.text
                ctx[k]["tokens"] = ctx[k].get("tokens", 0) + resp.prompt_tokens + resp.completion_tokens
                tokens += resp.prompt_tokens + resp.completion_tokens
        return tokens

    def _batch_action(self, commands, jax_act, deciding) -> T.Action:
        action = command_arrays(commands, deciding.shape, self.params)
        if jax_act is not None:
            for a in range(deciding.shape[1]):
                if self.seat_of(a) in self.jax_seats:
                    for mine, theirs in zip(action[:3], jax_act[:3]):
                        mine[:, a] = theirs[:, a]
        return action

    def _finish(self, e: int, m: dict, traces, shard, status: str) -> None:
        """Write episode e's final record; `m`: its dynamics.metrics as Python scalars."""
        tr = traces[e]
        m = dict(m)
        m.update(tokens=tr["tokens"], parse_failures=tr["parse_failures"], llm_calls=tr["llm_calls"])
        rec = {
            "schema": TRACE_SCHEMA, "episode_id": tr["episode_id"], "config_hash": self.config_hash,
            "world_version": T.WORLD_VERSION, "team": [s.planner for s in self.seats], "status": status,
            "metrics": m, "decisions": tr["decisions"], "error": tr.get("error"),
        }
        shard.write(json.dumps(rec) + "\n")
        shard.flush()

    # -- results
    def write_results(self, ids: list[str], records: dict[str, dict]) -> dict:
        rows = [records[e] for e in ids if e in records]
        present = [r["episode_id"] for r in rows]
        keys = [k for k, _, _ in HARNESS_COLUMNS]
        metrics = {k: np.array([r["metrics"].get(k, 0) for r in rows], float) for k in keys}
        summary = report.summarize(present, metrics, HARNESS_COLUMNS) if present else {}
        label = "+".join(s.planner for s in self.seats)
        results = {
            "config": self.config, "config_hash": self.config_hash, "git_revision": git_revision(),
            "packages": package_versions(), "world_version": T.WORLD_VERSION,
            "statuses": {s: sum(r["status"] == s for r in rows) for s in STATUSES},
            "summary": summary,
            "episodes": [{"episode_id": r["episode_id"], "status": r["status"], **r["metrics"]} for r in rows],
        }
        os.makedirs(self.out, exist_ok=True)
        with open(os.path.join(self.out, "results.json"), "w") as f:
            json.dump(results, f, indent=1)
        table = report.markdown_table({label: summary}, HARNESS_COLUMNS) if summary else "(no episodes)"
        with open(os.path.join(self.out, "results.md"), "w") as f:
            f.write(f"# {self.config['name']}\n\n{table}\n\nStatuses: {results['statuses']}\n")
        results["table"] = table
        return results


_SKILL_NAMES = {int(k): k.name.lower() for k in T.Skill}
_OUTCOME_NAMES = {int(k): k.name.lower() for k in T.Outcome}


@dataclasses.dataclass
class _Lane:
    """Episodes that step together: device state, their ids, traces and which rows are live."""

    state: Any
    slots: list[str]
    traces: list[dict]
    live: np.ndarray
    stepped: bool = False  # a step was dispatched and its finished episodes are not yet written

    @property
    def size(self) -> int:
        return len(self.slots)


class _Truth:
    """What the simulator knows at each decision of a host batch (`truth(e, a)`): the agent's room, how many
    targets it carries (container contents included), how many are delivered, and how many rooms it has
    fully explored; plus each episode's frame and each agent's last outcome. Numpy over the batch, then
    Python lists."""

    def __init__(self, host: HostBatch):
        a = host.arrays
        hands, inside, is_cont = a["hands"], a["obj_in"], a["obj_is_container"]  # [B, A, 2], [B, O], [B, O]
        held = hands >= 0
        safe = np.maximum(hands, 0)
        rows = np.arange(hands.shape[0])[:, None, None]
        # A held container counts the targets inside it; anything else held counts one.
        contents = (inside[:, None, None, :] == hands[..., None]).sum(-1)  # [B, A, 2]
        each = np.where(is_cont[rows, safe], contents, 1)
        self.room = a["agent_room"].tolist()
        self.carrying = np.where(held, each, 0).sum(-1).tolist()
        self.delivered = host.delivered().tolist()
        self.explored = (a["room_status"] == int(T.RoomStatus.ALL)).sum(-1).tolist()
        self.frame = a["frame"].tolist()
        self.outcome = a["outcome"].tolist()

    def __call__(self, e: int, a: int) -> dict:
        return {"room": self.room[e][a], "carrying": self.carrying[e][a], "delivered": self.delivered[e],
                "explored": self.explored[e][a]}


@functools.lru_cache(maxsize=16)
def _compiled(params: T.Params, jax_team: tuple[str, ...], round_frames: int | None):
    """Jitted batch reset, decision step and JAX-seat policy, shared by harnesses of the same world."""
    policy = rollout.team_policy(jax_team)

    def outcomes(s):  # what decides whether an episode is over, and how
        return s.done, s.invalid_actions.sum(1), (s.obj_delivered & ~s.obj_is_container).sum(1)

    def refill(state, fresh, rows):  # rows: int[chunk], one per fresh episode; past the batch: dropped
        return jax.tree.map(lambda s, f: s.at[rows].set(f, mode="drop"), state, fresh)

    def reset(spec):
        return dynamics.reset(spec, params)

    def decision_step(s, a):
        return dynamics.step_until_decision(s, a, params, round_frames)

    def jax_seats(s):
        return policy(None, s, params)

    return (jax.jit(jax.vmap(reset)), jax.jit(jax.vmap(decision_step)), jax.jit(jax.vmap(jax_seats)),
            jax.jit(outcomes), jax.jit(jax.vmap(dynamics.metrics)), jax.jit(refill))


def dynamics_params(cfg: dict) -> T.Params:
    return T.Params().replace(**cfg.get("world", {}))


def config_hash(cfg: dict) -> str:
    """Hash of what determines the episodes' outcomes (not how many, nor where they are written)."""
    keep = {k: v for k, v in cfg.items()
            if k not in ("episodes", "start", "output", "batch_size", "name", "round_frames", "_path")}
    return hashlib.sha256(json.dumps(keep, sort_keys=True, default=str).encode()).hexdigest()[:16]


def git_revision() -> str | None:
    try:
        here = os.path.dirname(os.path.abspath(__file__))
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True,
                              timeout=5).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def package_versions() -> dict[str, str]:
    out = {}
    for name in ("jaxworld", "jax", "jaxlib", "numpy", "torch", "transformers", "peft", "openai", "gymnasium"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out
