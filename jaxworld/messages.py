"""Messages as fixed-length byte arrays: UTF-8 text <-> integer buffers, and the ring buffer push."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxworld import types as T


class EncodedText(NamedTuple):
    data: np.ndarray  # uint8[L]
    length: int
    truncated: bool


def encode(text: str, max_len: int) -> EncodedText:
    """UTF-8 encode `text` into a zero-padded uint8 array of `max_len` bytes.

    Text longer than the bound is cut at the last whole character that fits, and flagged.

    >>> encode("hi", 4).data.tolist(), encode("héllo", 3)
    ([104, 105, 0, 0], EncodedText(data=array([104, 195, 169], dtype=uint8), length=3, truncated=True))
    """
    if not isinstance(text, str):
        raise TypeError(f"message text must be a str, got {type(text).__name__}")
    raw = text.encode("utf-8")
    truncated = len(raw) > max_len
    if truncated:
        raw = raw[:max_len].decode("utf-8", errors="ignore").encode("utf-8")
    data = np.zeros(max_len, np.uint8)
    data[: len(raw)] = np.frombuffer(raw, np.uint8)
    return EncodedText(data, len(raw), truncated)


def decode(data, length) -> str:
    """Inverse of :func:`encode` (accepts numpy or jax arrays)."""
    raw = np.asarray(data, np.uint8)[: int(length)].tobytes()
    return raw.decode("utf-8", errors="replace")


class Outbox(NamedTuple):
    """The messages of one frame's turns, not yet pushed (see dynamics.advance_to_event)."""

    sent: jax.Array  # bool[A]: agent a sent its pending message this frame
    heard_by: jax.Array  # bool[A, A]: heard_by[a, b], agent b receives agent a's message


def receivers(state: T.State, sender: jax.Array, params: T.Params) -> jax.Array:
    """bool[A]: who hears the sender now. Every agent but the speaker; with `params.message_range > 0`
    only those within that Chebyshev distance (in any room)."""
    others = jnp.arange(params.num_agents) != sender
    if params.message_range > 0:
        gap = jnp.abs(state.agent_pos - state.agent_pos[sender]).max(-1)
        others = others & (gap <= params.message_range)
    return others


def push(state: T.State, sender: jax.Array, params: T.Params, when: jax.Array | bool = True,
         heard_by: jax.Array | None = None, frame: jax.Array | None = None) -> T.State:
    """Append the sender's pending message to the episode's ring buffer and deliver it, if `when`.

    It reaches `heard_by` (bool[A]), by default :func:`receivers` now, and is stamped with `frame`, by
    default the state's. When `when` is false nothing changes: the writes go to an out-of-range slot,
    which the scatters drop, so that under `vmap` the buffer is not selected whole.
    """
    when = jnp.asarray(when, bool)
    slot = jnp.where(when, state.msg_count % params.message_capacity, params.message_capacity)
    others = receivers(state, sender, params) if heard_by is None else heard_by
    return state._replace(
        msg_bytes=state.msg_bytes.at[slot].set(state.pending_msg[sender], mode="drop"),
        msg_len=state.msg_len.at[slot].set(state.pending_len[sender], mode="drop"),
        msg_sender=state.msg_sender.at[slot].set(sender, mode="drop"),
        msg_frame=state.msg_frame.at[slot].set(state.frame if frame is None else frame, mode="drop"),
        msg_count=state.msg_count + when.astype(state.msg_count.dtype),
        msg_received=state.msg_received.at[:, slot].set(others, mode="drop"),
        messages_sent=state.messages_sent.at[sender].add(when.astype(state.messages_sent.dtype)),
    )


def inbox(state: T.State, agent: int, params: T.Params, last: int | None = None) -> list[dict]:
    """Host-side: the messages agent `agent` received, oldest first (state of one episode, numpy ok)."""
    count = int(state.msg_count)
    cap = params.message_capacity
    out = []
    for n in range(max(0, count - cap), count):
        slot = n % cap
        if bool(state.msg_received[agent, slot]):
            out.append(
                {
                    "sender": int(state.msg_sender[slot]),
                    "frame": int(state.msg_frame[slot]),
                    "text": decode(state.msg_bytes[slot], state.msg_len[slot]),
                }
            )
    return out if last is None else out[-last:]
