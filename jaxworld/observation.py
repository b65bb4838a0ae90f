"""Partial observability: what each agent sees this frame, and how its memory is updated."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxworld import types as T


def object_locations(state: T.State):
    """True place of every object: (pos [O, 2], room [O], carrier [O] agent or -1).

    Objects in a container travel with it; delivered objects lie on the bed.
    """
    carrier = jnp.where(state.obj_in >= 0, state.obj_holder[jnp.maximum(state.obj_in, 0)], state.obj_holder)
    carrier = jnp.where(state.obj_delivered, -1, carrier)
    safe = jnp.maximum(carrier, 0)
    pos = jnp.where((carrier >= 0)[:, None], state.agent_pos[safe], state.obj_pos)
    room = jnp.where(carrier >= 0, state.agent_room[safe], state.obj_room)
    pos = jnp.where(state.obj_delivered[:, None], state.bed_pos, pos)
    room = jnp.where(state.obj_delivered, state.bed_room, room)
    return pos, room, carrier


def true_mem_state(state: T.State, agent: jax.Array, carrier: jax.Array) -> jax.Array:
    """The MemState an agent records for each object when it sees it now."""
    return jnp.select(
        [state.obj_delivered, carrier == agent, carrier >= 0, state.obj_in >= 0],
        [T.MemState.DELIVERED, T.MemState.HELD_BY_ME, T.MemState.HELD_BY_OTHER, T.MemState.IN_CONTAINER],
        T.MemState.ON_FLOOR,
    ).astype(jnp.int32)


def _in_view(agent_pos, agent_room, pos, room, reveal, radius):
    near = jnp.abs(pos - agent_pos).max(-1) <= radius
    return (room == agent_room) & (near | reveal)


def _visible(state, a, pos, room, carrier, reveal, omniscient, radius):
    """bool[O]: the objects agent a sees now."""
    in_view = _in_view(state.agent_pos[a], state.agent_room[a], pos, room, reveal, radius)
    return state.obj_valid & (in_view | (carrier == a) | omniscient)


def _sees_agents(state, a, reveal, omniscient, radius):
    """bool[A]: the other agents agent a sees now."""
    in_view = _in_view(state.agent_pos[a], state.agent_room[a], state.agent_pos, state.agent_room, reveal, radius)
    return (in_view | omniscient) & (jnp.arange(state.agent_pos.shape[0]) != a)


def _omniscient(params):
    return jnp.isin(jnp.arange(params.num_agents), jnp.asarray(params.omniscient, jnp.int32))


def observe(state: T.State, reveal: jax.Array, params: T.Params) -> T.State:
    """Update every agent's memory with what it sees now. `reveal[a]`: agent a sees its whole room."""
    pos, room, carrier = object_locations(state)
    agents = jnp.arange(params.num_agents)
    r = params.view_radius
    omniscient = _omniscient(params)

    def one(a):
        here, my_room = state.agent_pos[a], state.agent_room[a]
        visible = _visible(state, a, pos, room, carrier, reveal[a], omniscient[a], r)
        new = visible & ~state.mem_known[a]
        seen_state = true_mem_state(state, a, carrier)
        # Looked where an object was and it is not there: it is missing (the partner may have it).
        looked = state.mem_known[a] & ~visible & _in_view(
            here, my_room, state.mem_pos[a], state.mem_room[a], reveal[a], r
        )
        gone = looked & (state.mem_state[a] == T.MemState.ON_FLOOR)
        mem_state = jnp.where(visible, seen_state, jnp.where(gone, T.MemState.MISSING, state.mem_state[a]))
        rect = state.room_rect[my_room]
        # The room is seen whole when its farthest cell is within the view radius.
        far = jnp.maximum(
            jnp.abs(rect[jnp.array([0, 2])] - jnp.array([0, 1]) - here[0]).max(),
            jnp.abs(rect[jnp.array([1, 3])] - jnp.array([0, 1]) - here[1]).max(),
        )
        whole_room = reveal[a] | (far <= r)
        status = state.room_status[a].at[my_room].max(jnp.where(whole_room, T.RoomStatus.ALL, T.RoomStatus.PART))
        status = jnp.where(omniscient[a] & state.room_valid, T.RoomStatus.ALL, status)
        sees_agent = _sees_agents(state, a, reveal[a], omniscient[a], r)
        return dict(
            # Sticky until the agent's next skill starts: moves take several frames.
            new_seen=state.new_seen[a] | jnp.any(new & (carrier != a)),
            mem_known=state.mem_known[a] | visible,
            mem_pos=jnp.where(visible[:, None], pos, state.mem_pos[a]),
            mem_room=jnp.where(visible, room, state.mem_room[a]),
            mem_state=mem_state.astype(jnp.int32),
            mem_frame=jnp.where(visible, state.frame, state.mem_frame[a]),
            room_status=status.astype(jnp.int32),
            seen_agent_frame=jnp.where(sees_agent, state.frame, state.seen_agent_frame[a]),
            seen_agent_room=jnp.where(sees_agent, state.agent_room, state.seen_agent_room[a]),
            seen_agent_hands=jnp.where(sees_agent[:, None], state.hands, state.seen_agent_hands[a]),
        )

    return state._replace(**jax.vmap(one)(agents))


def restamp(state: T.State, frame, when, params: T.Params) -> T.State:
    """What `observe` (without reveal) records at `frame` in a state that it has already observed and in
    which nothing has moved since: only the frames stamped on what is in view change. (Looking again at
    an unchanged scene sees a subset of what was seen, in the same places and states.) `when`: bool,
    restamp at all."""
    pos, room, carrier = object_locations(state)
    r, no_reveal, omniscient = params.view_radius, jnp.zeros((), bool), _omniscient(params)
    agents = jnp.arange(params.num_agents)
    visible = jax.vmap(lambda a: _visible(state, a, pos, room, carrier, no_reveal, omniscient[a], r))(agents)
    sees = jax.vmap(lambda a: _sees_agents(state, a, no_reveal, omniscient[a], r))(agents)
    return state._replace(mem_frame=jnp.where(when & visible, frame, state.mem_frame),
                          seen_agent_frame=jnp.where(when & sees, frame, state.seen_agent_frame))
