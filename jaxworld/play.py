"""Play one agent from the terminal: read the text and the menu, answer with a letter or a message.

    jaxworld play tw1-f04-p4024377-l0-enough-food --seat 0 --partner heuristic

At the prompt: a letter (`B`), an option's text, `send a message: ...`, `help` for these commands, or
`quit` (also Ctrl-D or Ctrl-C) to stop and see the episode's metrics so far.
"""

from __future__ import annotations

from typing import Callable

import jax
import numpy as np

from jaxworld.policies.heuristic import heuristic_policy
from jaxworld import dynamics, episodes
from jaxworld import types as T
from jaxworld.gym_env import commands_to_action, compiled
from jaxworld.text import host as H
from jaxworld.text import menu as M
from jaxworld.text import parse as P
from jaxworld.text import render as R

PARTNERS = ("heuristic", "human")
QUIT = ("quit", "exit", "q")
HELP = ("help", "?", "h")
HELP_TEXT = """commands:
  B, (B), Option B         take the option with that letter
  go to <Kitchen> (2000)   an option's text, or an object's `<name> (id)`
  send a message: hi Bob   say something to your partner (when the menu offers a message)
  help                     this text
  quit                     stop here and show the episode's metrics (Ctrl-D or Ctrl-C too)"""


def _metrics(state) -> dict:
    return dynamics.exact_metrics({k: np.asarray(v).item() for k, v in dynamics.metrics(state).items()})


def metrics_line(m: dict) -> str:
    return (f"frame {m['frames']}: delivered {m['delivered']}/{T.NUM_TARGETS} (transport rate "
            f"{m['transport_rate']:.2f}), decisions {m['decisions']}, messages {m['messages']}, "
            f"invalid actions {m['invalid_actions']}")


def play(episode_id: str, seat: int = 0, partner: str = "heuristic", style: str = "full",
         params: T.Params = T.Params(), read: Callable[[str], str] = input,
         write: Callable[[str], None] = print) -> dict:
    """Run one episode with human seat(s); returns the final metrics. 'help' lists the commands; 'quit',
    or the end of input (Ctrl-D) or Ctrl-C, stops early and shows the metrics so far."""
    if partner not in PARTNERS:
        raise ValueError(f"unknown partner {partner!r}; allowed: {', '.join(PARTNERS)}")
    if not 0 <= seat < params.num_agents:
        raise ValueError(f"seat must be in [0, {params.num_agents - 1}], got {seat}")
    humans = {seat} if partner == "heuristic" else set(range(params.num_agents))
    fns = compiled(params)
    policy = jax.jit(lambda s: heuristic_policy(None, s, params))
    spec = jax.tree.map(lambda x: x[0], episodes.specs([episode_id]))
    state = fns["reset"](spec)
    write(f"{episode_id}: you play {', '.join(T.AGENT_NAMES[a] for a in sorted(humans))}. Type 'help' for "
          "the commands, 'quit' to stop.")
    while not bool(state.done):
        host = H.HostBatch(state, params, batched=False)
        ep, deciding = host.episode(0), host.needs_decision()[0]
        auto = jax.device_get(policy(state))
        commands: list[M.Command | None] = [None] * params.num_agents
        for a in range(params.num_agents):
            if not deciding[a]:
                continue
            if a not in humans:
                commands[a] = M.Command(int(auto.skill[a]), int(auto.arg0[a]), int(auto.arg1[a]))
                continue
            menu = M.build_menu(ep, a, allow_message=True)
            write("\n" + R.render(ep, a, params, menu, style))
            while commands[a] is None:
                try:
                    answer = read(f"{T.AGENT_NAMES[a]}> ")
                except (EOFError, KeyboardInterrupt):
                    answer = "quit"
                    write("")
                word = answer.strip().lower()
                if word in QUIT:
                    metrics = _metrics(state)
                    write(f"stopped at {metrics_line(metrics)}")
                    return metrics
                if word in HELP:
                    write(HELP_TEXT)
                    continue
                result = P.parse(menu, answer)
                if result.ok:
                    commands[a] = result.command
                else:
                    write(f"({result.status.value}: type a letter such as A, an option's text, "
                          f"'send a message: ...', 'help' or 'quit')")
        state = fns["sud"](state, commands_to_action(commands, params))
    metrics = _metrics(state)
    write(f"episode over at {metrics_line(metrics)}")
    return metrics
