"""The rule-based hierarchical planner (the paper's MHP row), in pure JAX. It never talks.

A subgoal machine over what the agent believes: put a held target into a held container; go to the bed
when nothing more fits or time runs short; early on fetch a container first (unless it is a detour); then the nearest known
target; otherwise explore the current room, then the nearest room not yet explored.

The same rules drive the oracle (:mod:`jaxworld.policies.oracle`), which sees the true state and avoids the
objects its partners are already fetching.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxworld import types as T
from jaxworld.generator import room_centre
from jaxworld.observation import object_locations, true_mem_state

# Fetch a container first while less than this share of the budget is spent, and only when it is at
# most CONTAINER_DETOUR cells farther than the nearest known target (any known one when none is known).
CONTAINER_PHASE = 0.5
CONTAINER_DETOUR = 6
# Head for the bed when the remaining frames fall below this multiple of the estimated trip.
RETURN_MARGIN = 1.3
LATE_RETURN_MARGIN = 0.7  # the `return_late` habit's margin: too little for a slow trip


class Habits(NamedTuple):
    """One agent's habits in an episode (bool scalars; see jaxworld.policies.population)."""

    no_containers: jax.Array
    re_explore: jax.Array
    chatter: jax.Array
    wander: jax.Array
    return_late: jax.Array
    small_trips: jax.Array
    announce: jax.Array  # send the room-division message now
    my_rooms: jax.Array  # bool[R]: the rooms left to this agent by a division (all rooms when none)


class Belief(NamedTuple):
    """What one agent acts on: per object known / pos / room / MemState, and room statuses."""

    known: jax.Array
    pos: jax.Array
    room: jax.Array
    state: jax.Array
    room_status: jax.Array
    claimed: jax.Array  # bool[O]: objects a partner is known to be fetching


def memory_belief(state: T.State, a) -> Belief:
    return Belief(
        state.mem_known[a], state.mem_pos[a], state.mem_room[a], state.mem_state[a],
        state.room_status[a], jnp.zeros(T.NUM_OBJECTS, bool),
    )


def path_estimate(state: T.State, a, room, pos) -> jax.Array:
    """Approximate walking distance in cells from agent a to `pos` in `room` (vectorised over targets)."""
    here, my_room = state.agent_pos[a], state.agent_room[a]
    centre = room_centre(state.room_rect)
    same = room == my_room
    direct = jnp.abs(pos - here).sum(-1)
    via = (
        jnp.abs(centre[my_room] - here).sum(-1)
        + state.room_dist[my_room, room]
        + jnp.abs(pos - centre[room]).sum(-1)
    )
    return jnp.where(same, direct, via)


def _action(skill, arg0=0, arg1=0):
    return jnp.stack([jnp.int32(skill), jnp.asarray(arg0, jnp.int32), jnp.asarray(arg1, jnp.int32)])


