"""One decision round of the harness's seats: prompts, the message stage, the action stage, parsing with
re-asks and a stated fallback, and the trace records of every decision (LLM and JAX seats alike).

A :class:`Pending` decision goes through its stages in order; :class:`Decider` runs the stages for all
deciding agents of a round together, so that each stage sends one batch of requests per backend.
"""

from __future__ import annotations

import dataclasses
import zlib

import numpy as np

from agents.llm.base import Request
from agents.planners import Decision, LLMPlanner, clean_message, split_thought
from jaxworld.trace import Choice, DecisionRecord, Message
from jaxworld.trace import Command as TracedCommand
from jaxworld import types as T
from jaxworld.messages import decode
from jaxworld.text import parse as P
from jaxworld.text.host import MSG_COUNT, Episode, HostBatch, no_gc_pauses
from jaxworld.text.menu import Command, Option, build_menu_with_lines, option_text
from jaxworld.text.render import received_messages, render_body, with_lines

DEFAULT_ACTIONS = {"explore": Command(T.Skill.EXPLORE), "wait": Command(T.Skill.WAIT),
                   "transport": Command(T.Skill.TRANSPORT)}
SKILL_NAMES = {int(k): k.name.lower() for k in T.Skill}
OUTCOME_NAMES = {int(k): k.name.lower() for k in T.Outcome}


def decision_seed(*parts) -> int:
    """The seed of one request: a function of (run seed, episode, agent, decision index) only, so that an
    answer does not depend on the batch or on a resumed run."""
    return zlib.crc32("/".join(str(p) for p in parts).encode()) & 0x7FFFFFFF


def traced_command(cmd: Command) -> TracedCommand:
    name = SKILL_NAMES.get(int(cmd.skill), "invalid")
    return TracedCommand(name, int(cmd.arg0), int(cmd.arg1), cmd.text)


def choice_of(ep: Episode, a: int, cmd: Command, menu: list[Option] | None, explore_status: bool = False) -> Choice:
    """The option a command takes on `menu` (its letter and text), or its text in the menu's words when
    the menu does not list it (a fallback, a message written as the action, a JAX seat without a menu)."""
    if menu is not None:
        for o in menu:
            if o.command == cmd:
                return Choice(o.letter, o.text, traced_command(cmd))
    return Choice(None, option_text(ep, a, cmd, explore_status), traced_command(cmd))


@dataclasses.dataclass(slots=True)
class Pending:
    """One LLM decision on its way through the stages: prompt -> message -> action -> parse -> command."""

    row: int  # batch row of the episode
    agent: int
    planner: LLMPlanner
    ep: Episode
    body: str  # what the prompt says before its menu (the same after a message stage)
    menu: list[Option]
    lines: str
    staged: bool  # the decision starts with a message request
    decision: Decision
    message_raw: str | None = None
    answer: str | None = None
    thought: str = ""
    status: str | None = None
    command: Command | None = None
    option: Option | None = None  # the option the answer was parsed to
    reasks: int = 0
    fallback: bool = False
    tokens: int = 0
    request: Request | None = None  # the action request (re-asks reseed it)


class RoundTruth:
    """What the simulator knows at each decision of a host batch (`truth(e, a)`): the agent's room, how many
    targets it carries (container contents included), how many are delivered, and how many rooms it has
    fully explored; plus each episode's frame and each agent's last outcome."""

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


