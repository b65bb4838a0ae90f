"""The lettered menu of skills an agent can choose now; each entry maps to exactly one skill command."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from jaxworld import messages
from jaxworld import types as T
from jaxworld.text.host import (BITS, HAND0, HAND1, HERE, INSIDE0, INSIDE1, LYING_CONTAINERS, LYING_TARGETS, STATUS,
                                StaticText)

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
        """The option as the menu shows it (menu_lines writes this format inline)."""
        return f"{self.letter}. {self.text}"


def menu_lines(menu: list[Option]) -> str:
    """The menu as a prompt shows it: one `A. ...` line per option (Option.line, inlined)."""
    return "\n".join([f"{o.letter}. {o.text}" for o in menu])


def _letter(i: int) -> str:
    s, i = "", i + 1
    while i:
        i, r = divmod(i - 1, 26)
        s = chr(65 + r) + s
    return s


_LETTERS = [_letter(i) for i in range(128)]  # menus are far shorter: rooms + objects + 3 at most


def letters(n: int) -> list[str]:
    """A, B, ..., Z, AA, AB, ... (menus rarely pass Z)."""
    return _LETTERS[:n] if n <= len(_LETTERS) else [_letter(i) for i in range(n)]


_TRANSPORT = ("transport objects I'm holding to the bed", Command(T.Skill.TRANSPORT), (), False)
_OPEN_MESSAGE = (f"{MESSAGE_PREFIX} <your message>", Command(T.Skill.SEND_MESSAGE), (), True)
_EXPLORE = Command(T.Skill.EXPLORE)


# What an option says and does, without its letter: (text, command, mentions, open_message), memoised per
# episode (StaticText.memos) and keyed by the object or room it names.
def _go_to(st: StaticText, r: int) -> tuple:
    room = st.room_labels[r]
    return f"go to {room}", Command(T.Skill.GO_TO, r), (room,), False


def _explore(st: StaticText, r: int) -> tuple:
    return f"explore current room {st.room_labels[r]}", _EXPLORE, (), False


# How the explore option names its room's status with `explore_status` (the words of the full style).
EXPLORE_STATUS = {T.RoomStatus.NONE: "not explored", T.RoomStatus.PART: "partly explored",
                  T.RoomStatus.ALL: "fully explored"}


def _explore_with_status(st: StaticText, key: tuple[int, int]) -> tuple:
    r, status = key
    return f"explore current room {st.room_labels[r]}, {EXPLORE_STATUS[status]}", _EXPLORE, (), False


def _grasp_target(st: StaticText, o: int) -> tuple:
    label = st.obj_labels[o]
    return f"go grasp target object {label}", Command(T.Skill.GRASP_TARGET, o), (label,), False


def _grasp_container(st: StaticText, o: int) -> tuple:
    label = st.obj_labels[o]
    return f"go grasp container {label}", Command(T.Skill.GRASP_CONTAINER, o), (label,), False


def _put_in(st: StaticText, key: tuple[int, int]) -> tuple:
    target, container = key
    lt, lc = st.obj_labels[target], st.obj_labels[container]
    return f"put {lt} into the container {lc}", Command(T.Skill.PUT_IN, target, container), (lt, lc), False


def _letter_at(i: int) -> str:
    return _LETTERS[i] if i < len(_LETTERS) else _letter(i)


_new = tuple.__new__  # skips Option's generated __new__ (menus are built for every decision)


def _options(start: int, entries: list[tuple]) -> tuple[tuple[Option, ...], str]:
    """Options lettered from position `start`, one per (text, command, mentions, open_message) entry, and
    their lines as a prompt shows them."""
    end = start + len(entries)
    letters = _LETTERS[start:end] if end <= len(_LETTERS) else [_letter(i) for i in range(start, end)]
    options = tuple([_new(Option, (letter, text, command, mentions, open_message))
                     for letter, (text, command, mentions, open_message) in zip(letters, entries)])
    return options, menu_lines(options)


# Blocks of options with their lines, memoised per episode under exactly what they depend on (their first
# position included, for the letters): the same objects serve every round and every agent whose menu has
# that block there, so that a menu costs a few look-ups and allocates almost nothing, and its lines are a
# join of a few strings instead of a format per option. A block built anew takes its entries from the
# memos above rather than building every option afresh.
def _room_block(st: StaticText, here: int) -> tuple[tuple[Option, ...], str]:
    """Go to every other room, then explore this one: always the head of the menu (letters from A)."""
    return _rooms_then(st, here, st.memos[_explore][here])


def _room_block_with_status(st: StaticText, key: tuple[int, int]) -> tuple[tuple[Option, ...], str]:
    """_room_block, its explore option naming the room's status (`key`: the room, its status)."""
    return _rooms_then(st, key[0], st.memos[_explore_with_status][key])


def _rooms_then(st: StaticText, here: int, explore: tuple) -> tuple[tuple[Option, ...], str]:
    go_to = st.memos[_go_to]
    return _options(0, [go_to[r] for r in st.valid_rooms if r != here] + [explore])


