"""Text observations of one agent, in two styles: `full` (natural language) and `compact` (terse).

Everything said comes from the agent's own memory, hands and inbox, never from hidden state. Both styles
are pure functions of a host episode (see :class:`jaxworld.text.host.HostBatch`) and the agent index. They
read the agent's record (host.agent_records: object sets are bit masks computed with numpy for the
whole batch), so that no sentence loops over all objects.
"""

from __future__ import annotations

from jaxworld import types as T
from jaxworld.messages import decode
from jaxworld.text.host import (BITS, DELIVERED, FOUND, FRAME, HAND0, HERE, HIST, MSG_COUNT, N_HIST, SEEN, STATUS,
                                StaticText)
from jaxworld.text.menu import EXPLORE_STATUS, Option, menu_lines

STYLES = ("full", "compact")
DIALOGUE_LAST = 8

_STATUS_FULL = EXPLORE_STATUS  # the full style's words, which the explore option's status uses too
_STATUS_COMPACT = {T.RoomStatus.NONE: "none", T.RoomStatus.PART: "part", T.RoomStatus.ALL: "all"}
_FIXED_TEXT = {
    T.Skill.EXPLORE: "explore current room",
    T.Skill.TRANSPORT: "transport objects I'm holding to the bed",
    T.Skill.SEND_MESSAGE: "send a message",
    T.Skill.WAIT: "wait",
}
_OUTCOME_FULL = {int(k): v for k, v in T.OUTCOME_TEXT.items()}
_OUTCOME_SHORT = {int(o): o.name.lower() for o in T.Outcome}


def _safe_label(st: StaticText, kind: str, index: int) -> str:
    if kind == "room":
        return st.room_labels[index] if 0 <= index < T.MAX_ROOMS and st.room_valid[index] else f"room #{index}"
    return st.obj_labels[index] if 0 <= index < T.NUM_OBJECTS else f"object #{index}"


def _command_text(st: StaticText, skill: int, arg0: int, arg1: int) -> str:
    fixed = _FIXED_TEXT.get(skill)
    if fixed is not None:
        return fixed
    if skill == T.Skill.GO_TO:
        return "go to " + _safe_label(st, "room", arg0)
    if skill == T.Skill.GRASP_TARGET:
        return "go grasp target object " + _safe_label(st, "obj", arg0)
    if skill == T.Skill.GRASP_CONTAINER:
        return "go grasp container " + _safe_label(st, "obj", arg0)
    if skill == T.Skill.PUT_IN:
        return f"put {_safe_label(st, 'obj', arg0)} into the container {_safe_label(st, 'obj', arg1)}"
    return "an invalid action"


def _one_arg_texts(st: StaticText) -> dict[int, list[str]]:
    """{skill: [text of the command with arg0 = i]} for the skills whose text ignores arg1 and for every
    in-range arg0: built once per episode with _command_text, so a look-up says exactly the same."""
    out = {int(skill): [_command_text(st, skill, i, 0) for i in range(n)]
           for skill, n in ((T.Skill.GO_TO, T.MAX_ROOMS), (T.Skill.GRASP_TARGET, T.NUM_OBJECTS),
                            (T.Skill.GRASP_CONTAINER, T.NUM_OBJECTS))}
    out.update({int(skill): [text] * T.NUM_OBJECTS for skill, text in _FIXED_TEXT.items()})
    return out


def _fill_one_arg_texts(st: StaticText) -> dict[int, list[str]]:
    st.one_arg_texts = _one_arg_texts(st)
    return st.one_arg_texts


def _action_text(st: StaticText, skill: int, arg0: int, arg1: int) -> str:
    texts = st.one_arg_texts or _fill_one_arg_texts(st)
    table = texts.get(skill)
    if table is not None and 0 <= arg0 < len(table):
        return table[arg0]
    return _command_text(st, skill, arg0, arg1)


def action_text(ep: dict, skill: int, arg0: int, arg1: int) -> str:
    """A skill command in the menu's words."""
    return _action_text(ep["static"], skill, arg0, arg1)


def dialogue(ep: dict, a: int, params: T.Params, last: int = DIALOGUE_LAST) -> list[tuple[int, int, str]]:
    """(sender, frame, text) of the last messages agent a received or sent, oldest first."""
    count, cap = ep["msg_count"], params.message_capacity
    if not count:  # the common case: no message field is read (converted) at all
        return []
    out = []
    for n in range(max(0, count - cap), count):
        slot = n % cap
        if ep["msg_received"][a][slot] or ep["msg_sender"][slot] == a:
            out.append((ep["msg_sender"][slot], ep["msg_frame"][slot],
                        decode(ep["msg_bytes"][slot], ep["msg_len"][slot])))
    return out[-last:]


