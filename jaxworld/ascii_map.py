"""A house as plain text: walls, doors, the bed, objects and agents (for `jaxworld show` and debugging)."""

from __future__ import annotations

import jax
import numpy as np

from jaxworld import dynamics, episodes
from jaxworld import types as T


def state_text(state: T.State) -> str:
    """Draw one episode's state (numpy or jax arrays). Each cell is 2 characters; walls between rooms
    are drawn on the cell borders: '#' wall, ' ' door."""
    s = jax.tree.map(np.asarray, state)
    valid = np.flatnonzero(s.room_valid)
    width = int(s.room_rect[valid, 2].max())
    height = int(s.room_rect[valid, 3].max())
    room_of = np.full((height, width), -1)
    for r in valid:
        x0, y0, x1, y1 = s.room_rect[r]
        room_of[y0:y1, x0:x1] = r
    doors = set()
    for a in valid:
        for b in valid:
            if s.door_cell[a, b, 0] >= 0:
                doors.add((tuple(s.door_cell[a, b]), tuple(s.door_cell[b, a])))
    canvas = [[" "] * (2 * width + 1) for _ in range(2 * height + 1)]
    for y in range(height):
        for x in range(width):
            cy, cx = 2 * y + 1, 2 * x + 1
            canvas[cy][cx] = "."
            for dx, dy in ((1, 0), (0, 1), (-1, 0), (0, -1)):
                nx, ny = x + dx, y + dy
                outside = not (0 <= nx < width and 0 <= ny < height)
                if outside or room_of[ny, nx] != room_of[y, x]:
                    is_door = ((x, y), (nx, ny)) in doors
                    canvas[cy + dy][cx + dx] = " " if is_door and not outside else "#"
    for y in range(0, 2 * height + 1, 2):
        for x in range(0, 2 * width + 1, 2):
            edges = [canvas[y + dy][x + dx] for dx, dy in ((1, 0), (0, 1), (-1, 0), (0, -1))
                     if 0 <= y + dy <= 2 * height and 0 <= x + dx <= 2 * width]
            canvas[y][x] = "#" if "#" in edges else " "

    def put(x, y, ch):
        canvas[2 * y + 1][2 * x + 1] = ch

    put(*s.bed_pos, "=")
    for o in np.flatnonzero(s.obj_valid & ~s.obj_delivered & (s.obj_holder < 0) & (s.obj_in < 0)):
        put(*s.obj_pos[o], "c" if s.obj_is_container[o] else "t")
    for a in range(s.agent_pos.shape[0]):
        put(*s.agent_pos[a], T.AGENT_NAMES[a][0])
    legend = [
        f"<{T.ROOM_TYPES[s.room_type[r]]}> ({1000 * (r + 1)}): cells x {s.room_rect[r, 0]}-{s.room_rect[r, 2] - 1},"
        f" y {s.room_rect[r, 1]}-{s.room_rect[r, 3] - 1}"
        for r in valid
    ]
    legend.append("= bed, t target, c container, A/B.. agents by initial")
    return "\n".join("".join(row) for row in canvas) + "\n" + "\n".join(legend)


def house_text(episode_id: str, params: T.Params = T.Params()) -> str:
    spec = jax.tree.map(lambda x: x[0], episodes.specs([episode_id]))
    return f"{episode_id}\n" + state_text(jax.jit(dynamics.reset)(spec, params))