def _grasp_block(st: StaticText, key: tuple[int, int, int]) -> tuple[tuple[Option, ...], str]:
    """Grasp the known targets, then the known containers, lying on the floor (bit masks), from `start`."""
    start, targets, containers = key
    target, container = st.memos[_grasp_target], st.memos[_grasp_container]
    return _options(start, [target[o] for o in BITS[targets]] + [container[o] for o in BITS[containers]])


def _hold_block(st: StaticText, key: tuple[int, int, int, bool, bool]) -> tuple[tuple[Option, ...], str]:
    """Put each held target into each held container with room left (`fits`), then transport."""
    start, hands, fits = key[0], key[1:3], key[3:5]
    is_cont = st.container_mask
    held_targets = [h for h in hands if h >= 0 and not is_cont >> h & 1]
    put_in = st.memos[_put_in]
    entries = [put_in[t, c] for c, fit in zip(hands, fits) if c >= 0 and is_cont >> c & 1 and fit
               for t in held_targets]
    return _options(start, entries + [_TRANSPORT])


def _open_message(st: StaticText, pos: int) -> Option:
    return Option(_letter_at(pos), *_OPEN_MESSAGE)


def option_text(ep: dict, a: int, cmd: Command, explore_status: bool = False) -> str:
    """A command in the menu's words, as agent `a`'s menu would write it now (whether or not it lists it):
    explore names the agent's room (and its status, with `explore_status`), a message carries its text;
    arguments that name nothing are said so."""
    st = ep["static"]
    skill, arg0, arg1 = int(cmd.skill), int(cmd.arg0), int(cmd.arg1)
    room_ok = 0 <= arg0 < T.MAX_ROOMS and st.room_valid[arg0]
    obj_ok = [0 <= x < T.NUM_OBJECTS for x in (arg0, arg1)]
    if skill == T.Skill.GO_TO:
        return st.memos[_go_to][arg0][0] if room_ok else f"go to room #{arg0}"
    if skill == T.Skill.EXPLORE:
        here = ep.record(a)[HERE]
        if explore_status:
            return st.memos[_explore_with_status][here, ep.record(a)[STATUS + here]][0]
        return st.memos[_explore][here][0]
    if skill == T.Skill.GRASP_TARGET:
        return st.memos[_grasp_target][arg0][0] if obj_ok[0] else f"go grasp target object #{arg0}"
    if skill == T.Skill.GRASP_CONTAINER:
        return st.memos[_grasp_container][arg0][0] if obj_ok[0] else f"go grasp container #{arg0}"
    if skill == T.Skill.PUT_IN:
        return st.memos[_put_in][arg0, arg1][0] if all(obj_ok) else f"put object #{arg0} into container #{arg1}"
    if skill == T.Skill.TRANSPORT:
        return _TRANSPORT[0]
    if skill == T.Skill.SEND_MESSAGE:
        return f"{MESSAGE_PREFIX} {cmd.text}"
    if skill == T.Skill.WAIT:
        return "wait"
    return "an invalid action"


def build_menu(ep: dict, a: int, allow_message: bool = True, message: str | None = None,
               explore_status: bool = False) -> list[Option]:
    """Options for agent `a` of one host episode (see HostBatch.episode), in a fixed order:
    rooms, explore, targets, containers, put-in, transport, message.

    `message`: the text of the send-message option (CoELA writes it first); None leaves the option open,
    so that the answer itself carries the text (`send a message: ...`). `explore_status`: the explore
    option also names the room's status (`explore current room <Kitchen> (5000), fully explored`).
    """
    return build_menu_with_lines(ep, a, allow_message, message, explore_status)[0]


def build_menu_with_lines(ep: dict, a: int, allow_message: bool = True, message: str | None = None,
                          explore_status: bool = False) -> tuple[list[Option], str]:
    """build_menu, and the menu's lines as the prompt shows them (`A. ...` one per line; see
    render.render_body for a prompt without them)."""
    st = ep["static"]
    memos = st.memos
    rec = ep.record(a)
    here, hand0, hand1, inside0, inside1 = rec[HERE], rec[HAND0], rec[HAND1], rec[INSIDE0], rec[INSIDE1]
    targets, containers = rec[LYING_TARGETS], rec[LYING_CONTAINERS]
    if explore_status:
        options, lines = memos[_room_block_with_status][here, rec[STATUS + here]]
    else:
        options, lines = memos[_room_block][here]
    menu, texts = list(options), [lines]
    free = (hand0 == -1) + (hand1 == -1)
    if free:
        options, lines = memos[_grasp_block][len(menu), targets, containers]
        if options:
            menu += options
            texts.append(lines)
    if free < 2:
        cap = T.CONTAINER_CAPACITY
        options, lines = memos[_hold_block][len(menu), hand0, hand1, inside0.bit_count() < cap,
                                            inside1.bit_count() < cap]
        menu += options
        texts.append(lines)
    if allow_message:
        if message is None:
            option = memos[_open_message][len(menu)]
        else:
            option = Option(_letter_at(len(menu)), f"{MESSAGE_PREFIX} {message}", Command(T.Skill.SEND_MESSAGE, text=message))
        menu.append(option)
        texts.append(option.line())
    return menu, "\n".join(texts)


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
