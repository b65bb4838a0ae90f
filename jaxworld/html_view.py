"""An HTML episode viewer for trace folders: one self-contained page per episode, and an index of a run.

    jaxworld view runs/eval/react_tiny                                   # index.html + a page per episode
    jaxworld view runs/eval/react_tiny tw1-f04-p4024377-l0-enough-food -o page.html

The traces (schema 2, :mod:`jaxworld.trace`) hold what every agent was shown and chose, not the world's
states. The viewer rebuilds those: it resets the episode from its id with the run's world params and
replays the traced commands, decision by decision (:func:`replay`), checking that each decision falls on
the frame the trace says and that the replay ends with the traced metrics. Any seat replays the same
way, LLM or JAX, since both are traced as commands.

A page carries its data as JSON and draws it with its own script (an SVG map, a timeline, the decision's
prompt, thought, raw answer, parsed option and outcome, messages as bubbles, and the deciding agent's
memory): no network, no server, no files beside it. Text from the trace is only ever set as text, never
as markup, so an answer that holds HTML shows as written.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import html
import json
import os
from typing import Callable

import jax
import numpy as np

from jaxworld import dynamics, episodes
from jaxworld import types as T
from jaxworld.messages import decode
from jaxworld.trace import EpisodeRecord, load_records
from jaxworld.text.menu import Command, command_arrays

SKILL_CODES = {k.name.lower(): int(k) for k in T.Skill}
MEM_STATES = [k.name.lower() for k in T.MemState]
ROOM_STATUS = [k.name.lower() for k in T.RoomStatus]


class ReplayError(ValueError):
    """The traced commands do not reproduce the traced episode (another world version or params)."""


def record_params(rec: EpisodeRecord) -> T.Params:
    """The world Params a record was played with (validated; JSON turned the omniscient tuple into a list)."""
    if rec.world_version != T.WORLD_VERSION:
        raise ReplayError(f"episode {rec.episode_id!r} was played in world version {rec.world_version}; this "
                          f"jaxworld is world version {T.WORLD_VERSION} and cannot replay it")
    fields = {f.name for f in dataclasses.fields(T.Params)}
    unknown = sorted(set(rec.params) - fields)
    if unknown:
        raise ReplayError(f"episode {rec.episode_id!r}: unknown world params {unknown} in the trace; "
                          f"allowed: {', '.join(sorted(fields))}")
    values = dict(rec.params)
    if "omniscient" in values:
        values["omniscient"] = tuple(values["omniscient"])
    return T.Params(**values)


def _world(params: T.Params) -> tuple[Callable, Callable]:
    reset, step = _programs()
    return functools.partial(reset, params=params), functools.partial(step, params=params)


@functools.lru_cache(maxsize=1)
def _programs() -> tuple[Callable, Callable]:
    return (jax.jit(dynamics.reset),
            jax.jit(lambda s, a, params: dynamics.step_until_decision(s, a, params)))


@dataclasses.dataclass
class Replay:
    """The states of a replayed episode: `states[k]` is the world when the k-th group of agents decided
    (numpy), the last one the state the episode ended in; `at[i]` is the state of decision i."""

    record: EpisodeRecord
    params: T.Params
    states: list
    at: list[int]


def _command(skill: str, arg0: int, arg1: int, text: str) -> Command:
    # A traced skill that is no skill ("invalid", "none") replays as code 0, which the world fails as invalid.
    return Command(SKILL_CODES.get(skill, 0), arg0, arg1, text)


def replay(rec: EpisodeRecord) -> Replay:
    """Replay a traced episode in JAX from its id, its params and the traced commands (ReplayError when the
    replay and the trace disagree on a decision's frame or on the final metrics)."""
    params = record_params(rec)
    reset, step = _world(params)
    spec = jax.tree.map(lambda x: x[0], episodes.specs([rec.episode_id]))
    A = params.num_agents
    queues = {a: collections.deque() for a in range(A)}
    for i, d in enumerate(rec.decisions):
        if not 0 <= d.agent < A:
            raise ReplayError(f"episode {rec.episode_id!r}: decision {i} is by agent {d.agent}, the world has {A}")
        queues[d.agent].append(i)
    at = [-1] * len(rec.decisions)
    states = []
    state = reset(spec)
    while True:
        host = jax.device_get(state)
        deciding = np.flatnonzero(dynamics.needs_decision(host))
        if bool(host.done) or not len(deciding) or not any(queues[a] for a in deciding):
            break
        commands = {}
        for a in deciding:
            a = int(a)
            if not queues[a]:
                raise ReplayError(f"episode {rec.episode_id!r}: {T.AGENT_NAMES[a]} decides at frame "
                                  f"{int(host.frame)} in the replay, but the trace has no more decisions of it")
            i = queues[a].popleft()
            d = rec.decisions[i]
            if d.frame != int(host.frame):
                raise ReplayError(f"episode {rec.episode_id!r}: decision {i} ({T.AGENT_NAMES[a]}) is traced at "
                                  f"frame {d.frame}, the replay reaches it at frame {int(host.frame)}")
            c = d.command
            commands[(a,)] = _command(c.skill, c.arg0, c.arg1, c.text)
            at[i] = len(states)
        states.append(host)
        state = step(state, command_arrays(commands, (A,), params))
    states.append(host)
    left = sum(len(q) for q in queues.values())
    if left:
        raise ReplayError(f"episode {rec.episode_id!r}: the replay ended at frame {int(host.frame)} with {left} "
                          f"traced decisions left")
    got = {k: np.asarray(v).item() for k, v in dynamics.metrics(host).items()}
    for key in ("frames", "delivered", "decisions"):
        if key in rec.metrics and rec.metrics[key] != got[key]:
            raise ReplayError(f"episode {rec.episode_id!r}: the trace says {key} = {rec.metrics[key]}, the "
                              f"replay gives {got[key]}")
    return Replay(rec, params, states, at)


# -- page data

def _static(s, params: T.Params) -> dict:
    """What does not change in an episode: rooms, doors, the bed, the objects' names and ids."""
    valid = [int(r) for r in np.flatnonzero(s.room_valid)]
    rooms = [{"index": r, "id": 1000 * (r + 1), "name": T.ROOM_TYPES[int(s.room_type[r])],
              "rect": [int(v) for v in s.room_rect[r]]} for r in valid]
    doors = []
    for a in valid:
        for b in valid:
            if a < b and s.door_cell[a, b, 0] >= 0:
                doors.append([[int(v) for v in s.door_cell[a, b]], [int(v) for v in s.door_cell[b, a]]])
    objects = [{"index": int(o), "id": int(s.obj_id[o]), "name": T.OBJECT_NAMES[int(s.obj_name[o])],
                "container": bool(s.obj_is_container[o])} for o in range(s.obj_valid.shape[0])]
    return {"rooms": rooms, "doors": doors, "bed": [int(v) for v in s.bed_pos], "bed_room": int(s.bed_room),
            "objects": objects, "valid": [bool(v) for v in s.obj_valid],
            "width": max(r["rect"][2] for r in rooms), "height": max(r["rect"][3] for r in rooms),
            "task": T.TASKS[int(s.spec.task)], "agents": list(T.AGENT_NAMES[:params.num_agents]),
            "max_frames": params.max_frames, "targets": T.NUM_TARGETS}


def _snapshot(s) -> dict:
    """One state, as the page draws it: objects, agents, messages so far, and every agent's memory."""
    A = s.agent_pos.shape[0]
    objs = [[int(s.obj_pos[o, 0]), int(s.obj_pos[o, 1]), int(s.obj_room[o]), int(s.obj_holder[o]),
             int(s.obj_in[o]), int(bool(s.obj_delivered[o]))] for o in range(s.obj_valid.shape[0])]
    agents = [{"pos": [int(v) for v in s.agent_pos[a]], "room": int(s.agent_room[a]),
               "hands": [int(h) for h in s.hands[a]],
               "skill": T.Skill(int(s.skill[a])).name.lower() if 0 <= int(s.skill[a]) < T.NUM_SKILLS else "invalid",
               "outcome": T.OUTCOME_TEXT.get(T.Outcome(int(s.outcome[a])), "?")} for a in range(A)]
    count, cap = int(s.msg_count), s.msg_len.shape[0]
    msgs = []
    for n in range(max(0, count - cap), count):
        k = n % cap
        msgs.append([int(s.msg_sender[k]), int(s.msg_frame[k]), decode(s.msg_bytes[k], s.msg_len[k])])
    memory = []
    for a in range(A):
        known = [[int(o), MEM_STATES[int(s.mem_state[a, o])], int(s.mem_room[a, o]), int(s.mem_frame[a, o]),
                  int(s.mem_pos[a, o, 0]), int(s.mem_pos[a, o, 1])]
                 for o in np.flatnonzero(s.mem_known[a])]
        partners = [[int(b), int(s.seen_agent_frame[a, b]), int(s.seen_agent_room[a, b]),
                     [int(h) for h in s.seen_agent_hands[a, b]]] for b in range(A) if b != a]
        memory.append({"objects": known, "rooms": [ROOM_STATUS[int(v)] for v in s.room_status[a]],
                       "partners": partners})
    delivered = int((s.obj_delivered & ~s.obj_is_container).sum())
    return {"frame": int(s.frame), "done": bool(s.done), "delivered": delivered, "objects": objs,
            "agents": agents, "messages": msgs, "memory": memory}


def _decision(d, state: int) -> dict:
    c = d.choice
    return {"agent": d.agent, "index": d.index, "frame": d.frame, "planner": d.planner, "state": state,
            "letter": c.letter, "text": c.text, "command": c.command.to_json(), "menu": d.menu,
            "prompt": d.prompt, "thought": d.thought, "raw": d.raw, "message_raw": d.message_raw,
            "received": [m.to_json() for m in d.received], "parse_status": d.parse_status, "reasks": d.reasks,
            "fallback": d.fallback, "result": d.result}


def page_data(rp: Replay) -> dict:
    rec = rp.record
    return {"episode_id": rec.episode_id, "status": rec.status, "team": rec.team, "metrics": rec.metrics,
            "error": rec.error, "world_version": rec.world_version, "config_hash": rec.config_hash,
            "static": _static(rp.states[0], rp.params), "states": [_snapshot(s) for s in rp.states],
            "decisions": [_decision(d, rp.at[i]) for i, d in enumerate(rec.decisions)]}


def _json_for_script(data) -> str:
    """JSON that is safe inside a <script> element (no `</script>` or `<!--` can end it early)."""
    return json.dumps(data, ensure_ascii=False).replace("<", "\\u003c").replace(">", "\\u003e")


def episode_page(rp: Replay, index_href: str | None = None) -> str:
    """The self-contained HTML page of one replayed episode."""
    data = page_data(rp)
    back = f'<a href="{html.escape(index_href)}">&larr; all episodes</a> ' if index_href else ""
    return (_PAGE.replace("%TITLE%", html.escape(rp.record.episode_id)).replace("%BACK%", back)
            .replace("%CSS%", _CSS).replace("%JS%", _JS).replace("%DATA%", _json_for_script(data)))


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.2f}"
    return str(v)


