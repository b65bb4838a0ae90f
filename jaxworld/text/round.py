"""One decision round of text: a single device-to-host transfer, then menus and texts of only the agents
that must decide."""

from __future__ import annotations

from typing import NamedTuple

from jaxworld import types as T
from jaxworld.text.host import HostBatch, no_gc_pauses
from jaxworld.text.menu import Option, build_menu
from jaxworld.text.render import render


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
    prompts = []
    with no_gc_pauses():
        host.prefetch(deciding.any(1).nonzero()[0])
        for e, a in zip(*deciding.nonzero()):
            e, a = int(e), int(a)
            ep = host.episode(e)
            menu = build_menu(ep, a, allow_message, (messages or {}).get((e, a)))
            prompts.append(Prompt(e, a, menu, render(ep, a, params, menu, style)))
    return host, prompts
