"""The high-level skills as per-agent state machines, one primitive per call.

`run_skill(state, a, params)` executes one primitive of agent `a`'s current skill (a move, a grasp, a
put-in, a drop, a message, a wait) and sets `busy` to the primitive's frame cost minus one; a message it
sends is returned, for the frame's end to push (dynamics.deliver). A skill ends by setting `skill = NONE`
and its `outcome`. A skill that cannot start ends in its first frame, which still
costs that frame. Each skill's branch says what its primitive does as an :class:`Effect`; :func:`apply`
writes that into the state.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxworld import messages
from jaxworld import types as T
from jaxworld.generator import room_centre
from jaxworld.observation import object_locations

INVALID_SKILL = T.NUM_SKILLS  # internal code for an unknown skill: ends at once with Outcome.INVALID


class Effect(NamedTuple):
    """What one primitive of one agent does, as a few scalars: `apply` writes it into the state.

    A skill branch returns an Effect instead of a new state, so that under `vmap` (where `lax.switch`
    runs every branch) choosing among the branches selects a dozen scalars rather than the whole state
    once per branch and condition. A primitive either moves the agent or ends its skill, never both.
    """

    outcome: jax.Array  # int32: the outcome the skill ends with; -1: it goes on
    cost: jax.Array  # int32: frames the ending costs (at least one)
    move: jax.Array  # bool: one step of `navigate` to (pos, room)
    pos: jax.Array  # int32[2]
    room: jax.Array  # int32
    grasp: jax.Array  # int32: object taken into the first free hand (-1: none)
    put: jax.Array  # int32: held object put into `container` (-1: none)
    container: jax.Array  # int32
    drop: jax.Array  # bool: deliver everything the agent carries (at the bed)
    send: jax.Array  # bool: send the pending message


def _effect(outcome=-1, cost=1, move=False, pos=None, room=0, grasp=-1, put=-1, container=-1, drop=False,
            send=False) -> Effect:
    i32 = lambda x: jnp.asarray(x, jnp.int32)  # noqa: E731
    return Effect(i32(outcome), i32(cost), jnp.asarray(move, bool), jnp.zeros(2, jnp.int32) if pos is None else i32(pos),
                  i32(room), i32(grasp), i32(put), i32(container), jnp.asarray(drop, bool), jnp.asarray(send, bool))


def _end(outcome, cost=1, **kw) -> Effect:
    return _effect(outcome=outcome, cost=cost, **kw)


def _pick(pred, on_true: Effect, on_false: Effect) -> Effect:
    return jax.tree.map(lambda x, y: jnp.where(pred, x, y), on_true, on_false)


def apply(state: T.State, a, effect: Effect, params: T.Params, carrier: jax.Array,
          waiting: jax.Array | bool = False) -> tuple[T.State, jax.Array, jax.Array]:
    """Write agent a's effect into the state. `carrier`: object_locations(state)[2], from before it.
    `waiting`: the agent only waits out its primitive (`busy` counts down and `effect` is ignored).

    A message is not pushed here: returns (state, sent, heard_by), whether agent a sent its pending
    message and who hears it now (messages.receivers), for the frame's end to push."""
    # A waiting agent's effect is the idle one, which writes nothing: under vmap this selects a dozen
    # scalars, not the whole state.
    e = _pick(waiting, _effect(), effect)
    agents = jnp.arange(params.num_agents) == a
    objects = jnp.arange(T.NUM_OBJECTS)
    ends = e.outcome >= 0
    first = state.frame == state.skill_start[a]
    invalid = ends & first & jnp.isin(e.outcome, jnp.asarray([int(o) for o in T.INVALID_OUTCOMES]))
    slot = (state.hist_count[a] - 1) % T.HISTORY_LEN
    busy = jnp.where(ends, jnp.maximum(e.cost, 1) - 1, jnp.where(e.move, params.move_frames - 1, state.busy[a]))
    busy = jnp.where(waiting, state.busy[a] - 1, busy)
    taken = objects == e.grasp
    put = objects == e.put
    carried = e.drop & (carrier == a)
    hands = state.hands[a]
    free_hand = jnp.argmax(hands < 0)
    hands = jnp.where((e.grasp >= 0) & (jnp.arange(2) == free_hand), e.grasp, hands)
    hands = jnp.where(((e.put >= 0) & (hands == e.put)) | e.drop, -1, hands)
    if_a = lambda new, old: jnp.where(agents.reshape((-1,) + (1,) * (old.ndim - 1)), new, old)  # noqa: E731
    moved = e.move & ~ends
    state = state._replace(
        agent_pos=if_a(jnp.where(moved, e.pos, state.agent_pos[a]), state.agent_pos),
        agent_room=if_a(jnp.where(moved, e.room, state.agent_room[a]), state.agent_room),
        busy=if_a(busy, state.busy),
        skill=if_a(jnp.where(ends, T.Skill.NONE, state.skill[a]), state.skill),
        outcome=if_a(jnp.where(ends, e.outcome, state.outcome[a]), state.outcome),
        hist_outcome=jnp.where(agents[:, None] & (jnp.arange(T.HISTORY_LEN) == slot) & ends, e.outcome,
                               state.hist_outcome),
        invalid_actions=state.invalid_actions + (agents & invalid).astype(jnp.int32),
        hands=if_a(hands, state.hands),
        obj_holder=jnp.where(taken, a, jnp.where(put | carried, -1, state.obj_holder)),
        obj_in=jnp.where(put, e.container, state.obj_in),
        obj_delivered=state.obj_delivered | carried,
        obj_pos=jnp.where(carried[:, None], state.bed_pos, state.obj_pos),
        obj_room=jnp.where(carried, state.bed_room, state.obj_room),
    )
    return state, e.send, messages.receivers(state, a, params)


