"""A host-side copy of a batch of states, read one episode at a time as plain Python lists.

One `jax.device_get` per decision round; `.tolist()` per field of the episodes that are read, which is far
cheaper than touching numpy scalars one by one.
"""

from __future__ import annotations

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

    def episode(self, e: int) -> dict:
        """All fields of episode e as nested Python lists (cached)."""
        if e not in self._cache:
            self._cache[e] = {k: v[e].tolist() for k, v in self.arrays.items()}
        return self._cache[e]

    def needs_decision(self) -> np.ndarray:
        """bool[B, A], as dynamics.needs_decision."""
        a = self.arrays
        return (a["skill"] == T.Skill.NONE) & (a["busy"] == 0) & ~a["done"][:, None]
