"""A host-side copy of a batch of states, read one episode at a time.

One `jax.device_get` per decision round. What the text says is then derived for the whole batch at once
with numpy (:func:`agent_records`: one flat row of ints per agent, object sets as bit masks) and turned
into one flat Python list per prefetch; the per-episode text that never changes (labels, goal, menu
options) lives in a :class:`StaticText` shared across rounds. Episode fields are turned into lists only
when someone reads them. So a round allocates a handful of Python containers per prompt instead of ~100:
the garbage collector walks each of them once when it is switched back on, which used to cost a quarter
of a round.
"""

from __future__ import annotations

import contextlib
import gc
from collections import Counter
from typing import Callable

import jax
import numpy as np

from jaxworld import types as T

# Fields the text layer reads (everything it says comes from these).
FIELDS = (
    "room_rect", "room_valid", "room_type", "bed_room", "bed_id", "obj_valid", "obj_is_container", "obj_name",
    "obj_id", "obj_in", "obj_delivered", "agent_room", "hands", "mem_known", "mem_room", "mem_state",
    "mem_frame", "room_status", "seen_agent_frame", "seen_agent_room", "seen_agent_hands", "msg_bytes",
    "msg_len", "msg_sender", "msg_frame", "msg_count", "msg_received", "hist_skill", "hist_arg",
    "hist_frame", "hist_outcome", "hist_count", "frame", "done", "skill", "busy", "outcome",
)
# Fields that identify an episode's static text (never change within an episode).
STATIC_FIELDS = ("bed_id", "bed_room", "obj_id", "obj_name", "obj_valid", "obj_is_container", "room_type", "room_valid")
# Kept as numpy rows when an episode field is read (decoded on demand), not turned into lists.
_ARRAY_ONLY = frozenset({"msg_bytes"})

# Layout of an agent record (see agent_records): a fixed head, then per-room, history and partner blocks.
HEAD = ("here", "frame", "msg_count", "hand0", "hand1", "inside0", "inside1", "lying_targets",
        "lying_containers", "delivered", "n_hist")
# Named positions of the head: read a record as rec[HERE], rec[HAND0], ... (never by unpacking).
(HERE, FRAME, MSG_COUNT, HAND0, HAND1, INSIDE0, INSIDE1, LYING_TARGETS, LYING_CONTAINERS, DELIVERED,
 N_HIST) = range(len(HEAD))
STATUS = len(HEAD)  # room_status[r], r < MAX_ROOMS
FOUND = STATUS + T.MAX_ROOMS  # bit mask of the objects the agent saw lying in room r
HIST = FOUND + T.MAX_ROOMS  # (frame, skill, arg0, arg1, outcome) of its last skills, oldest first
SEEN = HIST + 5 * T.HISTORY_LEN  # (frame, room, hand0, hand1) of each agent b as last seen
assert T.NUM_OBJECTS < 63, "object sets are int64 bit masks"


_BIT = np.int64(1) << np.arange(T.NUM_OBJECTS, dtype=np.int64)


def _mask(x: np.ndarray) -> np.ndarray:
    """bool[..., O] -> int64[...] bit mask (bit o set when x[..., o]). (A matmul, not
    np.packbits along a short last axis.)"""
    return x.astype(np.int64) @ _BIT


def agent_records(a: dict[str, np.ndarray]) -> np.ndarray:
    """int64[B, A, K]: what the text of each agent reads, as one flat row (layout: HEAD, STATUS, FOUND,
    HIST, SEEN). Object sets are bit masks, so that per-agent Python never loops over all objects."""
    B, A = a["agent_room"].shape
    H = T.HISTORY_LEN
    known, state = a["mem_known"], a["mem_state"]
    floor = known & (state == T.MemState.ON_FLOOR)  # [B, A, O]
    lying = floor & a["obj_valid"][:, None]
    cont = a["obj_is_container"][:, None]
    hands = a["hands"]  # [B, A, 2]
    inside = [(a["obj_in"][:, None] == hands[..., i, None]) & (hands[..., i, None] >= 0) for i in (0, 1)]
    delivered = known & (state == T.MemState.DELIVERED)
    delivered[..., T.NUM_TARGETS:] = False
    found = [floor & (a["mem_room"] == r) for r in range(T.MAX_ROOMS)]  # seen lying in room r
    count = a["hist_count"]
    slots = (np.maximum(count - H, 0)[..., None] + np.arange(H)) % H  # ring slots, oldest first
    hist = np.concatenate([a["hist_frame"][..., None], a["hist_skill"][..., None], a["hist_arg"],
                           a["hist_outcome"][..., None]], -1).reshape(B * A * H, 5)
    hist = hist[(np.arange(B * A)[:, None] * H + slots.reshape(B * A, H)).ravel()]  # [B * A * H, 5], rolled
    seen = np.concatenate([a["seen_agent_frame"][..., None], a["seen_agent_room"][..., None],
                           a["seen_agent_hands"]], -1)  # [B, A, A, 4]
    per_episode = lambda x: np.broadcast_to(x[:, None], (B, A))  # noqa: E731
    head = np.stack([a["agent_room"], per_episode(a["frame"]), per_episode(a["msg_count"]), hands[..., 0],
                     hands[..., 1], *(_mask(m) for m in (*inside, lying & ~cont, lying & cont, delivered)),
                     np.minimum(count, H)], -1)
    cols = [head, a["room_status"], np.stack([_mask(m) for m in found], -1), hist.reshape(B, A, 5 * H),
            seen.reshape(B, A, 4 * A)]
    return np.concatenate([c.astype(np.int64) for c in cols], -1)


