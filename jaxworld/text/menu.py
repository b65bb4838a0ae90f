"""The lettered menu of skills an agent can choose now; each entry maps to exactly one skill command."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from jaxworld import messages
from jaxworld import types as T

MESSAGE_PREFIX = "send a message:"


class Command(NamedTuple):
    """A skill command for one agent. `text` is the message of a send-message command."""

    skill: int
    arg0: int = 0
    arg1: int = 0
    text: str = ""


class Option(NamedTuple):
    """One menu entry. (NamedTuples: menus are built for every decision, so construction is hot.)"""

    letter: str
    text: str
    command: Command
    mentions: tuple[str, ...] = ()  # the `<name> (id)` strings the option names
    open_message: bool = False  # a send-message entry whose text the answer must supply

    def line(self) -> str:
        return f"{self.letter}. {self.text}"


def _letter(i: int) -> str:
    s, i = "", i + 1
    while i:
        i, r = divmod(i - 1, 26)
        s = chr(65 + r) + s
    return s


_LETTERS = [_letter(i) for i in range(128)]


def letters(n: int) -> list[str]:
    """A, B, ..., Z, AA, AB, ... (menus rarely pass Z)."""
    return _LETTERS[:n] if n <= len(_LETTERS) else [_letter(i) for i in range(n)]


def room_label(ep: dict, r: int) -> str:
    return ep["room_labels"][r]


def object_label(ep: dict, o: int) -> str:
    return ep["obj_labels"][o]


_EXPLORE = Command(T.Skill.EXPLORE)
_TRANSPORT = ("transport objects I'm holding to the bed", Command(T.Skill.TRANSPORT), (), False)
_OPEN_MESSAGE = (f"{MESSAGE_PREFIX} <your message>", Command(T.Skill.SEND_MESSAGE), (), True)


def build_menu(ep: dict, a: int, allow_message: bool = True, message: str | None = None) -> list[Option]:
    """Options for agent `a` of one host episode (see HostBatch.episode), in a fixed order:
    rooms, explore, targets, containers, put-in, transport, message.

    `message`: the text of the send-message option (CoELA writes it first); None leaves the option open,
    so that the answer itself carries the text (`send a message: ...`).
    """
    rooms, labels = ep["room_labels"], ep["obj_labels"]
    here = ep["agent_room"][a]
    entries = [(f"go to {rooms[r]}", Command(T.Skill.GO_TO, r), (rooms[r],), False)
               for r, valid in enumerate(ep["room_valid"]) if valid and r != here]
    entries.append((f"explore current room {rooms[here]}", _EXPLORE, (), False))
    hands = ep["hands"][a]
    free = hands.count(-1)
    is_cont = ep["obj_is_container"]
    if free:
        known, state, valid = ep["mem_known"][a], ep["mem_state"][a], ep["obj_valid"]
        lying = [o for o, k in enumerate(known) if k and valid[o] and state[o] == T.MemState.ON_FLOOR]
        entries += [(f"go grasp target object {labels[o]}", Command(T.Skill.GRASP_TARGET, o), (labels[o],), False)
                    for o in lying if not is_cont[o]]
        entries += [(f"go grasp container {labels[o]}", Command(T.Skill.GRASP_CONTAINER, o), (labels[o],), False)
                    for o in lying if is_cont[o]]
    if free < 2:
        held_targets = [h for h in hands if h >= 0 and not is_cont[h]]
        for c in (h for h in hands if h >= 0 and is_cont[h]):
            if ep["obj_in"].count(c) < T.CONTAINER_CAPACITY:
                for t in held_targets:
                    lt, lc = labels[t], labels[c]
                    entries.append((f"put {lt} into the container {lc}", Command(T.Skill.PUT_IN, t, c), (lt, lc), False))
        entries.append(_TRANSPORT)
    if allow_message:
        if message is None:
            entries.append(_OPEN_MESSAGE)
        else:
            entries.append((f"{MESSAGE_PREFIX} {message}", Command(T.Skill.SEND_MESSAGE, text=message), (), False))
    return [Option(letter, *entry) for letter, entry in zip(letters(len(entries)), entries)]


def command_arrays(commands: dict[tuple[int, ...], Command], shape: tuple[int, ...], params: T.Params) -> T.Action:
    """Commands keyed by index into `shape` ((agent,) or (episode, agent)) -> an Action of numpy arrays
    (jitted steps take them as they are). Missing entries are skill 0, which only agents that are not
    deciding should get."""
    skill = np.zeros(shape, np.int32)
    arg0 = np.zeros(shape, np.int32)
    arg1 = np.zeros(shape, np.int32)
    msg = np.zeros(shape + (params.message_len,), np.uint8)
    length = np.zeros(shape, np.int32)
    for k, c in commands.items():
        skill[k], arg0[k], arg1[k] = c.skill, c.arg0, c.arg1
        if c.text:
            enc = messages.encode(c.text, params.message_len)
            msg[k], length[k] = enc.data, enc.length
    return T.Action(skill, arg0, arg1, msg, length)