INDEX_COLUMNS = ("transport_rate", "success", "delivered", "frames", "decisions", "messages", "invalid_actions",
                 "parse_failures", "llm_calls", "tokens")


def index_page(run_dir: str, records: list[EpisodeRecord], links: dict[str, str], notes: dict[str, str]) -> str:
    """The index of a run: every episode with its status and scores, linked to its page."""
    cols = [c for c in INDEX_COLUMNS if any(c in r.metrics for r in records)]
    head = "".join(f"<th>{html.escape(c.replace('_', ' '))}</th>" for c in ("episode", "team", "status") + tuple(cols))
    rows = []
    for r in records:
        eid = html.escape(r.episode_id)
        cell = f'<a href="{html.escape(links[r.episode_id])}">{eid}</a>' if r.episode_id in links else eid
        if r.episode_id in notes:
            cell += f' <span class="note">({html.escape(notes[r.episode_id])})</span>'
        vals = "".join(f"<td>{html.escape(_fmt(r.metrics.get(c, '')))}</td>" for c in cols)
        rows.append(f'<tr class="st-{html.escape(r.status)}"><td>{cell}</td><td>{html.escape("+".join(r.team))}</td>'
                    f"<td>{html.escape(r.status)}</td>{vals}</tr>")
    n = len(records)
    rate = sum(float(r.metrics.get("transport_rate", 0)) for r in records) / n if n else 0.0
    succ = sum(bool(r.metrics.get("success", False)) for r in records) / n if n else 0.0
    statuses = collections.Counter(r.status for r in records)
    summary = (f"{n} episodes; mean transport rate {rate:.3f}; success {succ:.3f}; "
               + ", ".join(f"{k} {v}" for k, v in sorted(statuses.items())))
    return (_INDEX.replace("%TITLE%", html.escape(run_dir)).replace("%CSS%", _CSS)
            .replace("%SUMMARY%", html.escape(summary)).replace("%HEAD%", head).replace("%ROWS%", "\n".join(rows)))