class Memo(dict):
    """A dict that fills itself: `memo[key]` is `build(static, key)`, built once. (A hit is one dict
    look-up: no Python call.)"""

    __slots__ = ("build", "static")

    def __init__(self, build: Callable, static: StaticText):
        super().__init__()
        self.build, self.static = build, static

    def __missing__(self, key):
        value = self[key] = self.build(self.static, key)
        return value


class Memos(dict):
    """An episode's memos, one per builder function: `memos[build][key]`."""

    __slots__ = ("static",)

    def __init__(self, static: StaticText):
        super().__init__()
        self.static = static

    def __missing__(self, build: Callable) -> Memo:
        memo = self[build] = Memo(build, self.static)
        return memo


_PLURAL = {"mouse": "mice", "loaf_bread": "loaves of bread", "bread": "breads"}


def _plural(name: str, n: int) -> str:
    return name if n == 1 else _PLURAL.get(name, name + "s")


def _bits(mask: int) -> tuple[int, ...]:
    """Indices of the set bits of `mask`, lowest first."""
    out, o = [], 0
    while mask:
        if mask & 1:
            out.append(o)
        mask >>= 1
        o += 1
    return tuple(out)


class _BitsMemo(dict):
    """mask -> object indices, shared by all episodes; bounded (distinct masks grow with episodes run)."""

    MAX = 1 << 16

    def __missing__(self, mask: int) -> tuple[int, ...]:
        if len(self) >= self.MAX:
            self.clear()
        value = self[mask] = _bits(mask)
        return value


BITS = _BitsMemo()


class StaticText:
    """Text of an episode that never changes: labels, the goal, and what is built from them.

    Shared by every round of the episode (and by every episode with the same static fields). The menu
    memoises its options in `memos[builder][key]` (key: exactly what they depend on); the renderer keeps
    its table of command texts in `one_arg_texts`.
    """

    def __init__(self, ep: dict):
        self.obj_labels = [f"<{T.OBJECT_NAMES[n]}> ({i})" for n, i in zip(ep["obj_name"], ep["obj_id"])]
        self.room_labels = [f"<{T.ROOM_TYPES[t]}> ({1000 * (r + 1)})" if t >= 0 else ""
                            for r, t in enumerate(ep["room_type"])]
        counts = Counter(T.OBJECT_NAMES[ep["obj_name"][o]] for o in range(T.NUM_TARGETS))
        self.goal = ("Transport " + ", ".join(f"{n} {_plural(name, n)}" for name, n in sorted(counts.items()))
                     + " to the bed.")
        self.room_valid, self.bed_id, self.bed_room = ep["room_valid"], ep["bed_id"], ep["bed_room"]
        self.valid_rooms = tuple(r for r, v in enumerate(ep["room_valid"]) if v)
        self.container_mask = sum(1 << o for o, c in enumerate(ep["obj_is_container"]) if c)
        self.memos = Memos(self)
        self.one_arg_texts: dict[int, list[str]] | None = None  # filled by the renderer


_STATIC: dict[bytes, StaticText] = {}
_STATIC_MAX = 1 << 12  # episodes; each holds its memos (tens of KB), so the cache is bounded


def static_text(key: bytes, ep: dict) -> StaticText:
    """The StaticText of an episode, cached by the bytes of its STATIC_FIELDS."""
    hit = _STATIC.get(key)
    if hit is None:
        if len(_STATIC) >= _STATIC_MAX:
            _STATIC.clear()
        hit = _STATIC[key] = StaticText(ep)
    return hit


