"""One decision round of text: a single device-to-host transfer, then menus and texts of only the agents
that must decide."""

from __future__ import annotations

from typing import NamedTuple

from jaxworld import types as T
from jaxworld.text.host import HostBatch, no_gc_pauses
from jaxworld.text.menu import Option, build_menu_with_lines
from jaxworld.text.render import render_body, with_lines


class Prompt(NamedTuple):
    episode: int  # batch row
    agent: int
    menu: list[Option]
    text: str


def render_round(state: T.State, params: T.Params, style: str = "full", allow_message: bool = True,
                 messages: dict[tuple[int, int], str] | None = None, host: HostBatch | None = None
                 ) -> tuple[HostBatch, list[Prompt]]:
    """Texts and menus of every deciding agent of a batched state.

    `messages[(e, a)]` fills the send-message option with a ready text (CoELA); otherwise it is open.
    """
    host = host or HostBatch(state, params)
    deciding = host.needs_decision()
    pairs = [(int(e), int(a)) for e, a in zip(*deciding.nonzero())]
    messages = messages or {}
    with no_gc_pauses():
        host.prefetch(deciding.any(1).nonzero()[0])
        # All menus, then all texts: each pass keeps its own code and memos warm.
        menus = [build_menu_with_lines(host.episode(e), a, allow_message, messages.get((e, a))) for e, a in pairs]
        prompts = [Prompt(e, a, menu, with_lines(render_body(host.episode(e), a, params, style), lines))
                   for (e, a), (menu, lines) in zip(pairs, menus)]
    return host, prompts
