"""Invariants of generated houses (SPEC section 1), over random episode specs."""

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxworld import generator
from jaxworld import types as T

specs = st.builds(
    lambda f, p, l, c, t: T.EpisodeSpec(*(jnp.int32(v) for v in (f, p, l, c, t))),
    st.integers(0, generator.NUM_FAMILIES - 1),
    st.integers(0, 2**30),
    st.integers(0, 2**30),
    st.integers(0, 1),
    st.integers(0, 1),
)


def _reachable(next_hop, valid):
    rooms = np.flatnonzero(valid)
    return all(next_hop[a, b] >= 0 for a in rooms for b in rooms)


@settings(max_examples=60, deadline=None)
@given(spec=specs)
def test_house_invariants(world, spec):
    s = jax.tree.map(np.asarray, world["reset"](spec))
    rooms = np.flatnonzero(s.room_valid)
    assert 6 <= len(rooms) <= 8
    assert list(s.room_type[rooms]).count(T.BEDROOM) == 1
    assert len(set(s.room_type[rooms])) == len(rooms)  # distinct names
    assert s.room_type[s.bed_room] == T.BEDROOM
    # Rooms tile a rectangle without overlap.
    cover = np.zeros((64, 64), int)
    for r in rooms:
        x0, y0, x1, y1 = s.room_rect[r]
        assert x1 - x0 >= 2 and y1 - y0 >= 2
        cover[y0:y1, x0:x1] += 1
    assert cover.max() == 1
    assert _reachable(s.next_hop, s.room_valid)
    # Doors join neighbouring cells of the two rooms they connect.
    for a in rooms:
        for b in rooms:
            if s.door_cell[a, b, 0] >= 0:
                ca, cb = s.door_cell[a, b], s.door_cell[b, a]
                assert np.abs(ca - cb).sum() == 1
                for cell, r in ((ca, a), (cb, b)):
                    x0, y0, x1, y1 = s.room_rect[r]
                    assert x0 <= cell[0] < x1 and y0 <= cell[1] < y1
    # Objects: 10 targets of the task; containers by setting; placement rules.
    targets = np.arange(T.NUM_OBJECTS) < T.NUM_TARGETS
    assert s.obj_valid[targets].all()
    task = int(spec.task)
    names = [T.OBJECT_NAMES[n] for n in s.obj_name[targets]]
    assert set(names) <= set(T.FOOD_TARGETS if task == 0 else T.STUFF_TARGETS)
    conts = np.flatnonzero(s.obj_valid & s.obj_is_container)
    if int(spec.containers) == 0:
        assert len(conts) == 5 and len(set(s.obj_room[conts])) <= 2
    else:
        assert len(conts) == 2 and len(set(s.obj_room[conts])) == 1
    assert set(T.OBJECT_NAMES[n] for n in s.obj_name[conts]) <= set(
        T.FOOD_CONTAINERS if task == 0 else T.STUFF_CONTAINERS
    )
    banned = T.OFFICE if task == 0 else T.KITCHEN
    assert not np.isin(s.room_type[s.obj_room[conts]], [banned, T.BEDROOM]).any()
    live = np.flatnonzero(s.obj_valid)
    assert (s.obj_room[live] != s.bed_room).all()
    for o in live:
        x0, y0, x1, y1 = s.room_rect[s.obj_room[o]]
        assert x0 <= s.obj_pos[o, 0] < x1 and y0 <= s.obj_pos[o, 1] < y1
    ids = list(s.obj_id[live]) + [int(s.bed_id)]
    assert len(set(ids)) == len(ids)
    # Agents start inside one room that is not the Bedroom.
    assert len(set(s.agent_room)) == 1 and s.agent_room[0] != s.bed_room
    for a in range(s.agent_pos.shape[0]):
        x0, y0, x1, y1 = s.room_rect[s.agent_room[a]]
        assert x0 <= s.agent_pos[a, 0] < x1 and y0 <= s.agent_pos[a, 1] < y1


def test_families_are_6_to_8_rooms_and_distinct():
    sizes = generator.FAMILY_SLOT_ROOM.max(1) + 1
    assert set(sizes) == {6, 7, 8}
    assert len({tuple(t) for t in generator.FAMILY_SLOT_ROOM}) == generator.NUM_FAMILIES
