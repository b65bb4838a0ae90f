"""Top-down pictures of episodes, drawn with PIL from recorded states (off the hot path).

    jaxworld render tw1-f04-p4024377-l0-enough-food --agents heuristic -o ep.gif --png frames/
"""

from __future__ import annotations

import functools
import os

import jax
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from jaxworld import dynamics, episodes, html_view, policies
from jaxworld import types as T
from jaxworld.messages import decode

CELL = 26
MARGIN = 8
HEADER = 30
BUBBLE_FRAMES = 150  # a message stays on screen this long

ROOM_COLOURS = {
    "Livingroom": (236, 226, 198), "Kitchen": (214, 236, 214), "Bedroom": (232, 214, 236),
    "Office": (214, 226, 240), "Bathroom": (210, 238, 240), "Diningroom": (245, 222, 205),
    "Storeroom": (226, 226, 226), "Hallway": (240, 238, 218),
}
AGENT_COLOURS = [(214, 48, 49), (9, 132, 227), (0, 148, 50), (253, 150, 68), (108, 92, 231),
                 (232, 67, 147), (0, 184, 148), (99, 110, 114)]
TARGET_COLOUR = {0: (230, 126, 34), 1: (41, 128, 185)}  # food, stuff
CONTAINER_COLOUR = (39, 174, 96)
WALL = (45, 52, 54)


@functools.lru_cache(maxsize=4)
def _font(size: int):
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1
        return ImageFont.load_default()


def _cell_box(x, y, pad=0):
    x0 = MARGIN + x * CELL + pad
    y0 = HEADER + MARGIN + y * CELL + pad
    return (x0, y0, x0 + CELL - 1 - 2 * pad, y0 + CELL - 1 - 2 * pad)