def page_name(episode_id: str) -> str:
    return f"{episode_id}.html"


def write_episode(run_dir: str, episode_id: str, out: str) -> str:
    """Write the page of one episode of a trace folder; returns its path."""
    from jaxworld.files import write_text_atomic

    write_text_atomic(out, episode_page(replay(find_record(run_dir, episode_id))))
    return out


def find_record(run_dir: str, episode_id: str) -> EpisodeRecord:
    """The scored record of one episode of a trace folder (ValueError naming some that are there)."""
    recs = {r.episode_id: r for r in load_records(run_dir)}
    if episode_id not in recs:
        some = ", ".join(sorted(recs)[:5])
        raise ValueError(f"episode {episode_id!r} is not in the traces of {run_dir!r}; it has {len(recs)} "
                         f"episodes, e.g. {some}")
    return recs[episode_id]


def write_run(run_dir: str, out: str, log: Callable[[str], None] = lambda s: None) -> tuple[str, int, int]:
    """Write the index page `out` and every episode's page beside it. An episode whose replay fails is
    listed without a page, with the reason. Returns (index path, pages written, replays failed)."""
    from jaxworld.files import write_text_atomic

    records = load_records(run_dir)
    folder = os.path.dirname(os.path.abspath(out))
    links, notes = {}, {}
    for k, rec in enumerate(records):
        name = page_name(rec.episode_id)
        try:
            rp = replay(rec)
        except ReplayError as e:
            notes[rec.episode_id] = f"no page: {e}"
            log(f"[{k + 1}/{len(records)}] {rec.episode_id}: {e}")
            continue
        write_text_atomic(os.path.join(folder, name), episode_page(rp, os.path.basename(out)))
        links[rec.episode_id] = name
        log(f"[{k + 1}/{len(records)}] {rec.episode_id}")
    write_text_atomic(out, index_page(run_dir, records, links, notes))
    return out, len(links), len(notes)


_PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>%TITLE% - jaxworld episode</title>
<style>%CSS%</style></head>
<body>
<header><div>%BACK%<b id="title"></b> <span id="summary"></span></div></header>
<main>
<section id="left">
  <div id="controls">
    <button id="first" title="first decision (Home)">|&#x25C0;</button>
    <button id="prev" title="previous decision (left arrow)">&#x25C0;</button>
    <button id="play" title="play / pause (space)">&#x25B6;</button>
    <button id="next" title="next decision (right arrow)">&#x25B6;&#x25B6;</button>
    <button id="last" title="end of the episode (End)">&#x25B6;|</button>
    <input id="scrub" type="range" min="0" max="0" value="0" aria-label="decision">
    <span id="pos"></span>
    <label><input id="memview" type="checkbox"> map as the deciding agent remembers it</label>
  </div>
  <svg id="timeline" height="26"></svg>
  <svg id="map" role="img" aria-label="map of the house"></svg>
  <div id="legend"></div>
</section>
<section id="right">
  <div id="decision"></div>
  <h3>Messages so far</h3><div id="chat"></div>
  <h3 id="memtitle">Memory</h3><div id="memory"></div>
</section>
</main>
<script type="application/json" id="episode-data">%DATA%</script>
<script>%JS%</script>
</body></html>
"""

_INDEX = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>%TITLE% - jaxworld run</title>
<style>%CSS%</style></head>
<body class="index"><header><div><b>%TITLE%</b></div></header>
<p id="summary">%SUMMARY%</p>
<table id="episodes"><thead><tr>%HEAD%</tr></thead><tbody>
%ROWS%
</tbody></table>
</body></html>
"""

_CSS = """
* { box-sizing: border-box; }
body { margin: 0; font: 13px/1.4 system-ui, sans-serif; color: #2d3436; background: #fafafa; }
header { padding: 6px 12px; background: #2d3436; color: #fff; }
header a { color: #9ad; }
main { display: flex; gap: 12px; padding: 10px; align-items: flex-start; }
#left { flex: 0 0 auto; }
#right { flex: 1 1 420px; min-width: 360px; max-height: calc(100vh - 60px); overflow-y: auto; }
#controls { display: flex; gap: 6px; align-items: center; flex-wrap: wrap; margin-bottom: 4px; }
#scrub { width: 320px; }
#timeline { display: block; width: 100%; cursor: pointer; background: #eee; border-radius: 3px; }
#map { display: block; background: #fff; border: 1px solid #ccc; margin-top: 6px; }
#legend { margin-top: 4px; color: #555; }
#legend span { margin-right: 12px; }
.card { background: #fff; border: 1px solid #ddd; border-radius: 6px; padding: 8px 10px; margin-bottom: 8px; }
.kv { color: #636e72; }
.menu { font-family: ui-monospace, monospace; white-space: pre-wrap; margin: 4px 0; }
.menu div.chosen { background: #ffeaa7; font-weight: bold; }
pre { white-space: pre-wrap; word-break: break-word; background: #f4f4f4; padding: 6px; margin: 4px 0;
      border-radius: 4px; max-height: 320px; overflow-y: auto; }
.bubble { display: inline-block; max-width: 90%; padding: 5px 9px; border-radius: 12px; margin: 2px 0;
          color: #fff; }
.bubblerow { margin: 2px 0; }
.bubblerow .who { font-size: 11px; color: #636e72; margin-right: 4px; }
.status-ok { color: #00873c; } .status-bad { color: #c0392b; }
table { border-collapse: collapse; background: #fff; }
td, th { border: 1px solid #ddd; padding: 3px 7px; text-align: left; vertical-align: top; }
th { background: #f0f0f0; }
body.index table { margin: 10px; }
body.index #summary { margin: 10px; }
tr.st-completed td:nth-child(3) { color: #00873c; }
tr.st-aborted td:nth-child(3), tr.st-backend_error td:nth-child(3) { color: #c0392b; }
.note { color: #c0392b; font-size: 11px; }
h3 { margin: 10px 0 4px; font-size: 14px; }
"""