class Decider:
    """Runs a round's decisions for the LLM seats (`planners`: agent seat -> planner) and traces the JAX
    seats' decisions too. `seat_of(agent)` maps an agent to its seat; `ask(seat, requests)` sends a
    batch of requests to that seat's backend and returns the responses."""

    def __init__(self, planners: dict[int, LLMPlanner], seat_names: list[str], seat_of, ask, params: T.Params,
                 style: str, seed: int, reask: int, default_action: str, trace_prompts: bool,
                 trace_jax_prompts: bool, explore_status: bool = False):
        self.planners, self.seat_names, self.seat_of, self._ask = planners, seat_names, seat_of, ask
        self.params, self.style, self.seed, self.reask = params, style, seed, reask
        self.explore_status = explore_status
        self.default = DEFAULT_ACTIONS[default_action]
        self.trace_prompts, self.trace_jax_prompts = trace_prompts, trace_jax_prompts

    # -- JAX seats
    def record_jax(self, host: HostBatch, pairs: list[tuple[int, int]], jax_act, traces, truth: RoundTruth) -> None:
        """Trace the decisions of JAX seats, so that every agent's history is complete."""
        host.prefetch({e for e, _ in pairs})  # all rows at once (one by one costs far more)
        for e, a in pairs:
            tr = traces[e]
            tr.close_previous(a, OUTCOME_NAMES[truth.outcome[e][a]])
            ep = host.episode(e)
            skill = int(jax_act.skill[e, a])
            text = decode(jax_act.msg[e, a], int(jax_act.msg_len[e, a])) if skill == T.Skill.SEND_MESSAGE else ""
            cmd = Command(skill, int(jax_act.arg0[e, a]), int(jax_act.arg1[e, a]), text)
            menu = prompt = lines = None
            if self.trace_jax_prompts:  # observations for behaviour cloning and the law pipeline
                # A JAX seat can talk, so its menu offers the open message, as an LLM seat's that can talk
                # does: a model cloned from these prompts then never meets a menu line it was not trained
                # on (without it, every evaluation prompt ended in a line no training prompt had).
                menu, lines = build_menu_with_lines(ep, a, allow_message=True, explore_status=self.explore_status)
                prompt = with_lines(render_body(ep, a, self.params, self.style), lines)
            tr.add(DecisionRecord(
                agent=a, index=tr.count[a], frame=truth.frame[e], planner=self.seat_names[self.seat_of(a)],
                choice=choice_of(ep, a, cmd, menu, self.explore_status), menu_lines=lines,
                prompt=prompt, received=self._received(ep, a, tr), truth=truth(e, a)))

    # -- LLM seats
    def decide(self, host: HostBatch, pairs: list[tuple[int, int]], traces, truth: RoundTruth) -> tuple[dict, int]:
        """Commands of the deciding LLM seats, {(row, agent): Command}, and the tokens used."""
        if not pairs:
            return {}, 0
        pending = self._prompts(host, pairs, traces)
        tokens = self._message_stage(pending)
        tokens += self._action_stage(pending)
        tokens += self._parse_stage(pending)
        commands = {}
        for p in pending:
            tr = traces[p.row]
            tr.close_previous(p.agent, OUTCOME_NAMES[truth.outcome[p.row][p.agent]])
            commands[p.row, p.agent] = p.command
            tr.parse_failures += int(p.fallback) + p.reasks
            tr.tokens += p.tokens
            tr.llm_calls += 1 + (p.message_raw is not None) + p.reasks
            # (positional: one record per decision, built in the hot loop)
            tr.add(DecisionRecord(
                p.agent, p.decision.index, truth.frame[p.row], self.seat_names[self.seat_of(p.agent)],
                self._choice(p), p.lines, p.decision.observation if self.trace_prompts else None, p.thought,
                p.answer, p.message_raw, self._received(p.ep, p.agent, tr), p.status, p.reasks, p.fallback,
                None, truth(p.row, p.agent)))
        return commands, tokens

    def _prompts(self, host: HostBatch, pairs, traces) -> list[Pending]:
        """Each deciding pair's menu, prompt body and first Decision: menus first, then texts (each pass
        keeps its own code and memos warm)."""
        with no_gc_pauses():
            host.prefetch({e for e, _ in pairs})
            pending = []
            for e, a in pairs:
                ep = host.episode(e)
                planner = self.planners[self.seat_of(a)]
                staged = planner.has_message_stage(traces[e].count[a])
                # Without a message stage the final menu is known now: render once.
                menu, lines = build_menu_with_lines(ep, a, allow_message=not staged and planner.menu_has_message(),
                                                    explore_status=self.explore_status)
                pending.append(Pending(e, a, planner, ep, "", menu, lines, staged, None))
            for p in pending:
                tr = traces[p.row]
                index = tr.count[p.agent]
                p.body = render_body(p.ep, p.agent, self.params, self.style)
                p.decision = Decision(tr.episode_id, p.agent, index, with_lines(p.body, p.lines),
                                      decision_seed(self.seed, tr.episode_id, p.agent, index))
        return pending

    def _send(self, items: list[tuple[Pending, Request]], field: str) -> int:
        """Send requests grouped by seat (one batch per backend); store the answers in `field`."""
        by_seat: dict[int, list[tuple[Pending, Request]]] = {}
        for p, r in items:
            by_seat.setdefault(self.seat_of(p.agent), []).append((p, r))
        tokens = 0
        for seat, group in by_seat.items():
            for (p, _), resp in zip(group, self._ask(seat, [r for _, r in group])):
                setattr(p, field, resp.text)
                used = resp.prompt_tokens + resp.completion_tokens
                p.tokens += used
                tokens += used
        return tokens

    def _message_stage(self, pending: list[Pending]) -> int:
        """Messages first (CoELA's communication module, RoCo's opening dialogue)."""
        items = [(p, p.planner.message_request(p.decision)) for p in pending]
        return self._send([(p, r) for p, r in items if r is not None], "message_raw")

    def _action_stage(self, pending: list[Pending]) -> int:
        """The action, for everyone whose message is not the action itself."""
        items = []
        for p in pending:
            d = p.decision
            if p.planner.message_is_action(d):  # RoCo's dialogue: the message is the action
                text = clean_message(p.message_raw or "")
                p.command = Command(T.Skill.SEND_MESSAGE, text=text) if text else DEFAULT_ACTIONS["wait"]
                p.status, p.answer = ("ok" if text else "empty_message"), p.message_raw or ""
                continue
            if p.staged:  # the menu now offers the written message (or none)
                msg = clean_message(p.message_raw or "")
                allow = p.planner.menu_has_message(d) or bool(msg)
                p.menu, p.lines = build_menu_with_lines(p.ep, p.agent, allow_message=allow, message=msg or None,
                                                        explore_status=self.explore_status)
                p.decision = dataclasses.replace(d, observation=with_lines(p.body, p.lines))
            p.request = p.planner.action_request(p.decision, p.menu)
            items.append((p, p.request))
        return self._send(items, "answer")

    def _parse_stage(self, pending: list[Pending]) -> int:
        """Parse; re-ask the failures (`reask` times, reseeded), then fall back to the default action."""
        tokens = 0
        todo = [p for p in pending if p.command is None]
        for attempt in range(self.reask + 1):
            retry = []
            for p in todo:
                thought, action_text = split_thought(p.answer)
                result = P.parse(p.menu, action_text)
                p.thought, p.status = thought, result.status.value
                if result.ok:
                    p.command, p.option = result.command, result.option
                elif attempt < self.reask:
                    p.request = dataclasses.replace(p.request, seed=(p.request.seed or 0) + 7919 * (attempt + 1))
                    p.reasks += 1
                    retry.append(p)
                else:
                    p.command, p.fallback = self.default, True
            if not retry:
                break
            tokens += self._send([(p, p.request) for p in retry], "answer")
            todo = retry
        return tokens

    def _choice(self, p: Pending) -> Choice:
        o = p.option
        if o is not None and not o.open_message:
            return Choice(o.letter, o.text, traced_command(p.command))
        return choice_of(p.ep, p.agent, p.command, p.menu, self.explore_status)

    def _received(self, ep: Episode, a: int, tr) -> tuple[Message, ...]:
        """Messages agent a received since its previous decision (each message once)."""
        if not ep.record(a)[MSG_COUNT]:
            return ()
        seen = tr.heard[a]
        new = received_messages(ep, a, self.params, seen)
        seen.update(n for n, _, _, _ in new)
        return tuple(Message(s, f, text) for _, s, f, text in new)