def received_messages(ep: dict, a: int, params: T.Params, skip=frozenset()) -> list[tuple[int, int, int, str]]:
    """(number, sender, frame, text) of the messages agent a has received and still holds, oldest first;
    `number` counts the episode's messages from 0, so it names a message across decisions. Messages whose
    number is in `skip` are left out (and not decoded)."""
    count, cap = ep["msg_count"], params.message_capacity
    out = []
    for n in range(max(0, count - cap), count):
        slot = n % cap
        if n not in skip and ep["msg_received"][a][slot] and ep["msg_sender"][slot] != a:
            out.append((n, ep["msg_sender"][slot], ep["msg_frame"][slot],
                        decode(ep["msg_bytes"][slot], ep["msg_len"][slot])))
    return out


def _history(st: StaticText, rec: list[int]) -> list[tuple[int, str, int]]:
    """(frame started, action text, outcome) of the last HISTORY_LEN skills in an agent record, oldest first."""
    return [(rec[i], _action_text(st, rec[i + 1], rec[i + 2], rec[i + 3]), rec[i + 4])
            for i in range(HIST, HIST + 5 * rec[N_HIST], 5)]


# Outcomes of object commands that fail before the agent touches anything: the command may name an object
# the agent has never seen (a JAX seat or a raw gymnasium command can), which its text must not reveal.
_UNTOUCHED = frozenset(int(o) for o in (T.Outcome.UNKNOWN_OBJECT, T.Outcome.NOT_HOLDING, T.Outcome.WRONG_KIND,
                                        T.Outcome.INVALID))
_OBJECT_SKILLS = frozenset(int(k) for k in (T.Skill.GRASP_TARGET, T.Skill.GRASP_CONTAINER, T.Skill.PUT_IN))
_UNSEEN_TEXT = {int(T.Skill.GRASP_TARGET): "go grasp target object <an object I have not seen>",
                int(T.Skill.GRASP_CONTAINER): "go grasp container <an object I have not seen>",
                int(T.Skill.PUT_IN): "put an object into a container I have not both seen"}


def _history_lines(st: StaticText, rec: list[int], full: bool, last: int, known=None) -> list[str]:
    """The last `last` entries of _history as lines of the full or the compact style; the hot loop of a
    prompt, so without the intermediate tuples and with f-strings (twice as fast as str.format).
    `known()`: the agent's known-object mask, asked for only when a failed object command needs it."""
    texts = st.one_arg_texts or _fill_one_arg_texts(st)
    end = HIST + 5 * rec[N_HIST]
    out = []
    for i in range(max(HIST, end - 5 * last), end, 5):
        skill, arg0 = rec[i + 1], rec[i + 2]
        table = texts.get(skill)
        text = table[arg0] if table is not None and 0 <= arg0 < len(table) else _command_text(st, skill, arg0, rec[i + 3])
        if known is not None and skill in _OBJECT_SKILLS and rec[i + 4] in _UNTOUCHED:
            mask = known()
            named = [arg0] if skill != T.Skill.PUT_IN else [arg0, rec[i + 3]]
            if any(not (0 <= o < len(mask)) or not mask[o] for o in named):
                text = _UNSEEN_TEXT[skill]
        if full:
            out.append(f"frame {rec[i]}: {text} ({_OUTCOME_FULL[rec[i + 4]]})")
        else:
            out.append(f"f{rec[i]} {text} ({_OUTCOME_SHORT[rec[i + 4]]})")
    return out


def previous_actions(ep: dict, a: int) -> list[tuple[int, str, int]]:
    """(frame started, action text, outcome) of agent a's last HISTORY_LEN skills, oldest first."""
    return _history(ep["static"], ep.record(a))


def _name(a):
    return T.AGENT_NAMES[a]


def _labels(st: StaticText, mask: int) -> list[str]:
    """Labels of the objects in a bit mask of the record, in object order."""
    labels = st.obj_labels
    return [labels[o] for o in BITS[mask]]


def _held(st: StaticText, rec: list[int]) -> list[tuple[str, list[str]] | None]:
    """[(object label, [content labels])] for each hand (None when empty)."""
    h0, h1, in0, in1 = rec[HAND0:HAND0 + 4]
    return [None if h < 0 else (st.obj_labels[h], _labels(st, inside)) for h, inside in ((h0, in0), (h1, in1))]


def _seen(st: StaticText, rec: list[int], b: int) -> tuple[int, int, list[str]]:
    """(frame, room, labels of what it held) of agent b when the agent of `rec` last saw it (frame -1: never)."""
    frame, room, *hands = rec[SEEN + 4 * b:SEEN + 4 * b + 4]
    return frame, room, [st.obj_labels[h] for h in hands if h >= 0]


