"""Procedural houses: floorplan families, geometry, doors, rooms and object placement, in pure JAX.

A house is a 2 x 4 grid of slots; a floorplan *family* merges 0-2 disjoint pairs of neighbouring slots
into one room (6-8 rooms). Within a family the `floorplan` seed draws column widths, row heights and the
doors (a random spanning tree of the room graph plus some extra doors); the `layout` seed places the bed,
targets, containers and agents under the rules of SPEC section 1.
"""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np

from jaxworld import types as T

_SLOTS = T.SLOT_ROWS * T.SLOT_COLS
# Neighbouring slot pairs (s1, s2, vertical?) in the 2 x 4 grid.
_SLOT_EDGES = np.array(
    [(r * T.SLOT_COLS + c, r * T.SLOT_COLS + c + 1, 0) for r in range(T.SLOT_ROWS) for c in range(T.SLOT_COLS - 1)]
    + [(c, T.SLOT_COLS + c, 1) for c in range(T.SLOT_COLS)],
    dtype=np.int32,
)
EXTRA_DOOR_PROBABILITY = 0.35
TARGET_ROOMS = 3  # rooms the ten targets are spread over


def _family_templates() -> np.ndarray:
    """Slot -> room maps of every family: all sets of at most 2 disjoint slot merges, in a fixed order."""
    templates = []
    edges = [tuple(e[:2]) for e in _SLOT_EDGES]
    for n_merges in range(3):
        for merges in itertools.combinations(edges, n_merges):
            slots = [s for m in merges for s in m]
            if len(set(slots)) != len(slots):
                continue
            owner = list(range(_SLOTS))
            for a, b in merges:
                owner[b] = owner[a]
            firsts = sorted(set(owner))
            templates.append([firsts.index(o) for o in owner])
    return np.array(templates, dtype=np.int32)


FAMILY_SLOT_ROOM = _family_templates()
NUM_FAMILIES = len(FAMILY_SLOT_ROOM)
# Held-out floorplan families: every fifth one is reserved for the test splits.
TEST_FAMILIES = tuple(f for f in range(NUM_FAMILIES) if f % 5 == 4)
TRAIN_FAMILIES = tuple(f for f in range(NUM_FAMILIES) if f % 5 != 4)


def _masked_choice(key: jax.Array, mask: jax.Array) -> jax.Array:
    """Uniform index among the True entries of `mask` (which must have one)."""
    return jax.random.categorical(key, jnp.where(mask, 0.0, -jnp.inf))


