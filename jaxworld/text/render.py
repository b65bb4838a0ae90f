"""Text observations of one agent, in two styles: `full` (natural language) and `compact` (terse).

Everything said comes from the agent's own memory, hands and inbox, never from hidden state. Both styles
are pure functions of a host episode (see :class:`jaxworld.text.host.HostBatch`) and the agent index.
"""

from __future__ import annotations

from jaxworld import types as T
from jaxworld.messages import decode
from jaxworld.text.menu import Option, object_label, room_label

STYLES = ("full", "compact")
DIALOGUE_LAST = 8

_STATUS_FULL = {T.RoomStatus.NONE: "not explored", T.RoomStatus.PART: "partly explored",
                T.RoomStatus.ALL: "fully explored"}
_STATUS_COMPACT = {T.RoomStatus.NONE: "none", T.RoomStatus.PART: "part", T.RoomStatus.ALL: "all"}
_FIXED_TEXT = {
    T.Skill.EXPLORE: "explore current room",
    T.Skill.TRANSPORT: "transport objects I'm holding to the bed",
    T.Skill.SEND_MESSAGE: "send a message",
    T.Skill.WAIT: "wait",
}
_OUTCOME_FULL = {int(k): v for k, v in T.OUTCOME_TEXT.items()}
_OUTCOME_SHORT = {int(o): o.name.lower() for o in T.Outcome}


def goal_text(ep: dict) -> str:
    """`Transport 3 apples, 2 bananas, ... to the bed.`"""
    return ep["static"].goal


def _safe_label(ep, kind, index):
    if kind == "room":
        return ep["room_labels"][index] if 0 <= index < T.MAX_ROOMS and ep["room_valid"][index] else f"room #{index}"
    return ep["obj_labels"][index] if 0 <= index < T.NUM_OBJECTS else f"object #{index}"


def action_text(ep: dict, skill: int, arg0: int, arg1: int) -> str:
    """A skill command in the menu's words."""
    fixed = _FIXED_TEXT.get(skill)
    if fixed is not None:
        return fixed
    if skill == T.Skill.GO_TO:
        return "go to " + _safe_label(ep, "room", arg0)
    if skill == T.Skill.GRASP_TARGET:
        return "go grasp target object " + _safe_label(ep, "obj", arg0)
    if skill == T.Skill.GRASP_CONTAINER:
        return "go grasp container " + _safe_label(ep, "obj", arg0)
    if skill == T.Skill.PUT_IN:
        return f"put {_safe_label(ep, 'obj', arg0)} into the container {_safe_label(ep, 'obj', arg1)}"
    return "an invalid action"


def dialogue(ep: dict, a: int, params: T.Params, last: int = DIALOGUE_LAST) -> list[tuple[int, int, str]]:
    """(sender, frame, text) of the last messages agent a received or sent, oldest first."""
    count, cap = ep["msg_count"], params.message_capacity
    out = []
    for n in range(max(0, count - cap), count):
        slot = n % cap
        if ep["msg_received"][a][slot] or ep["msg_sender"][slot] == a:
            out.append((ep["msg_sender"][slot], ep["msg_frame"][slot],
                        decode(ep["msg_bytes"][slot], ep["msg_len"][slot])))
    return out[-last:]


def previous_actions(ep: dict, a: int) -> list[tuple[int, str, int]]:
    """(frame started, action text, outcome) of agent a's last HISTORY_LEN skills, oldest first."""
    count = ep["hist_count"][a]
    out = []
    for n in range(max(0, count - T.HISTORY_LEN), count):
        slot = n % T.HISTORY_LEN
        out.append((ep["hist_frame"][a][slot],
                    action_text(ep, ep["hist_skill"][a][slot], *ep["hist_arg"][a][slot]),
                    ep["hist_outcome"][a][slot]))
    return out


def _held(ep, a):
    """[(object label, [content labels])] for each hand (None when empty)."""
    out = []
    for h in ep["hands"][a]:
        if h < 0:
            out.append(None)
        else:
            inside = [object_label(ep, o) for o, c in enumerate(ep["obj_in"]) if c == h]
            out.append((object_label(ep, h), inside))
    return out


def _found_by_room(ep, a) -> dict[int, list[str]]:
    """{room: labels of the objects agent a last saw lying there}, in object order."""
    known, state, mroom, labels = ep["mem_known"][a], ep["mem_state"][a], ep["mem_room"][a], ep["obj_labels"]
    out: dict[int, list[str]] = {}
    for o in range(T.NUM_OBJECTS):
        if known[o] and state[o] == T.MemState.ON_FLOOR:
            out.setdefault(mroom[o], []).append(labels[o])
    return out


def _delivered(ep, a):
    known, state = ep["mem_known"][a], ep["mem_state"][a]
    return [object_label(ep, o) for o in range(T.NUM_TARGETS) if known[o] and state[o] == T.MemState.DELIVERED]


def _name(a):
    return T.AGENT_NAMES[a]