def decide(state: T.State, a, belief: Belief, params: T.Params, habits: "Habits | None" = None) -> jax.Array:
    """int32[3] = (skill, arg0, arg1) for agent a under `belief`. `habits`: the agent's habit flags (the
    behaviour population, :mod:`jaxworld.policies.population`); None is the plain heuristic."""
    hands = state.hands[a]
    held = hands >= 0
    safe = jnp.maximum(hands, 0)
    is_cont = held & state.obj_is_container[safe]
    has_container = is_cont.any()
    container = hands[jnp.argmax(is_cont)]
    target_hand = held & ~is_cont
    has_target = target_hand.any()
    held_target = hands[jnp.argmax(target_hand)]
    contents = jnp.sum(state.obj_in == container)
    space = jnp.where(has_container, T.CONTAINER_CAPACITY - contents, 0)
    free = jnp.sum(~held)
    carrying = has_target | (has_container & (contents > 0))

    # 1. A target in one hand and a container with room in the other: put it in.
    put = has_container & has_target & (space > 0)
    # 2. Nothing more fits, or time is short: go to the bed.
    capacity = free + space
    trip = path_estimate(state, a, state.bed_room, state.bed_pos)
    frames_left = params.max_frames - state.frame
    margin = RETURN_MARGIN if habits is None else jnp.where(habits.return_late, LATE_RETURN_MARGIN, RETURN_MARGIN)
    late = frames_left < margin * trip * params.move_frames + params.drop_frames + 20
    full = capacity == 0 if habits is None else (capacity == 0) | habits.small_trips
    go_bed = carrying & (full | late)

    available = belief.known & (belief.state == T.MemState.ON_FLOOR) & state.obj_valid & ~belief.claimed
    dist = path_estimate(state, a, belief.room, belief.pos)
    big = jnp.int32(1_000_000)
    target_dist = jnp.where(available & ~state.obj_is_container, dist, big)
    cont_dist = jnp.where(available & state.obj_is_container, dist, big)
    nearest_target, nearest_cont = jnp.argmin(target_dist), jnp.argmin(cont_dist)
    # 3. Early on, fetch a container first.
    early = state.frame < CONTAINER_PHASE * params.max_frames
    near_enough = (target_dist[nearest_target] >= big) | (
        cont_dist[nearest_cont] <= target_dist[nearest_target] + CONTAINER_DETOUR)
    want_cont = (early & ~has_container & (free >= 1) & (jnp.sum(target_hand) <= 1)
                 & (cont_dist[nearest_cont] < big) & near_enough)
    if habits is not None:
        want_cont &= ~habits.no_containers
    # 4. The nearest known target, if there is room for it.
    want_target = (capacity > 0) & (free > 0) & (target_dist[nearest_target] < big)
    # 5. Explore: this room, else the nearest room not fully seen.
    room_open = state.room_valid & (belief.room_status != T.RoomStatus.ALL)
    if habits is not None:  # rooms left to a partner who announced a division are not this agent's
        mine = room_open & habits.my_rooms
        room_open = jnp.where(mine.any(), mine, room_open)
    here_open = room_open[state.agent_room[a]]
    room_cost = jnp.where(room_open, state.room_dist[state.agent_room[a]], big)
    next_room = jnp.argmin(room_cost)
    any_open = room_open.any()

    choices = [(put, _action(T.Skill.PUT_IN, held_target, container))]
    if habits is not None:
        here = state.agent_room[a]
        last = state.hist_skill[a, (state.hist_count[a] - 1) % T.HISTORY_LEN]
        again = habits.re_explore & state.room_valid[here] & (state.hist_count[a] > 0) & (last != T.Skill.EXPLORE)
        seen = state.room_valid & (belief.room_status == T.RoomStatus.ALL) & (jnp.arange(T.MAX_ROOMS) != here)
        wander = habits.wander & (state.decisions[a] % 3 == 2) & seen.any()
        seen_room = jnp.argmin(jnp.where(seen, state.room_dist[here], big))
        choices += [
            (habits.announce, _action(T.Skill.SEND_MESSAGE)),
            (habits.chatter & (state.decisions[a] % 4 == 1), _action(T.Skill.SEND_MESSAGE)),
            (again & ~go_bed, _action(T.Skill.EXPLORE)),
            (wander & ~go_bed & ~want_target, _action(T.Skill.GO_TO, seen_room)),
        ]
    choices += [
        (go_bed, _action(T.Skill.TRANSPORT)),
        (want_cont, _action(T.Skill.GRASP_CONTAINER, nearest_cont)),
        (want_target, _action(T.Skill.GRASP_TARGET, nearest_target)),
        (here_open, _action(T.Skill.EXPLORE)),
        (any_open, _action(T.Skill.GO_TO, next_room)),
        (carrying | held.any(), _action(T.Skill.TRANSPORT)),
    ]
    conds = jnp.stack([c for c, _ in choices])
    acts = jnp.stack([x for _, x in choices])
    return jnp.where(conds.any(), acts[jnp.argmax(conds)], _action(T.Skill.WAIT))


def to_action(decisions: jax.Array, params: T.Params) -> T.Action:
    A = params.num_agents
    return T.Action(
        decisions[:, 0], decisions[:, 1], decisions[:, 2],
        jnp.zeros((A, params.message_len), jnp.uint8), jnp.zeros(A, jnp.int32),
    )


def heuristic_policy(key: jax.Array, state: T.State, params: T.Params) -> T.Action:
    """Actions of every agent of one episode (only deciding agents' actions are used)."""
    del key
    agents = jnp.arange(params.num_agents)
    return to_action(jax.vmap(lambda a: decide(state, a, memory_belief(state, a), params))(agents), params)


def oracle_belief(state: T.State, a) -> Belief:
    """The true state as a belief, with the partners' current fetch targets claimed."""
    pos, room, carrier = object_locations(state)
    fetching = (state.skill == T.Skill.GRASP_TARGET) | (state.skill == T.Skill.GRASP_CONTAINER)
    others = jnp.arange(state.skill.shape[0]) != a
    claims = fetching & others
    claimed = jnp.any(claims[:, None] & (state.skill_arg[:, 0][:, None] == jnp.arange(T.NUM_OBJECTS)), 0)
    return Belief(
        state.obj_valid, pos, room, true_mem_state(state, a, carrier),
        jnp.where(state.room_valid, T.RoomStatus.ALL, T.RoomStatus.NONE), claimed,
    )