def _full_lines(ep: dict, a: int, params: T.Params) -> list[str]:
    """The lines of the full style, up to the heading of the menu."""
    st, rec = ep["static"], ep.record(a)
    rooms = st.room_labels
    here, frame, msg_count, delivered = rec[HERE], rec[FRAME], rec[MSG_COUNT], rec[DELIVERED]
    status, found = rec[STATUS:FOUND], rec[FOUND:HIST]
    partners = [b for b in range(ep.n_agents) if b != a]
    team = " and ".join([_name(b) for b in partners]) or "nobody"
    lines = [
        f"I am {_name(a)}. My teammate{'s' if len(partners) > 1 else ''} {team} and I work together. "
        f"Goal: {st.goal} The bed <bed> ({st.bed_id}) is in {rooms[st.bed_room]}.",
        "",
        "Progress:",
        f"{frame} of {params.max_frames} frames have passed. "
        + (f"We have delivered {delivered.bit_count()} of {T.NUM_TARGETS}: {', '.join(_labels(st, delivered))}."
           if delivered else "As far as I know nothing has been delivered yet."),
    ]
    hand_text = []
    for side, h, item in zip(("left", "right"), rec[HAND0:HAND0 + 2], _held(st, rec)):
        if item is None:
            hand_text.append(f"nothing in my {side} hand")
        else:
            label, inside = item
            extra = f" with {', '.join(inside)} in it" if inside else (" (empty)" if st.container_mask >> h & 1 else "")
            hand_text.append(f"{label}{extra} in my {side} hand")
    lines.append("I hold " + " and ".join(hand_text) + ".")
    lines.append(f"I am in {rooms[here]}, which I have {_STATUS_FULL[status[here]]}; "
                 + (f"here I found {', '.join(_labels(st, found[here]))}." if found[here]
                    else "I found nothing to take here."))
    for b in partners:
        seen, room, items = _seen(st, rec, b)
        if seen < 0:
            lines.append(f"I have not seen {_name(b)} yet.")
        else:
            lines.append(f"I last saw {_name(b)} in {rooms[room]} at frame {seen}, holding "
                         f"{', '.join(items) if items else 'nothing'}.")
    for r in st.valid_rooms:
        if r != here:
            lines.append(f"{rooms[r]} is {_STATUS_FULL[status[r]]}"
                         + (f"; I found {', '.join(_labels(st, found[r]))} there." if found[r] else "."))
    lines += ["", "Dialogue history:"]
    talk = dialogue(ep, a, params) if msg_count else []
    lines += [f'{_name(s)} (frame {f}): "{t}"' for s, f, t in talk] or ["(none)"]
    lines += ["", "Previous actions:"]
    lines += _history_lines(st, rec, True, T.HISTORY_LEN, lambda: ep["mem_known"][a]) or ["(none)"]
    lines += ["", "Available actions:"]
    return lines


def _compact_lines(ep: dict, a: int, params: T.Params) -> list[str]:
    """The lines of the compact style, up to the heading of the menu."""
    st, rec = ep["static"], ep.record(a)
    rooms = st.room_labels
    here, frame, msg_count, delivered = rec[HERE], rec[FRAME], rec[MSG_COUNT], rec[DELIVERED]
    status, found = rec[STATUS:FOUND], rec[FOUND:HIST]
    hands = ["-" if item is None else item[0] + (f"[{' '.join(item[1])}]" if item[1] else "")
             for item in _held(st, rec)]
    lines = [
        f"goal: {st.goal} bed: {rooms[st.bed_room]}",
        f"me: {_name(a)} | frame {frame}/{params.max_frames} | delivered {delivered.bit_count()}/{T.NUM_TARGETS}",
        f"hold: {' | '.join(hands)}",
        f"here: {rooms[here]} {_STATUS_COMPACT[status[here]]}: {' '.join(_labels(st, found[here])) or '-'}",
    ]
    for b in range(ep.n_agents):
        if b != a:
            seen, room, items = _seen(st, rec, b)
            if seen < 0:
                lines.append(f"{_name(b)}: unseen")
            else:
                lines.append(f"{_name(b)}: {rooms[room]} f{seen} hold {' '.join(items) or '-'}")
    lines.append("rooms: " + "; ".join([f"{rooms[r]} {_STATUS_COMPACT[status[r]]}: {' '.join(_labels(st, found[r])) or '-'}"
                                        for r in st.valid_rooms if r != here]))
    talk = dialogue(ep, a, params, last=4) if msg_count else []
    lines.append("msgs: " + (" | ".join([f"{_name(s)}@{f}: {t}" for s, f, t in talk]) or "-"))
    lines.append("acts: " + ("; ".join(_history_lines(st, rec, False, 5, lambda: ep["mem_known"][a])) or "-"))
    lines.append("options:")
    return lines


_LINES = {"full": _full_lines, "compact": _compact_lines}


def _style_lines(style: str):
    write = _LINES.get(style)
    if write is None:
        raise ValueError(f"unknown text style {style!r}; allowed: {', '.join(STYLES)}")
    return write


def render(ep: dict, a: int, params: T.Params, menu: list[Option], style: str = "full") -> str:
    """The text observation of agent `a`, ending with its menu."""
    return with_lines(render_body(ep, a, params, style), menu_lines(menu))


def render_body(ep: dict, a: int, params: T.Params, style: str = "full") -> str:
    """The text observation of agent `a` without its menu's lines: render is
    `with_lines(render_body(...), menu_lines(menu))`. (A render worker writes bodies while this process
    builds the menus.)"""
    return "\n".join(_style_lines(style)(ep, a, params))


def with_lines(body: str, lines: str) -> str:
    """A body of render_body followed by a menu's lines (menu.menu_lines, menu.build_menu_with_lines)."""
    return body + "\n" + lines if lines else body