_JS = r"""
"use strict";
const D = JSON.parse(document.getElementById("episode-data").textContent);
const S = D.static;
const CELL = 34, PAD = 10, TOP = 26;
const ROOM_COLOURS = {Livingroom: "#ece2c6", Kitchen: "#d6ecd6", Bedroom: "#e8d6ec", Office: "#d6e2f0",
  Bathroom: "#d2eef0", Diningroom: "#f5decd", Storeroom: "#e2e2e2", Hallway: "#f0eeda"};
const AGENT_COLOURS = ["#d63031", "#0984e3", "#009432", "#fd9644", "#6c5ce7", "#e84393", "#00b894", "#636e72"];
const TARGET = S.task === "food" ? "#e67e22" : "#2980b9", CONTAINER = "#27ae60", WALL = "#2d3436";
const NS = "http://www.w3.org/2000/svg";
const decisions = D.decisions;
let current = 0, timer = null;

function el(tag, attrs, text) {
  const e = document.createElementNS(NS, tag);
  for (const k in attrs || {}) e.setAttribute(k, attrs[k]);
  if (text !== undefined) e.textContent = text;
  return e;
}
function h(tag, cls, text) {
  const e = document.createElement(tag);
  if (cls) e.className = cls;
  if (text !== undefined && text !== null) e.textContent = text;
  return e;
}
function label(o) { return "<" + S.objects[o].name + "> (" + S.objects[o].id + ")"; }
function roomLabel(r) {
  const room = S.rooms.find(x => x.index === r);
  return room ? "<" + room.name + "> (" + room.id + ")" : "?";
}
function cx(x) { return PAD + x * CELL; }
function cy(y) { return TOP + PAD + y * CELL; }

function drawMap(state, viewer) {
  const svg = document.getElementById("map");
  while (svg.firstChild) svg.removeChild(svg.firstChild);
  const W = 2 * PAD + S.width * CELL + 40, H = TOP + 2 * PAD + S.height * CELL;
  svg.setAttribute("width", W); svg.setAttribute("height", H); svg.setAttribute("viewBox", "0 0 " + W + " " + H);
  const mem = viewer === null ? null : state.memory[viewer];
  svg.appendChild(el("text", {x: PAD, y: 17, "font-size": 14, fill: WALL},
    "frame " + state.frame + "/" + S.max_frames + "   delivered " + state.delivered + "/" + S.targets +
    "   task " + S.task + (mem ? "   (as " + S.agents[viewer] + " remembers it)" : "")));
  for (const r of S.rooms) {
    const [x0, y0, x1, y1] = r.rect;
    let fill = ROOM_COLOURS[r.name] || "#eee";
    const g = el("rect", {x: cx(x0), y: cy(y0), width: (x1 - x0) * CELL, height: (y1 - y0) * CELL, fill: fill,
      stroke: WALL, "stroke-width": 3});
    svg.appendChild(g);
    if (mem && mem.rooms[r.index] !== "all") {
      svg.appendChild(el("rect", {x: cx(x0), y: cy(y0), width: (x1 - x0) * CELL, height: (y1 - y0) * CELL,
        fill: "#636e72", "fill-opacity": mem.rooms[r.index] === "none" ? 0.45 : 0.2}));
    }
  }
  for (const [a, b] of S.doors) {
    // A door joins two neighbouring cells: a light gap across their shared wall.
    if (a[0] === b[0]) {
      const y = cy(Math.max(a[1], b[1]));
      svg.appendChild(el("rect", {x: cx(a[0]) + 5, y: y - 4, width: CELL - 10, height: 8, fill: "#c8a97e", class: "door"}));
    } else {
      const x = cx(Math.max(a[0], b[0]));
      svg.appendChild(el("rect", {x: x - 4, y: cy(a[1]) + 5, width: 8, height: CELL - 10, fill: "#c8a97e", class: "door"}));
    }
  }
  for (const r of S.rooms) {
    const t = el("text", {x: cx(r.rect[0]) + 4, y: cy(r.rect[1]) + 13, "font-size": 11, "font-weight": "bold",
      fill: WALL, class: "room-label"}, r.name + " (" + r.id + ")");
    svg.appendChild(t);
    if (mem) svg.appendChild(el("text", {x: cx(r.rect[0]) + 4, y: cy(r.rect[1]) + 25, "font-size": 10, fill: WALL},
      "explored: " + mem.rooms[r.index]));
  }
  // The bed, with what lies on it.
  const [bx, by] = S.bed;
  svg.appendChild(el("rect", {x: cx(bx) - CELL / 2 + 2, y: cy(by) + 3, width: 2 * CELL - 4, height: CELL - 6,
    rx: 4, fill: "#8d6e63", stroke: WALL}));
  svg.appendChild(el("text", {x: cx(bx) - CELL / 2 + 2, y: cy(by) + 1, "font-size": 10, "font-weight": "bold",
    fill: "#5d4037"}, "bed " + state.delivered + "/" + S.targets));
  // Objects where they are (or, in memory view, where the viewer believes they are).
  const placed = {};
  function put(o, x, y, ghost, note) {
    const key = x + "," + y, k = placed[key] || 0;
    placed[key] = k + 1;
    const obj = S.objects[o], px = cx(x) + 6 + 3 * k, py = cy(y) + 6 + 3 * k;
    const g = el("g", {class: obj.container ? "container" : "target", "data-id": obj.id});
    const attrs = {fill: obj.container ? CONTAINER : TARGET, stroke: WALL, "fill-opacity": ghost ? 0.35 : 1,
      "stroke-dasharray": ghost ? "2,2" : "none"};
    if (obj.container) g.appendChild(el("rect", Object.assign({x: px, y: py, width: 12, height: 12}, attrs)));
    else g.appendChild(el("circle", Object.assign({cx: px + 6, cy: py + 6, r: 6}, attrs)));
    const load = obj.container && !ghost ? " [" + state.objects.filter(ob => ob[4] === o).length + "]" : "";
    g.appendChild(el("text", {x: px - 4, y: py + 23 + 9 * k, "font-size": 8.5, fill: WALL}, obj.name + " " + obj.id + load));
    g.appendChild(el("title", {}, label(o) + (note ? " - " + note : "")));
    svg.appendChild(g);
  }
  if (mem) {
    for (const [o, st, room, frame, x, y] of mem.objects) {
      if (st === "on_floor" || st === "missing") {
        put(o, x, y, true, st.replaceAll("_", " ") + ", seen at frame " + frame);
      }
    }
  } else {
    state.objects.forEach((ob, o) => {
      const [x, y, room, holder, inside, delivered] = ob;
      if (!S.valid[o] || delivered || holder >= 0) return;
      if (inside >= 0) return;  // counted in its container's load
      put(o, x, y, false, "");
    });
  }
  // Agents, what they hold, and the message each said in the last 150 frames.
  const recent = {};
  for (const [sender, frame, text] of state.messages) if (state.frame - frame <= 150) recent[sender] = text;
  state.agents.forEach((ag, a) => {
    let [x, y] = ag.pos, hands = ag.hands, who = S.agents[a], ghost = false;
    if (mem && a !== viewer) {
      // A partner as the viewer last saw it: in that room (drawn at its centre), holding what it held then.
      const seen = mem.partners.find(p => p[0] === a);
      const room = seen && S.rooms.find(r => r.index === seen[2]);
      if (!seen || seen[1] < 0 || !room) return;
      x = Math.floor((room.rect[0] + room.rect[2] - 1) / 2); y = Math.floor((room.rect[1] + room.rect[3] - 1) / 2);
      hands = seen[3]; who = S.agents[a] + " (seen f" + seen[1] + ")"; ghost = true;
    }
    const px = cx(x) + CELL / 2, py = cy(y) + CELL / 2;
    const g = el("g", {class: "agent", "data-agent": a, opacity: ghost ? 0.55 : 1});
    g.appendChild(el("circle", {cx: px, cy: py, r: CELL / 2 - 3, fill: AGENT_COLOURS[a % 8], stroke: WALL,
      "stroke-dasharray": ghost ? "3,2" : "none",
      "stroke-width": a === viewer || (decisions[current] && decisions[current].agent === a) ? 3 : 1.5}));
    g.appendChild(el("text", {x: px - 4, y: py + 4, "font-size": 12, fill: "#fff", "font-weight": "bold"}, S.agents[a][0]));
    const held = hands.map(o => o < 0 ? "-" : (S.objects[o].name + " " + S.objects[o].id +
      (S.objects[o].container && !ghost ? " [" + state.objects.filter(ob => ob[4] === o).length + "]" : "")));
    g.appendChild(el("text", {x: px - CELL / 2, y: py + CELL / 2 + 9, "font-size": 9, fill: AGENT_COLOURS[a % 8],
      "font-weight": "bold"}, who + ": " + held.join(" | ")));
    g.appendChild(el("title", {}, ghost ? who + " in " + roomLabel(mem.partners.find(p => p[0] === a)[2]) :
      S.agents[a] + " in " + roomLabel(ag.room) + "; skill " + ag.skill + "; last outcome " + ag.outcome));
    svg.appendChild(g);
    if (recent[a] !== undefined) {
      const text = recent[a].length > 40 ? recent[a].slice(0, 40) + "..." : recent[a];
      const w = Math.min(7 + text.length * 5.6, W - 2 * PAD), bx0 = Math.max(PAD, Math.min(px - w / 2, W - PAD - w));
      const by0 = Math.max(TOP, py - CELL / 2 - 22);
      const b = el("g", {class: "map-bubble"});
      b.appendChild(el("rect", {x: bx0, y: by0, width: w, height: 16, rx: 7, fill: "#fff", stroke: AGENT_COLOURS[a % 8]}));
      b.appendChild(el("text", {x: bx0 + 5, y: by0 + 12, "font-size": 10, fill: WALL}, text));
      b.appendChild(el("title", {}, recent[a]));
      svg.appendChild(b);
    }
  });
}

function field(parent, name, value, cls) {
  const row = h("div");
  row.appendChild(h("span", "kv", name + ": "));
  row.appendChild(h("span", cls || "", value === null || value === undefined || value === "" ? "-" : String(value)));
  parent.appendChild(row);
}
function block(parent, name, text, open) {
  const det = h("details");
  if (open) det.open = true;
  det.appendChild(h("summary", "", name));
  det.appendChild(h("pre", "", text === null || text === undefined || text === "" ? "(not traced)" : text));
  parent.appendChild(det);
}
function bubble(parent, sender, frame, text) {
  const row = h("div", "bubblerow");
  row.appendChild(h("span", "who", S.agents[sender] + " f" + frame));
  const b = h("span", "bubble", text);
  b.style.background = AGENT_COLOURS[sender % 8];
  row.appendChild(b);
  parent.appendChild(row);
}

function showDecision(d) {
  const box = document.getElementById("decision");
  box.textContent = "";
  const card = h("div", "card");
  const title = h("div");
  const who = h("b", "", S.agents[d.agent] + " (" + d.planner + "), decision " + (d.index + 1) + " at frame " + d.frame);
  who.style.color = AGENT_COLOURS[d.agent % 8];
  title.appendChild(who);
  card.appendChild(title);
  field(card, "chose", (d.letter ? d.letter + ". " : "") + d.text);
  field(card, "command", d.command.skill + (d.command.skill === "send_message" ? "" : " " + d.command.arg0 + " " + d.command.arg1));
  const ok = d.parse_status === null || d.parse_status === "ok";
  field(card, "parse", d.parse_status === null ? "(JAX seat: no parsing)" : d.parse_status +
    (d.reasks ? ", re-asked " + d.reasks + "x" : "") + (d.fallback ? ", fell back to the default action" : ""),
    ok && !d.fallback ? "status-ok" : "status-bad");
  const good = d.result === "success";
  field(card, "outcome", d.result === null ? "(still running when the episode ended)" : d.result, good ? "status-ok" : "status-bad");
  if (d.thought) field(card, "thought", d.thought);
  box.appendChild(card);
  if (d.received.length) {
    const c = h("div", "card");
    c.appendChild(h("div", "kv", "received since the previous decision:"));
    for (const m of d.received) bubble(c, m.sender, m.frame, m.text);
    box.appendChild(c);
  }
  if (d.menu) {
    const c = h("div", "card");
    c.appendChild(h("div", "kv", "menu:"));
    const m = h("div", "menu");
    for (const line of d.menu) {
      const row = h("div", d.letter && line.startsWith(d.letter + ". ") ? "chosen" : "", line);
      m.appendChild(row);
    }
    c.appendChild(m);
    box.appendChild(c);
  }
  const c = h("div", "card");
  block(c, "raw answer", d.raw, d.raw !== null);
  if (d.message_raw !== null) block(c, "message stage answer", d.message_raw, true);
  block(c, "prompt", d.prompt, false);
  box.appendChild(c);
}

function showChat(state) {
  const chat = document.getElementById("chat");
  chat.textContent = "";
  if (!state.messages.length) chat.appendChild(h("div", "kv", "(none)"));
  for (const [sender, frame, text] of state.messages) bubble(chat, sender, frame, text);
}

function showMemory(state, a) {
  document.getElementById("memtitle").textContent = "What " + S.agents[a] + " knows (its memory)";
  const box = document.getElementById("memory");
  box.textContent = "";
  const mem = state.memory[a];
  const rooms = h("div", "card");
  rooms.appendChild(h("div", "kv", "rooms explored:"));
  rooms.appendChild(h("div", "", S.rooms.map(r => r.name + " (" + r.id + "): " + mem.rooms[r.index]).join("; ")));
  for (const [b, frame, room, hands] of mem.partners) {
    rooms.appendChild(h("div", "", S.agents[b] + ": " + (frame < 0 ? "never seen" : "last seen at frame " + frame +
      " in " + roomLabel(room) + ", holding " + hands.map(o => o < 0 ? "-" : label(o)).join(" | "))));
  }
  box.appendChild(rooms);
  const t = h("table");
  const head = h("tr");
  for (const c of ["object", "believed state", "room", "seen at frame"]) head.appendChild(h("th", "", c));
  t.appendChild(head);
  for (const [o, st, room, frame] of mem.objects) {
    const row = h("tr");
    row.appendChild(h("td", "", label(o) + (S.objects[o].container ? " (container)" : "")));
    row.appendChild(h("td", "", st.replaceAll("_", " ")));
    row.appendChild(h("td", "", roomLabel(room)));
    row.appendChild(h("td", "", frame));
    t.appendChild(row);
  }
  if (!mem.objects.length) box.appendChild(h("div", "kv", "(knows no object yet)"));
  else box.appendChild(t);
}

function drawTimeline() {
  const svg = document.getElementById("timeline");
  while (svg.firstChild) svg.removeChild(svg.firstChild);
  const W = svg.getBoundingClientRect().width || 600, n = Math.max(decisions.length, 1);
  decisions.forEach((d, i) => {
    const x = (i + 0.5) / n * W, bad = d.result !== "success" && d.result !== null;
    svg.appendChild(el("line", {x1: x, x2: x, y1: d.agent % 2 ? 13 : 3, y2: d.agent % 2 ? 23 : 13,
      stroke: AGENT_COLOURS[d.agent % 8], "stroke-width": Math.max(1, W / n - 1), opacity: bad ? 0.45 : 1}));
  });
  const x = (current + 0.5) / n * W;
  svg.appendChild(el("rect", {x: x - 2, y: 0, width: 4, height: 26, fill: "#2d3436", class: "cursor"}));
}

function show(i) {
  if (!decisions.length) {
    const last = D.states[D.states.length - 1];
    drawMap(last, null); showChat(last);
    document.getElementById("decision").textContent = "This episode has no traced decisions.";
    return;
  }
  current = Math.max(0, Math.min(decisions.length - 1, i));
  const d = decisions[current];
  const state = D.states[d.state];
  document.getElementById("scrub").value = current;
  document.getElementById("pos").textContent = "decision " + (current + 1) + "/" + decisions.length + ", frame " + d.frame;
  drawMap(state, document.getElementById("memview").checked ? d.agent : null);
  drawTimeline();
  showDecision(d);
  showChat(state);
  showMemory(state, d.agent);
  document.body.dataset.decision = String(current);
}

function showEnd() {
  const last = D.states[D.states.length - 1];
  drawMap(last, null);
  showChat(last);
  document.getElementById("pos").textContent = "end of the episode, frame " + last.frame;
}

function init() {
  const m = D.metrics;
  document.getElementById("title").textContent = D.episode_id;
  document.getElementById("summary").textContent = "  " + D.team.join(" + ") + " | " + D.status +
    " | delivered " + m.delivered + "/" + S.targets + " (rate " + Number(m.transport_rate).toFixed(2) + ") | frames " +
    m.frames + " | decisions " + m.decisions + (D.error ? " | error: " + D.error : "");
  const scrub = document.getElementById("scrub");
  scrub.max = Math.max(0, decisions.length - 1);
  scrub.addEventListener("input", () => show(Number(scrub.value)));
  document.getElementById("first").onclick = () => show(0);
  document.getElementById("prev").onclick = () => show(current - 1);
  document.getElementById("next").onclick = () => show(current + 1);
  document.getElementById("last").onclick = showEnd;
  document.getElementById("memview").onchange = () => show(current);
  document.getElementById("play").onclick = () => {
    if (timer) { clearInterval(timer); timer = null; return; }
    timer = setInterval(() => { if (current >= decisions.length - 1) { clearInterval(timer); timer = null; } else show(current + 1); }, 600);
  };
  document.getElementById("timeline").addEventListener("click", ev => {
    const r = ev.currentTarget.getBoundingClientRect();
    show(Math.floor((ev.clientX - r.left) / r.width * decisions.length));
  });
  document.addEventListener("keydown", ev => {
    if (ev.target.tagName === "INPUT" && ev.target.type === "range") return;  // the slider moves itself
    if (ev.key === "ArrowRight") show(current + 1);
    else if (ev.key === "ArrowLeft") show(current - 1);
    else if (ev.key === "Home") show(0);
    else if (ev.key === "End") showEnd();
    else if (ev.key === " ") { ev.preventDefault(); document.getElementById("play").click(); }
  });
  document.getElementById("legend").innerHTML = "";
  const legend = document.getElementById("legend");
  const items = [["\u25CF target (" + S.task + ")", TARGET], ["\u25A0 container [its load]", CONTAINER],
    ["\u25AC door", "#c8a97e"], ["\u25AC bed", "#8d6e63"]];
  for (const [t, c] of items) { const s = h("span", "", t); s.style.color = c; legend.appendChild(s); }
  S.agents.forEach((n, a) => { const s = h("span", "", "\u25CF " + n); s.style.color = AGENT_COLOURS[a % 8]; legend.appendChild(s); });
  window.addEventListener("resize", drawTimeline);
  show(0);
}
init();
"""