def draw_state(s, params: T.Params) -> Image.Image:
    """One picture of a single-episode state (numpy arrays)."""
    valid = np.flatnonzero(s.room_valid)
    width = int(s.room_rect[valid, 2].max())
    height = int(s.room_rect[valid, 3].max())
    img = Image.new("RGB", (2 * MARGIN + width * CELL, HEADER + 2 * MARGIN + height * CELL), "white")
    d = ImageDraw.Draw(img)
    small, label_font = _font(10), _font(11)
    task = int(s.spec.task)
    delivered = int((s.obj_delivered & ~s.obj_is_container).sum())
    d.text((MARGIN, 8), f"frame {int(s.frame)}/{params.max_frames}   delivered {delivered}/{T.NUM_TARGETS}"
           f"   task {T.TASKS[task]}", fill=WALL, font=_font(14))
    # Legend, right-aligned in the header.
    lx = img.width - MARGIN - 190
    d.ellipse((lx, 10, lx + 10, 20), fill=TARGET_COLOUR[task], outline=WALL)
    d.text((lx + 14, 8), "target", fill=WALL, font=label_font)
    d.rectangle((lx + 60, 10, lx + 70, 20), fill=CONTAINER_COLOUR, outline=WALL)
    d.text((lx + 74, 8), "container (load)", fill=WALL, font=label_font)

    for r in valid:
        x0, y0, x1, y1 = (int(v) for v in s.room_rect[r])
        name = T.ROOM_TYPES[int(s.room_type[r])]
        a = _cell_box(x0, y0)
        b = _cell_box(x1 - 1, y1 - 1)
        d.rectangle((a[0], a[1], b[2], b[3]), fill=ROOM_COLOURS[name])
    # Walls on cell borders between different rooms, with gaps at doors.
    room_of = np.full((height, width), -1)
    for r in valid:
        x0, y0, x1, y1 = s.room_rect[r]
        room_of[y0:y1, x0:x1] = r
    doors = {(tuple(s.door_cell[a, b]), tuple(s.door_cell[b, a])) for a in valid for b in valid
             if s.door_cell[a, b, 0] >= 0}
    for y in range(height):
        for x in range(width):
            for dx, dy in ((1, 0), (0, 1), (-1, 0), (0, -1)):
                nx, ny = x + dx, y + dy
                outside = not (0 <= nx < width and 0 <= ny < height)
                if not outside and (room_of[ny, nx] == room_of[y, x] or ((x, y), (nx, ny)) in doors):
                    continue
                bx0, by0, bx1, by1 = _cell_box(x, y)
                if dx == 1:
                    seg = (bx1, by0, bx1, by1)
                elif dx == -1:
                    seg = (bx0, by0, bx0, by1)
                elif dy == 1:
                    seg = (bx0, by1, bx1, by1)
                else:
                    seg = (bx0, by0, bx1, by0)
                d.line(seg, fill=WALL, width=3)
    room_labels = []
    for r in valid:
        x0, y0 = int(s.room_rect[r, 0]), int(s.room_rect[r, 1])
        bx, by, _, _ = _cell_box(x0, y0)
        room_labels.append((bx + 3, by + 2, f"{T.ROOM_TYPES[int(s.room_type[r])]} ({1000 * (r + 1)})"))

    bx = _cell_box(*(int(v) for v in s.bed_pos), pad=1)
    d.rectangle((bx[0] - CELL // 2, bx[1], bx[2] + CELL // 2, bx[3]), fill=(141, 110, 99), outline=WALL)
    d.text((bx[0] - CELL // 2 + 3, bx[1] + 6), f"bed {delivered}", fill="white", font=small)

    # Objects lying on the floor; several on a cell are fanned out.
    per_cell: dict[tuple[int, int], int] = {}
    labels: list[tuple[int, int, str]] = []
    for o in np.flatnonzero(s.obj_valid & ~s.obj_delivered & (s.obj_holder < 0) & (s.obj_in < 0)):
        x, y = (int(v) for v in s.obj_pos[o])
        k = per_cell.get((x, y), 0)
        per_cell[(x, y)] = k + 1
        b = _cell_box(x, y, pad=6)
        off = 4 * k
        box = (b[0] + off, b[1] + off, b[2] + off - 4, b[3] + off - 4)
        if s.obj_is_container[o]:
            d.rectangle(box, fill=CONTAINER_COLOUR, outline=WALL)
        else:
            d.ellipse(box, fill=TARGET_COLOUR[task], outline=WALL)
        labels.append((b[0] - 4, b[3] + 1 + 9 * k, f"{T.OBJECT_NAMES[int(s.obj_name[o])]} {int(s.obj_id[o])}"))
    for x, y, text in labels:  # after all glyphs, so that no glyph covers a name
        d.text((x, y), text, fill=WALL, font=_font(8))
    for x, y, text in room_labels:  # room names over everything on the floor
        tw = d.textlength(text, font=label_font)
        d.rectangle((x - 1, y, x + tw + 1, y + 12), fill=(255, 255, 255))
        d.text((x, y), text, fill=WALL, font=label_font)

    recent = _recent_messages(s)
    for a in range(s.agent_pos.shape[0]):
        x, y = (int(v) for v in s.agent_pos[a])
        b = _cell_box(x, y, pad=2)
        d.ellipse(b, fill=AGENT_COLOURS[a % len(AGENT_COLOURS)], outline=WALL, width=2)
        d.text((b[0] + 7, b[1] + 5), T.AGENT_NAMES[a][0], fill="white", font=label_font)
        # What it holds: a small glyph per hand, with the container's load as a number.
        for h, o in enumerate(s.hands[a]):
            if o < 0:
                continue
            gx = b[2] - 2 if h else b[0] - 8
            g = (gx, b[1] - 6, gx + 9, b[1] + 3)
            if s.obj_is_container[o]:
                d.rectangle(g, fill=CONTAINER_COLOUR, outline=WALL)
                d.text((g[0] + 2, g[1] - 1), str(int((s.obj_in == o).sum())), fill="white", font=small)
            else:
                d.ellipse(g, fill=TARGET_COLOUR[task], outline=WALL)
        if a in recent:
            text = recent[a][:48] + ("..." if len(recent[a]) > 48 else "")
            tw = d.textlength(text, font=small)
            x0 = min(max(MARGIN, b[0] - tw / 2), img.width - tw - MARGIN - 6)
            y0 = max(HEADER, b[1] - 22)
            d.rounded_rectangle((x0, y0, x0 + tw + 6, y0 + 14), radius=4, fill="white", outline=WALL)
            d.text((x0 + 3, y0 + 1), text, fill=WALL, font=small)
    return img


def _recent_messages(s) -> dict[int, str]:
    out = {}
    count, cap = int(s.msg_count), s.msg_len.shape[0]
    for n in range(max(0, count - cap), count):
        slot = n % cap
        if int(s.frame) - int(s.msg_frame[slot]) <= BUBBLE_FRAMES:
            out[int(s.msg_sender[slot])] = decode(s.msg_bytes[slot], s.msg_len[slot])
    return out


@functools.lru_cache(maxsize=8)
def _recorder(agents: tuple[str, ...], params: T.Params, every: int):
    policy = policies.team_policy(agents)
    steps = -(-params.max_frames // every)

    def run(spec):
        state = dynamics.reset(spec, params)
        key = jax.random.key(0)

        def frame(s, _):
            act = policy(key, s, params)
            s = dynamics.apply_actions(s, act, dynamics.needs_decision(s), params)
            return dynamics.frame_step(s, params), None

        def chunk(s, _):
            s, _ = jax.lax.scan(frame, s, None, length=every)
            return s, s

        _, states = jax.lax.scan(chunk, state, None, length=steps)
        return state, states

    return jax.jit(run)


def record(episode_id: str, agents: tuple[str, ...] = ("heuristic",), params: T.Params = T.Params(),
           every: int = 10) -> list:
    """States of one episode every `every` frames (numpy), until it ends."""
    params = policies.with_oracle_seats(params, tuple(agents))
    spec = jax.tree.map(lambda x: x[0], episodes.specs([episode_id]))
    first, states = jax.device_get(_recorder(tuple(agents), params, every)(spec))
    out = [first]
    for i in range(states.frame.shape[0]):
        s = jax.tree.map(lambda x: x[i], states)
        out.append(s)
        if s.done:
            break
    return out


def record_trace(run_dir: str, episode_id: str) -> tuple[list, T.Params]:
    """States of one traced episode (any seats, LLM ones too), one at each decision and the last one, and
    the world params of its run: replayed from the trace (jaxworld.html_view.replay)."""
    rp = html_view.replay(html_view.find_record(run_dir, episode_id))
    return rp.states, rp.params


def save(frames: list, params: T.Params, gif: str | None = None, png_dir: str | None = None,
         fps: int = 10) -> list[str]:
    """Write a GIF and/or numbered PNG frames; returns the paths written."""
    images = [draw_state(s, params) for s in frames]
    written = []
    if gif:
        images[0].save(gif, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0,
                       optimize=False)
        written.append(gif)
    if png_dir:
        os.makedirs(png_dir, exist_ok=True)
        for i, im in enumerate(images):
            path = os.path.join(png_dir, f"frame_{i:04d}.png")
            im.save(path)
            written.append(path)
    return written