def _geometry(key: jax.Array, family: jax.Array, params: T.Params):
    slot_room = jnp.asarray(FAMILY_SLOT_ROOM)[family]
    num_rooms = slot_room.max() + 1
    k_w, k_h, k_weight, k_extra, k_door = jax.random.split(key, 5)
    widths = jax.random.randint(k_w, (T.SLOT_COLS,), params.min_room_size, params.max_room_size + 1)
    heights = jax.random.randint(k_h, (T.SLOT_ROWS,), params.min_room_size, params.max_room_size + 1)
    xs = jnp.concatenate([jnp.zeros(1, jnp.int32), jnp.cumsum(widths)])
    ys = jnp.concatenate([jnp.zeros(1, jnp.int32), jnp.cumsum(heights)])
    slot_r = jnp.arange(_SLOTS) // T.SLOT_COLS
    slot_c = jnp.arange(_SLOTS) % T.SLOT_COLS
    slot_rect = jnp.stack([xs[slot_c], ys[slot_r], xs[slot_c + 1], ys[slot_r + 1]], axis=1)

    rooms = jnp.arange(T.MAX_ROOMS)
    member = slot_room[None, :] == rooms[:, None]  # [R, S]
    room_valid = rooms < num_rooms
    big = 10_000
    x0 = jnp.where(member, slot_rect[None, :, 0], big).min(1)
    y0 = jnp.where(member, slot_rect[None, :, 1], big).min(1)
    x1 = jnp.where(member, slot_rect[None, :, 2], -big).max(1)
    y1 = jnp.where(member, slot_rect[None, :, 3], -big).max(1)
    room_rect = jnp.where(room_valid[:, None], jnp.stack([x0, y0, x1, y1], 1), 0)

    # Doors: Prim's spanning tree over random edge weights, then extra doors between unconnected pairs.
    e_s1, e_s2, e_vert = (jnp.asarray(_SLOT_EDGES[:, i]) for i in range(3))
    e_ra, e_rb = slot_room[e_s1], slot_room[e_s2]
    candidate = e_ra != e_rb
    weight = jax.random.uniform(k_weight, (len(_SLOT_EDGES),))

    def prim_step(_, carry):
        in_tree, chosen = carry
        crossing = candidate & (in_tree[e_ra] != in_tree[e_rb])
        best = jnp.argmin(jnp.where(crossing, weight, jnp.inf))
        ok = crossing[best]
        chosen = chosen.at[best].set(chosen[best] | ok)
        in_tree = in_tree.at[e_ra[best]].set(True).at[e_rb[best]].set(True) & (ok | in_tree)
        return in_tree, chosen

    in_tree0 = rooms == 0
    _, chosen = jax.lax.fori_loop(
        0, T.MAX_ROOMS - 1, prim_step, (in_tree0, jnp.zeros(len(_SLOT_EDGES), bool))
    )
    connected = jnp.zeros((T.MAX_ROOMS, T.MAX_ROOMS), bool)
    connected = connected.at[e_ra, e_rb].max(chosen).at[e_rb, e_ra].max(chosen)
    extra_draw = jax.random.uniform(k_extra, (len(_SLOT_EDGES),)) < EXTRA_DOOR_PROBABILITY

    def extra_step(e, carry):
        chosen, connected = carry
        add = candidate[e] & extra_draw[e] & ~connected[e_ra[e], e_rb[e]]
        chosen = chosen.at[e].set(chosen[e] | add)
        connected = connected.at[e_ra[e], e_rb[e]].max(add).at[e_rb[e], e_ra[e]].max(add)
        return chosen, connected

    chosen, connected = jax.lax.fori_loop(0, len(_SLOT_EDGES), extra_step, (chosen, connected))

    # Door position along the shared wall of the two slots, away from the corners.
    r1 = slot_rect[e_s1]
    u = jax.random.uniform(k_door, (len(_SLOT_EDGES),))
    along_lo = jnp.where(e_vert == 1, r1[:, 0], r1[:, 1]) + 1
    along_hi = jnp.where(e_vert == 1, r1[:, 2], r1[:, 3]) - 1
    along = along_lo + jnp.floor(u * (along_hi - along_lo)).astype(jnp.int32)
    cell_a = jnp.where(
        (e_vert == 1)[:, None],
        jnp.stack([along, r1[:, 3] - 1], 1),
        jnp.stack([r1[:, 2] - 1, along], 1),
    )
    cell_b = jnp.where(
        (e_vert == 1)[:, None], jnp.stack([along, r1[:, 3]], 1), jnp.stack([r1[:, 2], along], 1)
    )
    drop_ra = jnp.where(chosen, e_ra, T.MAX_ROOMS)  # out of range: scatter drops it
    drop_rb = jnp.where(chosen, e_rb, T.MAX_ROOMS)
    door_cell = jnp.full((T.MAX_ROOMS, T.MAX_ROOMS, 2), -1, jnp.int32)
    door_cell = door_cell.at[drop_ra, drop_rb].set(cell_a, mode="drop")
    door_cell = door_cell.at[drop_rb, drop_ra].set(cell_b, mode="drop")

    next_hop, room_dist = _shortest_paths(room_rect, door_cell)
    return room_rect, room_valid, num_rooms, door_cell, next_hop, room_dist


