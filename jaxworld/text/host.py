"""A host-side copy of a batch of states, read one episode at a time as plain Python lists.

One `jax.device_get` per decision round; `.tolist()` per field of the episodes that are read, which is far
cheaper than touching numpy scalars one by one.
"""

from __future__ import annotations

import contextlib
import gc
from collections import Counter
from typing import NamedTuple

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


class StaticText(NamedTuple):
    """Text of an episode that never changes: labels and the goal. Shared across rounds."""

    obj_labels: list[str]
    room_labels: list[str]
    goal: str


_STATIC: dict[tuple, StaticText] = {}
_STATIC_MAX = 1 << 16
_PLURAL = {"mouse": "mice", "loaf_bread": "loaves of bread", "bread": "breads"}


def _plural(name: str, n: int) -> str:
    return name if n == 1 else _PLURAL.get(name, name + "s")


def static_text(ep: dict) -> StaticText:
    """Labels and goal of a host episode, cached by its identity (ids, names, room types)."""
    key = (ep["bed_id"], *ep["obj_id"], *ep["obj_name"], *ep["room_type"])
    hit = _STATIC.get(key)
    if hit is None:
        obj_labels = [f"<{T.OBJECT_NAMES[n]}> ({i})" for n, i in zip(ep["obj_name"], ep["obj_id"])]
        room_labels = [f"<{T.ROOM_TYPES[t]}> ({1000 * (r + 1)})" if t >= 0 else ""
                       for r, t in enumerate(ep["room_type"])]
        counts = Counter(T.OBJECT_NAMES[ep["obj_name"][o]] for o in range(T.NUM_TARGETS))
        goal = "Transport " + ", ".join(f"{n} {_plural(name, n)}" for name, n in sorted(counts.items())) + " to the bed."
        if len(_STATIC) >= _STATIC_MAX:
            _STATIC.clear()
        hit = _STATIC[key] = StaticText(obj_labels, room_labels, goal)
    return hit


@contextlib.contextmanager
def no_gc_pauses():
    """Pause the cyclic garbage collector: a round builds ~10^5 small acyclic lists and tuples, and a
    collection in the middle walks all of them (measured: 3-10x slower rounds). Refcounting still
    frees everything; the previous GC state is restored."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


# Kept as numpy only (needs_decision, pictures) or decoded on demand: not turned into lists.
_ARRAY_ONLY = frozenset({"room_rect", "obj_delivered", "mem_frame", "done", "skill", "busy", "outcome", "msg_bytes"})


class HostBatch:
    """Numpy copy of a batched State (leading axis = episodes), or of a single episode (`batched=False`)."""

    def __init__(self, state: T.State, params: T.Params, batched: bool = True):
        got = jax.device_get({f: getattr(state, f) for f in FIELDS})
        if not batched:
            got = {k: np.asarray(v)[None] for k, v in got.items()}
        self.arrays = {k: np.asarray(v) for k, v in got.items()}
        self.params = params
        self.size = int(self.arrays["frame"].shape[0])
        self._cache: dict[int, dict] = {}

    def prefetch(self, rows) -> None:
        """Convert the given episodes to lists in one call per field (much faster than one by one)."""
        rows = sorted({int(r) for r in rows} - set(self._cache))
        if not rows:
            return
        with no_gc_pauses():
            self._prefetch(rows)

    def _prefetch(self, rows: list[int]) -> None:
        # Message bytes stay numpy (decoded on demand): millions of small ints would wake the garbage
        # collector, which then walks every cached list.
        cols = {k: v[rows].tolist() for k, v in self.arrays.items() if k not in _ARRAY_ONLY}
        msg_bytes = self.arrays["msg_bytes"]
        for i, e in enumerate(rows):
            ep = {k: c[i] for k, c in cols.items()}
            ep["msg_bytes"] = msg_bytes[e]
            ep["static"] = static_text(ep)
            ep["obj_labels"], ep["room_labels"] = ep["static"].obj_labels, ep["static"].room_labels
            self._cache[e] = ep

    def episode(self, e: int) -> dict:
        """All fields of episode e as nested Python lists, plus `obj_labels` and `room_labels` (cached)."""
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
