"""The high-level skills as per-agent state machines, one primitive per call.

`run_skill(state, a, params)` executes one primitive of agent `a`'s current skill (a move, a grasp, a
put-in, a drop, a message, a wait) and sets `busy` to the primitive's frame cost minus one. A skill ends by
setting `skill = NONE` and its `outcome`. A skill that cannot start ends in its first frame, which still
costs that frame.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxworld import messages
from jaxworld import types as T
from jaxworld.generator import room_centre
from jaxworld.observation import object_locations

INVALID_SKILL = T.NUM_SKILLS  # internal code for an unknown skill: ends at once with Outcome.INVALID


def finish(state: T.State, a, outcome, cost: int | jax.Array = 1) -> T.State:
    """End agent a's skill with `outcome`; the frame it ends in plus `cost - 1` more are spent."""
    first = state.frame == state.skill_start[a]
    invalid = first & jnp.isin(outcome, jnp.asarray([int(o) for o in T.INVALID_OUTCOMES]))
    slot = (state.hist_count[a] - 1) % T.HISTORY_LEN
    return state._replace(
        skill=state.skill.at[a].set(T.Skill.NONE),
        outcome=state.outcome.at[a].set(outcome),
        hist_outcome=state.hist_outcome.at[a, slot].set(outcome),
        busy=state.busy.at[a].set(jnp.maximum(cost, 1) - 1),
        invalid_actions=state.invalid_actions.at[a].add(invalid.astype(jnp.int32)),
    )


def _toward(pos: jax.Array, goal: jax.Array) -> jax.Array:
    """One cell toward `goal` inside a room: along x first, then y (rooms are open rectangles)."""
    dx = jnp.sign(goal[0] - pos[0])
    dy = jnp.where(dx == 0, jnp.sign(goal[1] - pos[1]), 0)
    return pos + jnp.stack([dx, dy])


def navigate(state: T.State, a, room, cell, params: T.Params):
    """One move of agent a toward `cell` in `room` along a shortest path.

    Returns (state, arrived, unreachable). When already there nothing moves and no frame is charged here.
    Walls hold by construction: an agent changes room only through a door.
    """
    here, my_room = state.agent_pos[a], state.agent_room[a]
    arrived = (my_room == room) & jnp.all(here == cell)
    hop = state.next_hop[my_room, room]
    unreachable = hop < 0
    door = state.door_cell[my_room, jnp.maximum(hop, 0)]
    other_side = state.door_cell[jnp.maximum(hop, 0), my_room]
    in_room = my_room == room
    at_door = jnp.all(here == door)
    new_pos = jnp.where(in_room, _toward(here, cell), jnp.where(at_door, other_side, _toward(here, door)))
    new_room = jnp.where(~in_room & at_door, hop, my_room)
    move = ~arrived & ~unreachable
    state = state._replace(
        agent_pos=state.agent_pos.at[a].set(jnp.where(move, new_pos, here)),
        agent_room=state.agent_room.at[a].set(jnp.where(move, new_room, my_room)),
        busy=state.busy.at[a].set(jnp.where(move, params.move_frames - 1, state.busy[a])),
    )
    return state, arrived, unreachable


def _select(pred, on_true: T.State, on_false: T.State) -> T.State:
    return jax.tree.map(lambda x, y: jnp.where(pred, x, y), on_true, on_false)


def _first_of(conditions, outcomes):
    """(any, outcome of the first true condition)."""
    conds = jnp.stack(conditions)
    return conds.any(), jnp.asarray(outcomes, jnp.int32)[jnp.argmax(conds)]


def _skill_none(state, a, params):
    return state


def _skill_invalid(state, a, params):
    return finish(state, a, T.Outcome.INVALID)


def _skill_go_to(state, a, params):
    room = state.skill_arg[a, 0]
    bad = (room < 0) | (room >= T.MAX_ROOMS) | ~state.room_valid[jnp.clip(room, 0, T.MAX_ROOMS - 1)]
    room = jnp.clip(room, 0, T.MAX_ROOMS - 1)
    first = state.frame == state.skill_start[a]
    interrupted = ~first & state.new_seen[a]
    moved, arrived, unreachable = navigate(state, a, room, room_centre(state.room_rect[room]), params)
    stop, outcome = _first_of(
        [bad, interrupted, unreachable, arrived],
        [T.Outcome.INVALID, T.Outcome.INTERRUPTED, T.Outcome.NOT_REACHABLE, T.Outcome.SUCCESS],
    )
    return _select(stop, finish(state, a, outcome), moved)


def _skill_explore(state, a, params):
    # The room is revealed by `observe` at the end of this frame (see dynamics.frame_step).
    return finish(state, a, T.Outcome.SUCCESS, params.explore_frames)