def room_centre(room_rect: jax.Array) -> jax.Array:
    """Centre cell of each room (works on [..., 4] rects)."""
    return jnp.stack(
        [(room_rect[..., 0] + room_rect[..., 2] - 1) // 2, (room_rect[..., 1] + room_rect[..., 3] - 1) // 2], -1
    )


def _shortest_paths(room_rect: jax.Array, door_cell: jax.Array):
    """Floyd-Warshall on the room graph, edge length = centre -> door -> centre in cells."""
    centre = room_centre(room_rect)
    has_door = door_cell[..., 0] >= 0
    to_door = jnp.abs(centre[:, None, :] - door_cell).sum(-1)  # [a, b]: centre of a -> its door to b
    inf = jnp.int32(1_000_000)
    w = jnp.where(has_door, to_door + 1 + to_door.T, inf)
    eye = jnp.eye(T.MAX_ROOMS, dtype=bool)
    dist = jnp.where(eye, 0, w)
    rooms = jnp.arange(T.MAX_ROOMS)
    nxt = jnp.where(has_door, rooms[None, :], -1)
    nxt = jnp.where(eye, rooms[:, None], nxt)

    def relax(k, carry):
        dist, nxt = carry
        via = dist[:, k, None] + dist[None, k, :]
        better = via < dist
        return jnp.where(better, via, dist), jnp.where(better, nxt[:, k, None], nxt)

    dist, nxt = jax.lax.fori_loop(0, T.MAX_ROOMS, relax, (dist, nxt))
    return nxt, jnp.minimum(dist, inf)


def _random_cell(key: jax.Array, rect: jax.Array) -> jax.Array:
    kx, ky = jax.random.split(key)
    x = jax.random.randint(kx, (), rect[0], rect[2])
    y = jax.random.randint(ky, (), rect[1], rect[3])
    return jnp.stack([x, y])


def spec_keys(spec: T.EpisodeSpec) -> tuple[jax.Array, jax.Array]:
    """The floorplan key and the layout key of an episode; stable across runs and batch positions.

    The layout key does not depend on the container setting (only the containers' placement does, see
    `generate`): an episode and its `rare` twin share rooms, targets and starts, so that a paired
    comparison of the settings changes nothing else."""
    base = jax.random.key(T.WORLD_VERSION)
    floor_key = jax.random.fold_in(jax.random.fold_in(base, spec.family), spec.floorplan)
    layout_key = jax.random.fold_in(jax.random.fold_in(floor_key, 1), spec.layout)
    layout_key = jax.random.fold_in(layout_key, spec.task)
    return floor_key, layout_key


def _rooms_by_preference(key: jax.Array, first: jax.Array, then: jax.Array) -> jax.Array:
    """A random order of the rooms: those in `first`, then those in `then`, then the rest."""
    u = jax.random.uniform(key, first.shape)
    return jnp.argsort(jnp.where(first, u, jnp.where(then, 2.0 + u, 4.0 + u)))


def generate(spec: T.EpisodeSpec, params: T.Params) -> T.State:
    """Build the initial state of one episode from its spec. Pure; vmap it for batches.

    Where things go (world version 1; BENCHMARKS.md, "world v1", has the sweep behind it): the agents
    start in a random room and the Bedroom is the room farthest from it; the targets lie in
    TARGET_ROOMS rooms, drawn from the half of the rooms farthest from the bed, so that a trip to the bed
    is long and a full load (a container) saves trips; `enough` puts its containers in (up to) two of
    the target rooms, `rare` its two in one room away from the targets."""
    floor_key, layout_key = spec_keys(spec)
    room_rect, room_valid, num_rooms, door_cell, next_hop, room_dist = _geometry(floor_key, spec.family, params)
    rooms = jnp.arange(T.MAX_ROOMS)
    keys = jax.random.split(layout_key, 12)

    # The start room, and the Bedroom as far from it as the house allows.
    start_room = _masked_choice(keys[9], room_valid)
    bed_room = jnp.argmax(jnp.where(room_valid, room_dist[start_room], -1)).astype(jnp.int32)
    # Room types: one Bedroom, the other rooms get distinct other types.
    others = jnp.asarray([t for t in range(len(T.ROOM_TYPES)) if t != T.BEDROOM])
    perm = jax.random.permutation(keys[1], others)
    slot_of_room = jnp.cumsum(room_valid & (rooms != bed_room)) - 1
    room_type = jnp.where(rooms == bed_room, T.BEDROOM, perm[jnp.clip(slot_of_room, 0, len(others) - 1)])
    room_type = jnp.where(room_valid, room_type, -1)
    bed_pos = room_centre(room_rect[bed_room])

    placeable = room_valid & (rooms != bed_room)
    is_food = spec.task == 0
    banned_type = jnp.where(is_food, T.OFFICE, T.KITCHEN)
    container_room_ok = placeable & (room_type != banned_type)

    # Targets: 10 of the task's kinds in TARGET_ROOMS rooms, from the far half (from the bed) first.
    from_bed = jnp.where(placeable, room_dist[bed_room], -1)
    median = jnp.sort(jnp.where(placeable, from_bed, 10**6))[placeable.sum() // 2]
    target_room_order = _rooms_by_preference(keys[0], placeable & (from_bed >= median), placeable)
    n_target_rooms = jnp.minimum(TARGET_ROOMS, placeable.sum())
    target_rooms = target_room_order[jax.random.randint(keys[2], (T.NUM_TARGETS,), 0, n_target_rooms)]
    target_kind = jax.random.randint(keys[3], (T.NUM_TARGETS,), 0, len(T.FOOD_TARGETS))
    target_name = target_kind + jnp.asarray(T.TARGET_NAME_OFFSET)[spec.task]

    # Containers: "enough" = 5 over (at most) 2 rooms, target rooms first; "rare" = 2 in 1 room, away
    # from the targets when the house allows. Only this placement depends on the setting.
    rare = spec.containers == 1
    container_key = jax.random.split(jax.random.fold_in(layout_key, 100 + spec.containers), 2)
    n_containers = jnp.where(rare, 2, T.MAX_CONTAINERS)
    has_target = jnp.zeros(T.MAX_ROOMS, bool).at[target_rooms].set(True)
    room_order = _rooms_by_preference(
        container_key[0], container_room_ok & jnp.where(rare, ~has_target, has_target), container_room_ok)
    n_ok = container_room_ok.sum()
    n_container_rooms = jnp.minimum(jnp.where(rare, 1, 2), n_ok)
    pick = jax.random.randint(container_key[1], (T.MAX_CONTAINERS,), 0, n_container_rooms)
    pick = pick.at[1].set(jnp.where(n_container_rooms > 1, 1, 0))  # both rooms get one when there are two
    container_rooms = room_order[pick]
    container_kind = jax.random.randint(keys[6], (T.MAX_CONTAINERS,), 0, len(T.FOOD_CONTAINERS))
    container_name = container_kind + jnp.asarray(T.CONTAINER_NAME_OFFSET)[spec.task]

    obj_room = jnp.concatenate([target_rooms, container_rooms]).astype(jnp.int32)
    obj_pos = jax.vmap(_random_cell)(jax.random.split(keys[7], T.NUM_OBJECTS), room_rect[obj_room])
    obj_name = jnp.concatenate([target_name, container_name]).astype(jnp.int32)
    obj_is_container = jnp.arange(T.NUM_OBJECTS) >= T.NUM_TARGETS
    obj_valid = ~obj_is_container | (jnp.arange(T.NUM_OBJECTS) - T.NUM_TARGETS < n_containers)
    ids = (jax.random.permutation(keys[8], 900)[: T.NUM_OBJECTS + 1] + 100).astype(jnp.int32)

    # Agents start in the start room, on random cells.
    A = params.num_agents
    agent_pos = jax.vmap(_random_cell, in_axes=(0, None))(jax.random.split(keys[10], A), room_rect[start_room])
    L, M, O, R = params.message_len, params.message_capacity, T.NUM_OBJECTS, T.MAX_ROOMS
    i32 = jnp.int32
    return T.State(
        spec=spec,
        room_rect=room_rect.astype(i32),
        room_valid=room_valid,
        room_type=room_type.astype(i32),
        door_cell=door_cell,
        next_hop=next_hop.astype(i32),
        room_dist=room_dist.astype(i32),
        bed_room=bed_room.astype(i32),
        bed_pos=bed_pos.astype(i32),
        bed_id=ids[-1],
        obj_valid=obj_valid,
        obj_is_container=obj_is_container,
        obj_name=obj_name,
        obj_id=ids[:-1],
        obj_pos=obj_pos.astype(i32),
        obj_room=obj_room,
        obj_holder=jnp.full(O, -1, i32),
        obj_in=jnp.full(O, -1, i32),
        obj_delivered=jnp.zeros(O, bool),
        agent_pos=agent_pos.astype(i32),
        agent_room=jnp.full(A, start_room, i32),
        hands=jnp.full((A, 2), -1, i32),
        skill=jnp.zeros(A, i32),
        skill_arg=jnp.zeros((A, 2), i32),
        skill_start=jnp.zeros(A, i32),
        busy=jnp.zeros(A, i32),
        outcome=jnp.full(A, int(T.Outcome.SUCCESS), i32),  # int(): an enum fill value makes a weak type
        new_seen=jnp.zeros(A, bool),
        pending_msg=jnp.zeros((A, L), jnp.uint8),
        pending_len=jnp.zeros(A, i32),
        mem_known=jnp.zeros((A, O), bool),
        mem_pos=jnp.zeros((A, O, 2), i32),
        mem_room=jnp.full((A, O), -1, i32),
        mem_state=jnp.zeros((A, O), i32),
        mem_frame=jnp.full((A, O), -1, i32),
        room_status=jnp.zeros((A, R), i32),
        seen_agent_frame=jnp.full((A, A), -1, i32),
        seen_agent_room=jnp.full((A, A), -1, i32),
        seen_agent_hands=jnp.full((A, A, 2), -1, i32),
        msg_bytes=jnp.zeros((M, L), jnp.uint8),
        msg_len=jnp.zeros(M, i32),
        msg_sender=jnp.full(M, -1, i32),
        msg_frame=jnp.full(M, -1, i32),
        msg_count=jnp.zeros((), i32),
        msg_received=jnp.zeros((A, M), bool),
        hist_skill=jnp.zeros((A, T.HISTORY_LEN), i32),
        hist_arg=jnp.zeros((A, T.HISTORY_LEN, 2), i32),
        hist_frame=jnp.full((A, T.HISTORY_LEN), -1, i32),
        hist_outcome=jnp.zeros((A, T.HISTORY_LEN), i32),
        hist_count=jnp.zeros(A, i32),
        frame=jnp.zeros((), i32),
        done=jnp.zeros((), bool),
        decisions=jnp.zeros(A, i32),
        messages_sent=jnp.zeros(A, i32),
        invalid_actions=jnp.zeros(A, i32),
    )