def render_full(ep: dict, a: int, params: T.Params, menu: list[Option]) -> str:
    n_agents = len(ep["agent_room"])
    partners = [b for b in range(n_agents) if b != a]
    team = " and ".join(_name(b) for b in partners) or "nobody"
    lines = [
        f"I am {_name(a)}. My teammate{'s' if len(partners) > 1 else ''} {team} and I work together. "
        f"Goal: {goal_text(ep)} The bed <bed> ({ep['bed_id']}) is in {room_label(ep, ep['bed_room'])}.",
        "",
        "Progress:",
    ]
    delivered = _delivered(ep, a)
    lines.append(f"{ep['frame']} of {params.max_frames} frames have passed. "
                 + (f"We have delivered {len(delivered)} of {T.NUM_TARGETS}: {', '.join(delivered)}."
                    if delivered else "As far as I know nothing has been delivered yet."))
    held = _held(ep, a)
    hand_text = []
    for side, item in zip(("left", "right"), held):
        if item is None:
            hand_text.append(f"nothing in my {side} hand")
        else:
            label, inside = item
            extra = f" with {', '.join(inside)} in it" if inside else (" (empty)" if "container" in label else "")
            hand_text.append(f"{label}{extra} in my {side} hand")
    lines.append("I hold " + " and ".join(hand_text) + ".")
    here = ep["agent_room"][a]
    status = ep["room_status"][a]
    found_at = _found_by_room(ep, a)
    found = found_at.get(here, [])
    lines.append(f"I am in {room_label(ep, here)}, which I have {_STATUS_FULL[status[here]]}; "
                 + (f"here I found {', '.join(found)}." if found else "I found nothing to take here."))
    for b in partners:
        seen = ep["seen_agent_frame"][a][b]
        if seen < 0:
            lines.append(f"I have not seen {_name(b)} yet.")
        else:
            items = [object_label(ep, h) for h in ep["seen_agent_hands"][a][b] if h >= 0]
            what = ", ".join(items) if items else "nothing"
            lines.append(f"I last saw {_name(b)} in {room_label(ep, ep['seen_agent_room'][a][b])} "
                         f"at frame {seen}, holding {what}.")
    for r, valid in enumerate(ep["room_valid"]):
        if valid and r != here:
            f = found_at.get(r)
            lines.append(f"{room_label(ep, r)} is {_STATUS_FULL[status[r]]}"
                         + (f"; I found {', '.join(f)} there." if f else "."))
    lines += ["", "Dialogue history:"]
    talk = dialogue(ep, a, params)
    lines += [f'{_name(s)} (frame {f}): "{t}"' for s, f, t in talk] or ["(none)"]
    lines += ["", "Previous actions:"]
    acts = previous_actions(ep, a)
    lines += [f"frame {f}: {t} ({_OUTCOME_FULL[o]})" for f, t, o in acts] or ["(none)"]
    lines += ["", "Available actions:"] + [o.line() for o in menu]
    return "\n".join(lines)


def render_compact(ep: dict, a: int, params: T.Params, menu: list[Option]) -> str:
    here = ep["agent_room"][a]
    status = ep["room_status"][a]
    held = _held(ep, a)
    hands = []
    for item in held:
        if item is None:
            hands.append("-")
        else:
            label, inside = item
            hands.append(label + (f"[{' '.join(inside)}]" if inside else ""))
    delivered = _delivered(ep, a)
    found_at = _found_by_room(ep, a)
    lines = [
        f"goal: {goal_text(ep)} bed: {room_label(ep, ep['bed_room'])}",
        f"me: {_name(a)} | frame {ep['frame']}/{params.max_frames} | delivered {len(delivered)}/{T.NUM_TARGETS}",
        f"hold: {' | '.join(hands)}",
        f"here: {room_label(ep, here)} {_STATUS_COMPACT[status[here]]}: {' '.join(found_at.get(here, [])) or '-'}",
    ]
    for b in range(len(ep["agent_room"])):
        if b != a:
            seen = ep["seen_agent_frame"][a][b]
            if seen < 0:
                lines.append(f"{_name(b)}: unseen")
            else:
                items = " ".join(object_label(ep, h) for h in ep["seen_agent_hands"][a][b] if h >= 0) or "-"
                lines.append(f"{_name(b)}: {room_label(ep, ep['seen_agent_room'][a][b])} f{seen} hold {items}")
    rooms = [f"{room_label(ep, r)} {_STATUS_COMPACT[status[r]]}: {' '.join(found_at.get(r, [])) or '-'}"
             for r, valid in enumerate(ep["room_valid"]) if valid and r != here]
    lines.append("rooms: " + "; ".join(rooms))
    talk = dialogue(ep, a, params, last=4)
    lines.append("msgs: " + (" | ".join(f"{_name(s)}@{f}: {t}" for s, f, t in talk) or "-"))
    acts = previous_actions(ep, a)[-5:]
    lines.append("acts: " + ("; ".join(f"f{f} {t} ({_OUTCOME_SHORT[o]})" for f, t, o in acts) or "-"))
    lines.append("options:")
    lines += [o.line() for o in menu]
    return "\n".join(lines)


def render(ep: dict, a: int, params: T.Params, menu: list[Option], style: str = "full") -> str:
    """The text observation of agent `a`, ending with its menu."""
    if style == "full":
        return render_full(ep, a, params, menu)
    if style == "compact":
        return render_compact(ep, a, params, menu)
    raise ValueError(f"unknown text style {style!r}; allowed: {', '.join(STYLES)}")
