"""The lettered menu of skills an agent can choose now; each entry maps to exactly one skill command."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from jaxworld import messages
from jaxworld import types as T
from jaxworld.text.host import BITS, StaticText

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
        """The option as the menu shows it (render writes this format inline; tests compare both)."""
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


def _option(st: StaticText, key: tuple[int, int, int, int]) -> Option:
    """The option at menu position `pos` for one command of this episode (every option but a written message)."""
    pos, skill, arg0, arg1 = key
    rooms, labels = st.room_labels, st.obj_labels
    if skill == T.Skill.GO_TO:
        entry = (f"go to {rooms[arg0]}", Command(T.Skill.GO_TO, arg0), (rooms[arg0],), False)
    elif skill == T.Skill.EXPLORE:
        entry = (f"explore current room {rooms[arg0]}", _EXPLORE, (), False)
    elif skill == T.Skill.GRASP_TARGET:
        entry = (f"go grasp target object {labels[arg0]}", Command(T.Skill.GRASP_TARGET, arg0), (labels[arg0],), False)
    elif skill == T.Skill.GRASP_CONTAINER:
        entry = (f"go grasp container {labels[arg0]}", Command(T.Skill.GRASP_CONTAINER, arg0), (labels[arg0],), False)
    elif skill == T.Skill.PUT_IN:
        lt, lc = labels[arg0], labels[arg1]
        entry = (f"put {lt} into the container {lc}", Command(T.Skill.PUT_IN, arg0, arg1), (lt, lc), False)
    elif skill == T.Skill.TRANSPORT:
        entry = _TRANSPORT
    else:  # the open send-message option
        entry = _OPEN_MESSAGE
    return Option(_letter_at(pos), *entry)


def _letter_at(i: int) -> str:
    return _LETTERS[i] if i < len(_LETTERS) else _letter(i)


# Blocks of options, memoised per episode (StaticText.memos), as are the options themselves: the same
# objects serve every round and every agent whose menu has that block at that position, so that a menu
# costs a few look-ups and allocates almost nothing.
def _block(st: StaticText, start: int, commands) -> tuple[Option, ...]:
    option = st.memos[_option]
    return tuple([option[pos, skill, arg0, arg1] for pos, (skill, arg0, arg1) in enumerate(commands, start)])


def _room_block(st: StaticText, here: int) -> tuple[Option, ...]:
    """Go to every other room, then explore this one: always the head of the menu (letters from A)."""
    return _block(st, 0, [(T.Skill.GO_TO, r, 0) for r in st.valid_rooms if r != here] + [(T.Skill.EXPLORE, here, 0)])


def _grasp_block(st: StaticText, key: tuple[int, int, int]) -> tuple[Option, ...]:
    """Grasp the known targets, then the known containers, lying on the floor (bit masks), from `start`."""
    start, targets, containers = key
    return _block(st, start, [(T.Skill.GRASP_TARGET, o, 0) for o in BITS[targets]]
                  + [(T.Skill.GRASP_CONTAINER, o, 0) for o in BITS[containers]])


def _hold_block(st: StaticText, key: tuple[int, int, int, bool, bool]) -> tuple[Option, ...]:
    """Put each held target into each held container with room left (`fits`), then transport."""
    start, hands, fits = key[0], key[1:3], key[3:5]
    is_cont = st.container_mask
    held_targets = [h for h in hands if h >= 0 and not is_cont >> h & 1]
    commands = [(T.Skill.PUT_IN, t, c) for c, fit in zip(hands, fits) if c >= 0 and is_cont >> c & 1 and fit
                for t in held_targets]
    return _block(st, start, commands + [(T.Skill.TRANSPORT, 0, 0)])


def build_menu(ep: dict, a: int, allow_message: bool = True, message: str | None = None) -> list[Option]:
    """Options for agent `a` of one host episode (see HostBatch.episode), in a fixed order:
    rooms, explore, targets, containers, put-in, transport, message.

    `message`: the text of the send-message option (CoELA writes it first); None leaves the option open,
    so that the answer itself carries the text (`send a message: ...`).
    """
    st = ep["static"]
    memos = st.memos
    here, _, _, hand0, hand1, inside0, inside1, targets, containers = ep.record(a)[:9]  # host.HEAD
    menu = list(memos[_room_block][here])
    free = (hand0 == -1) + (hand1 == -1)
    if free:
        menu += memos[_grasp_block][len(menu), targets, containers]
    if free < 2:
        cap = T.CONTAINER_CAPACITY
        menu += memos[_hold_block][len(menu), hand0, hand1, inside0.bit_count() < cap, inside1.bit_count() < cap]
    if allow_message:
        if message is None:
            menu.append(memos[_option][len(menu), T.Skill.SEND_MESSAGE, 0, 0])
        else:
            menu.append(Option(_letter_at(len(menu)), f"{MESSAGE_PREFIX} {message}",
                               Command(T.Skill.SEND_MESSAGE, text=message)))
    return menu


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