def _grasp(state, a, params, want_container: bool):
    o = state.skill_arg[a, 0]
    out_of_range = (o < 0) | (o >= T.NUM_OBJECTS)
    o = jnp.clip(o, 0, T.NUM_OBJECTS - 1)
    known = state.mem_known[a, o] & state.obj_valid[o]
    wrong_kind = state.obj_is_container[o] != want_container
    free = state.hands[a] < 0
    mem = state.mem_state[a, o]
    stop_early, early_outcome = _first_of(
        [
            out_of_range | ~state.obj_valid[o],
            ~known,
            wrong_kind,
            mem == T.MemState.HELD_BY_ME,
            ~free.any(),
            mem == T.MemState.DELIVERED,
            (mem == T.MemState.HELD_BY_OTHER) | (mem == T.MemState.IN_CONTAINER),
            mem == T.MemState.MISSING,
        ],
        [
            T.Outcome.UNKNOWN_OBJECT, T.Outcome.UNKNOWN_OBJECT, T.Outcome.WRONG_KIND, T.Outcome.INVALID,
            T.Outcome.HANDS_FULL, T.Outcome.ALREADY_DELIVERED, T.Outcome.PARTNER_HOLDS,
            T.Outcome.OBJECT_GONE,
        ],
    )
    moved, arrived, unreachable = navigate(state, a, state.mem_room[a, o], state.mem_pos[a, o], params)
    # On arrival the world decides: the object must lie here, free.
    pos, room, carrier = object_locations(state)
    lies_here = (
        (carrier[o] < 0) & (state.obj_in[o] < 0) & ~state.obj_delivered[o]
        & (room[o] == state.agent_room[a]) & jnp.all(pos[o] == state.agent_pos[a])
    )
    hand = jnp.argmax(free)
    grasped = state._replace(
        hands=state.hands.at[a, hand].set(o),
        obj_holder=state.obj_holder.at[o].set(a),
    )
    grasped = finish(grasped, a, T.Outcome.SUCCESS, params.grasp_frames)
    failed_outcome = jnp.where(carrier[o] >= 0, T.Outcome.PARTNER_HOLDS, T.Outcome.OBJECT_GONE)
    result = _select(arrived & lies_here, grasped, moved)
    result = _select(arrived & ~lies_here, finish(state, a, failed_outcome), result)
    result = _select(unreachable, finish(state, a, T.Outcome.NOT_REACHABLE), result)
    return _select(stop_early, finish(state, a, early_outcome), result)


def _skill_grasp_target(state, a, params):
    return _grasp(state, a, params, want_container=False)


def _skill_grasp_container(state, a, params):
    return _grasp(state, a, params, want_container=True)


def _skill_put_in(state, a, params):
    o, c = state.skill_arg[a, 0], state.skill_arg[a, 1]
    out_of_range = (o < 0) | (o >= T.NUM_OBJECTS) | (c < 0) | (c >= T.NUM_OBJECTS)
    o, c = jnp.clip(o, 0, T.NUM_OBJECTS - 1), jnp.clip(c, 0, T.NUM_OBJECTS - 1)
    wrong_kind = state.obj_is_container[o] | ~state.obj_is_container[c]
    holding = jnp.any(state.hands[a] == o) & jnp.any(state.hands[a] == c)
    full = jnp.sum(state.obj_in == c) >= T.CONTAINER_CAPACITY
    stop, outcome = _first_of(
        [out_of_range, wrong_kind, ~holding, full],
        [T.Outcome.INVALID, T.Outcome.WRONG_KIND, T.Outcome.NOT_HOLDING, T.Outcome.CONTAINER_FULL],
    )
    put = state._replace(
        obj_in=state.obj_in.at[o].set(c),
        obj_holder=state.obj_holder.at[o].set(-1),
        hands=state.hands.at[a].set(jnp.where(state.hands[a] == o, -1, state.hands[a])),
    )
    return _select(stop, finish(state, a, outcome), finish(put, a, T.Outcome.SUCCESS, params.put_frames))


def _skill_transport(state, a, params):
    _, _, carrier = object_locations(state)
    carried = carrier == a
    moved, arrived, unreachable = navigate(state, a, state.bed_room, state.bed_pos, params)
    dropped = state._replace(
        obj_delivered=state.obj_delivered | carried,
        obj_holder=jnp.where(carried, -1, state.obj_holder),
        obj_pos=jnp.where(carried[:, None], state.bed_pos, state.obj_pos),
        obj_room=jnp.where(carried, state.bed_room, state.obj_room),
        hands=state.hands.at[a].set(-1),
    )
    dropped = finish(dropped, a, T.Outcome.SUCCESS, params.drop_frames)
    result = _select(arrived, dropped, moved)
    result = _select(unreachable, finish(state, a, T.Outcome.NOT_REACHABLE), result)
    return _select(~carried.any(), finish(state, a, T.Outcome.NOTHING_TO_TRANSPORT), result)


def _skill_send_message(state, a, params):
    length = state.pending_len[a]
    cost = params.message_frames + length // params.message_bytes_per_frame
    sent = finish(messages.push(state, a, params), a, T.Outcome.SUCCESS, cost)
    return _select(length <= 0, finish(state, a, T.Outcome.INVALID), sent)


def _skill_wait(state, a, params):
    frames = state.skill_arg[a, 0]
    frames = jnp.where(frames > 0, jnp.minimum(frames, 10_000), params.wait_frames)
    return finish(state, a, T.Outcome.SUCCESS, frames)


_BRANCHES = {
    T.Skill.NONE: _skill_none,
    T.Skill.GO_TO: _skill_go_to,
    T.Skill.EXPLORE: _skill_explore,
    T.Skill.GRASP_TARGET: _skill_grasp_target,
    T.Skill.GRASP_CONTAINER: _skill_grasp_container,
    T.Skill.PUT_IN: _skill_put_in,
    T.Skill.TRANSPORT: _skill_transport,
    T.Skill.SEND_MESSAGE: _skill_send_message,
    T.Skill.WAIT: _skill_wait,
}
assert list(_BRANCHES) == list(T.Skill)


def run_skill(state: T.State, a, params: T.Params) -> T.State:
    """One frame of agent a: wait out the current primitive, or execute the next one."""
    branches = [lambda s, b=b: b(s, a, params) for b in _BRANCHES.values()] + [
        lambda s: _skill_invalid(s, a, params)
    ]
    busy = state.busy[a] > 0
    acted = jax.lax.switch(jnp.clip(state.skill[a], 0, INVALID_SKILL), branches, state)
    waited = state._replace(busy=state.busy.at[a].add(-1))
    return _select(busy, waited, acted)