@contextlib.contextmanager
def no_gc_pauses():
    """Pause the cyclic garbage collector: a round builds many small acyclic containers, and a
    collection in the middle walks all of them (see BENCHMARKS.md). Refcounting still
    frees everything; the previous GC state is restored."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


class Episode(dict):
    """One episode of a HostBatch: `ep[field]` is that field as nested Python lists (converted on first
    read), plus `static` (its StaticText), `obj_labels` and `room_labels`. `ep.record(a)` is agent a's
    record (see agent_records) and `ep.n_agents` the number of agents. A read-only view of the round."""

    __slots__ = ("_arrays", "_row", "_chunk", "_base", "_width", "n_agents")

    def __init__(self, arrays: dict[str, np.ndarray], row: int, static: StaticText, chunk: list[int], base: int):
        super().__init__(static=static, obj_labels=static.obj_labels, room_labels=static.room_labels)
        self._arrays, self._row, self._chunk, self._base = arrays, row, chunk, base
        self.n_agents = arrays["agent_room"].shape[1]
        self._width = SEEN + 4 * self.n_agents

    def __missing__(self, key):
        v = self._arrays[key][self._row]
        value = self[key] = v if key in _ARRAY_ONLY else v.tolist()
        return value

    def record(self, a: int) -> list[int]:
        start = self._base + a * self._width
        return self._chunk[start:start + self._width]


class HostBatch:
    """Numpy copy of a batched State (leading axis = episodes), or of a single episode (`batched=False`)."""

    def __init__(self, state: T.State, params: T.Params, batched: bool = True):
        got = jax.device_get({f: getattr(state, f) for f in FIELDS})
        if not batched:
            got = {k: np.asarray(v)[None] for k, v in got.items()}
        self._setup({k: np.asarray(v) for k, v in got.items()}, params)

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], params: T.Params) -> HostBatch:
        """A HostBatch of numpy arrays already on the host (the FIELDS of a batched state)."""
        missing = sorted(set(FIELDS) - set(arrays))
        if missing:
            raise ValueError(f"arrays lack the fields {', '.join(missing)}")
        self = cls.__new__(cls)
        self._setup({k: arrays[k] for k in FIELDS}, params)
        return self

    def _setup(self, arrays: dict[str, np.ndarray], params: T.Params) -> None:
        self.arrays = arrays
        self.params = params
        self.size = int(self.arrays["frame"].shape[0])
        self._cache: dict[int, Episode] = {}
        self._records: np.ndarray | None = None
        self._static_keys: np.ndarray | None = None

    def prefetch(self, rows) -> None:
        """Prepare the given episodes in one go (much faster than one by one)."""
        rows = sorted({int(r) for r in rows} - set(self._cache))
        if not rows:
            return
        with no_gc_pauses():
            self._prefetch(rows)

    def _prefetch(self, rows: list[int]) -> None:
        if self._records is None:  # the whole batch at once: a few numpy calls, whatever the rows
            self._records = agent_records(self.arrays)
            self._static_keys = np.concatenate(
                [self.arrays[k].reshape(self.size, -1).astype(np.int64) for k in STATIC_FIELDS], 1)
        # One flat list of ints for all these rows: ints are not tracked by the garbage collector, lists are.
        chunk = self._records[rows].ravel().tolist()
        width = self._records.shape[1] * self._records.shape[2]
        keys = self._static_keys[rows]
        size = keys.shape[1] * keys.itemsize
        blob = keys.tobytes()
        for i, e in enumerate(rows):
            key = blob[i * size:(i + 1) * size]
            static = _STATIC.get(key)
            if static is None:
                static = static_text(key, {k: self.arrays[k][e].tolist() for k in STATIC_FIELDS})
            self._cache[e] = Episode(self.arrays, e, static, chunk, i * width)

    def episode(self, e: int) -> Episode:
        """Episode e (see Episode), cached."""
        if e not in self._cache:
            self.prefetch([e])
        return self._cache[e]

    def delivered(self) -> np.ndarray:
        """int[B]: targets delivered per episode."""
        if not hasattr(self, "_delivered"):
            a = self.arrays
            self._delivered = (a["obj_delivered"] & ~a["obj_is_container"]).sum(1)
        return self._delivered

    def needs_decision(self) -> np.ndarray:
        """bool[B, A], as dynamics.needs_decision."""
        a = self.arrays
        return (a["skill"] == T.Skill.NONE) & (a["busy"] == 0) & ~a["done"][:, None]