def _toward(pos: jax.Array, goal: jax.Array) -> jax.Array:
    """One cell toward `goal` inside a room: along x first, then y (rooms are open rectangles)."""
    dx = jnp.sign(goal[0] - pos[0])
    dy = jnp.where(dx == 0, jnp.sign(goal[1] - pos[1]), 0)
    return pos + jnp.stack([dx, dy])


def navigate(state: T.State, a, room, cell):
    """One move of agent a toward `cell` in `room` along a shortest path.

    Returns (effect of the move, arrived, unreachable). When already there nothing moves. Walls hold by
    construction: an agent changes room only through a door.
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
    return _effect(move=~arrived & ~unreachable, pos=new_pos, room=new_room), arrived, unreachable


def _first_of(conditions, outcomes):
    """(any, outcome of the first true condition)."""
    conds = jnp.stack(conditions)
    return conds.any(), jnp.asarray(outcomes, jnp.int32)[jnp.argmax(conds)]


class _Context(NamedTuple):
    """What several branches read, computed once per agent turn."""

    state: T.State
    pos: jax.Array  # object_locations(state)
    room: jax.Array
    carrier: jax.Array


def _skill_none(ctx, a, params):
    return _effect()


def _skill_invalid(ctx, a, params):
    return _end(T.Outcome.INVALID)


def _skill_go_to(ctx, a, params):
    state = ctx.state
    room = state.skill_arg[a, 0]
    bad = (room < 0) | (room >= T.MAX_ROOMS) | ~state.room_valid[jnp.clip(room, 0, T.MAX_ROOMS - 1)]
    room = jnp.clip(room, 0, T.MAX_ROOMS - 1)
    first = state.frame == state.skill_start[a]
    interrupted = ~first & state.new_seen[a]
    moved, arrived, unreachable = navigate(state, a, room, room_centre(state.room_rect[room]))
    stop, outcome = _first_of(
        [bad, interrupted, unreachable, arrived],
        [T.Outcome.INVALID, T.Outcome.INTERRUPTED, T.Outcome.NOT_REACHABLE, T.Outcome.SUCCESS],
    )
    return _pick(stop, _end(outcome), moved)


def _skill_explore(ctx, a, params):
    # The room is revealed by `observe` at the end of this frame (see dynamics.frame_step).
    return _end(T.Outcome.SUCCESS, params.explore_frames)


def _grasp(ctx, a, params, want_container):
    state = ctx.state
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
    moved, arrived, unreachable = navigate(state, a, state.mem_room[a, o], state.mem_pos[a, o])
    # On arrival the world decides: the object must lie here, free.
    carrier = ctx.carrier
    lies_here = (
        (carrier[o] < 0) & (state.obj_in[o] < 0) & ~state.obj_delivered[o]
        & (ctx.room[o] == state.agent_room[a]) & jnp.all(ctx.pos[o] == state.agent_pos[a])
    )
    failed_outcome = jnp.where(carrier[o] >= 0, T.Outcome.PARTNER_HOLDS, T.Outcome.OBJECT_GONE)
    outcome = jnp.select([stop_early, unreachable, arrived & ~lies_here, arrived & lies_here],
                         [early_outcome, T.Outcome.NOT_REACHABLE, failed_outcome, T.Outcome.SUCCESS], -1)
    grasped = arrived & lies_here & ~stop_early & ~unreachable
    cost = jnp.where(grasped, params.grasp_frames, 1)
    return _pick(outcome >= 0, _end(outcome, cost, grasp=jnp.where(grasped, o, -1)), moved)


def _skill_grasp_target(ctx, a, params):
    return _grasp(ctx, a, params, want_container=False)


def _skill_grasp_container(ctx, a, params):
    return _grasp(ctx, a, params, want_container=True)


def _skill_put_in(ctx, a, params):
    state = ctx.state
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
    return _pick(stop, _end(outcome), _end(T.Outcome.SUCCESS, params.put_frames, put=o, container=c))


def _skill_transport(ctx, a, params):
    state = ctx.state
    carries = (ctx.carrier == a).any()
    moved, arrived, unreachable = navigate(state, a, state.bed_room, state.bed_pos)
    outcome = jnp.select([~carries, unreachable, arrived],
                         [T.Outcome.NOTHING_TO_TRANSPORT, T.Outcome.NOT_REACHABLE, T.Outcome.SUCCESS], -1)
    dropped = carries & ~unreachable & arrived
    return _pick(outcome >= 0, _end(outcome, jnp.where(dropped, params.drop_frames, 1), drop=dropped), moved)


def _skill_send_message(ctx, a, params):
    length = ctx.state.pending_len[a]
    cost = params.message_frames + length // params.message_bytes_per_frame
    return _pick(length <= 0, _end(T.Outcome.INVALID), _end(T.Outcome.SUCCESS, cost, send=True))


def _skill_wait(ctx, a, params):
    frames = ctx.state.skill_arg[a, 0]
    frames = jnp.where(frames > 0, jnp.minimum(frames, 10_000), params.wait_frames)
    return _end(T.Outcome.SUCCESS, frames)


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
# The distinct branches (the invalid skill's last), and each skill code's branch among them.
_DISTINCT = list(dict.fromkeys(list(_BRANCHES.values()) + [_skill_invalid]))
_BRANCH_OF = jnp.asarray([_DISTINCT.index(b) for b in list(_BRANCHES.values()) + [_skill_invalid]], jnp.int32)


def run_skill(state: T.State, a, params: T.Params) -> tuple[T.State, jax.Array, jax.Array]:
    """One frame of agent a: wait out the current primitive, or execute the next one. Returns (state,
    sent, heard_by), as :func:`apply` does: a message sent is pushed at the frame's end."""
    branches = [lambda c, b=b: b(c, a, params) for b in _DISTINCT]
    ctx = _Context(state, *object_locations(state))
    busy = state.busy[a] > 0
    effect = jax.lax.switch(_BRANCH_OF[jnp.clip(state.skill[a], 0, INVALID_SKILL)], branches, ctx)
    return apply(state, a, effect, params, ctx.carrier, waiting=busy)
