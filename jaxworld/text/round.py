"""One decision round of text: a single device-to-host transfer, then menus and texts of only the agents
that must decide."""

from __future__ import annotations

from typing import NamedTuple

from jaxworld import types as T
from jaxworld.text.host import HostBatch, no_gc_pauses
from jaxworld.text.menu import Option, build_menu_with_lines
from jaxworld.text.pool import RenderPool
from jaxworld.text.render import render_body, with_lines


class Prompt(NamedTuple):
    episode: int  # batch row
    agent: int
    menu: list[Option]
    text: str


def render_round(state: T.State, params: T.Params, style: str = "full", allow_message: bool = True,
                 messages: dict[tuple[int, int], str] | None = None, host: HostBatch | None = None,
                 pool: RenderPool | None = None) -> tuple[HostBatch, list[Prompt]]:
    """Texts and menus of every deciding agent of a batched state.

    `messages[(e, a)]` fills the send-message option with a ready text (CoELA); otherwise it is open.
    `pool`: a RenderPool whose worker writes `pool.share` of the texts (none when that would be fewer than
    `pool.min_pairs`) while this process builds the menus and writes the rest (the same texts; see
    BENCHMARKS.md for what it gains on two cores).
    """
    host = host or HostBatch(state, params)
    deciding = host.needs_decision()
    pairs = [(int(e), int(a)) for e, a in zip(*deciding.nonzero())]
    messages = messages or {}
    split = pool.split(len(pairs)) if pool is not None else 0
    if split:
        pool.submit(host.arrays, params, pairs[:split], style)
    try:
        with no_gc_pauses():
            host.prefetch(deciding.any(1).nonzero()[0])
            # All menus, then all texts: each pass keeps its own code and memos in the CPU caches (1.1-1.3x
            # with the other changes of BENCHMARKS' session 4, side by side).
            menus = [build_menu_with_lines(host.episode(e), a, allow_message, messages.get((e, a))) for e, a in pairs]
            texts = [with_lines(render_body(host.episode(e), a, params, style), lines)
                     for (e, a), (_, lines) in zip(pairs[split:], menus[split:])]
            if split:
                texts[:0] = [with_lines(body, lines) for body, (_, lines) in zip(pool.collect(), menus)]
            prompts = [Prompt(e, a, menu, text) for (e, a), (menu, _), text in zip(pairs, menus, texts)]
    except BaseException:
        if split:
            pool.discard()  # a failed round leaves nothing in flight: the pool serves the next one
        raise
    return host, prompts
