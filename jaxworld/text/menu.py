"""The lettered menu of skills an agent can choose now; each entry maps to exactly one skill command."""

from __future__ import annotations

import dataclasses

from jaxworld import types as T

MESSAGE_PREFIX = "send a message:"


@dataclasses.dataclass(frozen=True)
class Command:
    """A skill command for one agent. `text` is the message of a send-message command."""

    skill: int
    arg0: int = 0
    arg1: int = 0
    text: str = ""


@dataclasses.dataclass(frozen=True)
class Option:
    letter: str
    text: str
    command: Command
    mentions: tuple[str, ...] = ()  # the `<name> (id)` strings the option names
    open_message: bool = False  # a send-message entry whose text the answer must supply

    def line(self) -> str:
        return f"{self.letter}. {self.text}"


def letters(n: int) -> list[str]:
    """A, B, ..., Z, AA, AB, ... (menus rarely pass Z)."""
    out = []
    for i in range(n):
        s, i = "", i + 1
        while i:
            i, r = divmod(i - 1, 26)
            s = chr(65 + r) + s
        out.append(s)
    return out


def room_label(ep: dict, r: int) -> str:
    return f"<{T.ROOM_TYPES[ep['room_type'][r]]}> ({1000 * (r + 1)})"


def object_label(ep: dict, o: int) -> str:
    return f"<{T.OBJECT_NAMES[ep['obj_name'][o]]}> ({ep['obj_id'][o]})"


def build_menu(ep: dict, a: int, allow_message: bool = True, message: str | None = None) -> list[Option]:
    """Options for agent `a` of one host episode (see HostBatch.episode), in a fixed order:
    rooms, explore, targets, containers, put-in, transport, message.

    `message`: the text of the send-message option (CoELA writes it first); None leaves the option open,
    so that the answer itself carries the text (`send a message: ...`).
    """
    entries: list[tuple[str, Command, tuple[str, ...], bool]] = []
    here = ep["agent_room"][a]
    for r, valid in enumerate(ep["room_valid"]):
        if valid and r != here:
            label = room_label(ep, r)
            entries.append((f"go to {label}", Command(T.Skill.GO_TO, r), (label,), False))
    entries.append(("explore current room " + room_label(ep, here), Command(T.Skill.EXPLORE), (), False))
    hands = ep["hands"][a]
    free = hands.count(-1)
    known, state, is_cont = ep["mem_known"][a], ep["mem_state"][a], ep["obj_is_container"]
    if free:
        for want, kind in ((False, "target object"), (True, "container")):
            skill = T.Skill.GRASP_CONTAINER if want else T.Skill.GRASP_TARGET
            for o, k in enumerate(known):
                if k and ep["obj_valid"][o] and is_cont[o] == want and state[o] == T.MemState.ON_FLOOR:
                    label = object_label(ep, o)
                    entries.append((f"go grasp {kind} {label}", Command(skill, o), (label,), False))
    held_targets = [h for h in hands if h >= 0 and not is_cont[h]]
    for c in (h for h in hands if h >= 0 and is_cont[h]):
        if ep["obj_in"].count(c) < T.CONTAINER_CAPACITY:
            for t in held_targets:
                lt, lc = object_label(ep, t), object_label(ep, c)
                entries.append((f"put {lt} into the container {lc}", Command(T.Skill.PUT_IN, t, c), (lt, lc), False))
    if free < 2:
        entries.append(("transport objects I'm holding to the bed", Command(T.Skill.TRANSPORT), (), False))
    if allow_message:
        if message is None:
            entries.append((f"{MESSAGE_PREFIX} <your message>", Command(T.Skill.SEND_MESSAGE), (), True))
        else:
            entries.append((f"{MESSAGE_PREFIX} {message}", Command(T.Skill.SEND_MESSAGE, text=message), (), False))
    return [
        Option(letter, text, cmd, mentions, open_msg)
        for letter, (text, cmd, mentions, open_msg) in zip(letters(len(entries)), entries)
    ]
