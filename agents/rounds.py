"""The harness's round loop: slots of a batch in lock-step decision rounds, finished episodes written out
at once and their slots refilled with the next episodes.

Each round: close the previous step (write what it finished, refill), one device-to-host transfer, the
deciding agents' decisions (:mod:`agents.decide`), one jitted step dispatched without waiting for it.
The batch may step in several lanes: JAX dispatches a step asynchronously, so one lane's step runs while
the host decides for another; every episode sees the same decisions and steps as in one batch (the world
is batch invariant), only the order in which finished episodes are written changes.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
from typing import Any, Callable, Iterator, NamedTuple

import jax
import numpy as np

from agents.decide import Decider, RoundTruth
from agents.llm.base import BackendError
from jaxworld.trace import EpisodeTrace
from jaxworld import dynamics, episodes, policies
from jaxworld import types as T
from jaxworld.text.host import HostBatch, no_gc_pauses
from jaxworld.text.menu import Command, command_arrays

REFILL_CHUNK = 64  # new episodes reset at once when finished ones leave their slots


class CompiledWorld(NamedTuple):
    """The jitted batch functions a harness steps with, shared by harnesses of the same world."""

    reset: Callable  # specs -> state
    step: Callable  # (state, action) -> state at the next decision (or after round_frames)
    jax_actions: Callable  # state -> the JAX seats' actions
    outcomes: Callable  # state -> (done, invalid actions, delivered)
    metrics: Callable  # state -> dynamics.metrics per episode
    refill: Callable  # (state, fresh, rows) -> state with fresh episodes scattered into rows


def compile_world(params: T.Params, jax_team: tuple[str, ...], round_frames: int | None) -> CompiledWorld:
    """The batch functions of the world `params` for the JAX seats `jax_team`. Programs are shared by
    every world with the same static part: the costs are an argument, so another cost does not compile."""
    fns = _compiled_world(params.static(), jax_team, round_frames)

    def bound(f):
        return functools.partial(f, params=params)

    return fns._replace(reset=bound(fns.reset), step=bound(fns.step), jax_actions=bound(fns.jax_actions))


@functools.lru_cache(maxsize=16)
def _compiled_world(static: T.Params, jax_team: tuple[str, ...], round_frames: int | None) -> CompiledWorld:
    del static  # the cache key: the programs below compile per static part, through their params argument
    policy = policies.team_policy(jax_team)

    def outcomes(s):  # what decides whether an episode is over, and how
        return s.done, s.invalid_actions.sum(1), (s.obj_delivered & ~s.obj_is_container).sum(1)

    def refill(state, fresh, rows):  # rows: int[chunk], one per fresh episode; past the batch: dropped
        return jax.tree.map(lambda s, f: s.at[rows].set(f, mode="drop"), state, fresh)

    def reset(spec, params):
        return jax.vmap(lambda sp: dynamics.reset(sp, params))(spec)

    def decision_step(s, a, params):
        return jax.vmap(lambda s_, a_: dynamics.step_until_decision(s_, a_, params, round_frames))(s, a)

    def jax_seats(s, params):
        return jax.vmap(lambda s_: policy(None, s_, params))(s)

    return CompiledWorld(jax.jit(reset), jax.jit(decision_step), jax.jit(jax_seats),
                         jax.jit(outcomes), jax.jit(jax.vmap(dynamics.metrics)), jax.jit(refill))


@dataclasses.dataclass
class Lane:
    """Episodes that step together: device state, their ids, traces and which rows are live."""

    state: Any
    slots: list[str]
    traces: list[EpisodeTrace]
    live: np.ndarray
    stepped: bool = False  # a step was dispatched and its finished episodes are not yet written

    @property
    def size(self) -> int:
        return len(self.slots)


@dataclasses.dataclass
class RoundStats:
    decisions: int = 0
    tokens: int = 0


class RoundLoop:
    """Plays episodes to their end in decision rounds. `finish(trace, metrics, status)` receives every
    finished episode (metrics: dynamics.metrics as Python scalars)."""

    def __init__(self, world: CompiledWorld, decider: Decider, jax_seats: set[int], llm_seats: set[int],
                 seat_of: Callable[[int], int], params: T.Params, batch_size: int, max_invalid: int,
                 finish: Callable[[EpisodeTrace, dict, str], None], lanes: int = 1):
        self.world, self.decider, self.jax_seats, self.llm_seats = world, decider, jax_seats, llm_seats
        self.seat_of, self.params, self.batch_size, self.max_invalid = seat_of, params, batch_size, max_invalid
        self.finish, self.lanes = finish, max(1, lanes)
        self.stats = RoundStats()

    def rounds(self, todo: list[str]) -> Iterator[int]:
        """Run the episodes `todo`; yields how many agents decided in each lane round."""
        B = self.batch_size
        n = min(self.lanes, B)
        size = -(-B // n)  # equal lanes: one compiled step (the last lane may have idle rows)
        queue = collections.deque(todo)
        lanes = []
        for _ in range(n):
            slots = [queue.popleft() for _ in range(min(size, len(queue)))]
            if not slots:
                break
            live = np.arange(size) < len(slots)
            slots += [slots[-1]] * (size - len(slots))  # padding rows stay idle
            lanes.append(Lane(self.world.reset(episodes.specs(slots)), slots, [self._trace(e) for e in slots], live))
        # A lane whose rows all ended in a backend error is idle but refills while episodes are queued.
        while queue or any(lane.live.any() for lane in lanes):
            for lane in lanes:
                if lane.live.any() or queue:
                    # The lane round runs with the cyclic collector paused (it builds ~10^5 small objects);
                    # its temporaries are gone before the collector runs again.
                    with no_gc_pauses():
                        decided = self._round(lane, queue)
                    yield decided

    def _trace(self, eid: str) -> EpisodeTrace:
        return EpisodeTrace(eid, self.params.num_agents)

    def _round(self, lane: Lane, queue: collections.deque) -> int:
        """Close the lane's last step, refill its free slots, decide and dispatch the next step."""
        if lane.stepped:
            self._close_step(lane)
        self._refill(lane, queue)
        live, traces = lane.live, lane.traces
        if not live.any():
            return 0
        state = lane.state
        host = HostBatch(state, self.params)
        deciding = host.needs_decision() & live[:, None]
        pairs = [(int(e), int(a)) for e, a in zip(*deciding.nonzero())]
        truth = RoundTruth(host)
        jax_act = None
        if self.jax_seats:
            jax_act = jax.device_get(self.world.jax_actions(state))
            self.decider.record_jax(host, [p for p in pairs if self.seat_of(p[1]) in self.jax_seats], jax_act,
                                    traces, truth)
        llm_pairs = [p for p in pairs if self.seat_of(p[1]) in self.llm_seats]
        try:
            commands, tokens = self.decider.decide(host, llm_pairs, traces, truth)
        except BackendError as err:
            # The whole round failed after the backend's retries: these episodes end as backend errors.
            rows = np.flatnonzero(deciding.any(1))
            m = self._metrics(state, rows)
            for e in rows:
                traces[e].error = str(err)[:500]
                self.finish(traces[e], m[e], "backend_error")
                live[e] = False
            commands, tokens = {}, 0
        self.stats.tokens += tokens
        self.stats.decisions += len(pairs)
        lane.state, lane.stepped = self.world.step(state, self._action(commands, jax_act, deciding)), True
        return len(pairs)

    def _refill(self, lane: Lane, queue: collections.deque) -> None:
        """Start the next episodes in the lane's free slots.

        New episodes are reset in chunks of one fixed size (the last one padded with repeats) and scattered
        into their rows (padding rows point past the lane and are dropped): fixed shapes, so one compiled
        reset and refill serve every round, and a round resets only as many episodes as it starts."""
        free = [int(e) for e in np.flatnonzero(~lane.live)]
        if not (queue and free):
            return
        take = free[: len(queue)]
        new_ids = [queue.popleft() for _ in take]
        size = min(lane.size, REFILL_CHUNK)
        for lo in range(0, len(take), size):
            rows, ids = take[lo:lo + size], new_ids[lo:lo + size]
            pad = size - len(rows)
            fresh = self.world.reset(episodes.specs(ids + [ids[-1]] * pad))
            lane.state = self.world.refill(lane.state, fresh, np.asarray(rows + [lane.size] * pad, np.int32))
        for e, eid in zip(take, new_ids):
            lane.slots[e], lane.traces[e], lane.live[e] = eid, self._trace(eid), True

    def _close_step(self, lane: Lane) -> None:
        """Write the episodes that the lane's last step finished (waits for that step)."""
        live, state = lane.live, lane.state
        done, invalid, delivered = jax.device_get(self.world.outcomes(state))
        lane.stepped = False
        rows = np.flatnonzero(live & (done | (invalid > self.max_invalid)))
        if not len(rows):
            return
        m = self._metrics(state, rows)
        for e in rows:
            status = ("aborted" if invalid[e] > self.max_invalid and not done[e] else
                      "completed" if delivered[e] >= T.NUM_TARGETS else "frame_limit")
            self.finish(lane.traces[e], m[e], status)
            live[e] = False

    def _metrics(self, state, rows) -> dict[int, dict]:
        """dynamics.metrics of the given rows of a batched state, as Python scalars (one transfer)."""
        got = jax.device_get(self.world.metrics(state))
        return {int(e): dynamics.exact_metrics({k: v[e].item() for k, v in got.items()}) for e in rows}

    def _action(self, commands: dict[tuple[int, int], Command], jax_act, deciding: np.ndarray) -> T.Action:
        action = command_arrays(commands, deciding.shape, self.params)
        if jax_act is not None:
            for a in range(deciding.shape[1]):
                if self.seat_of(a) in self.jax_seats:
                    for mine, theirs in zip(action, jax_act):  # a JAX seat's message text too
                        mine[:, a] = theirs[:, a]
        return action
