"""Types of the transport world: constants, params, state and actions.

The state of one episode is a :class:`State` of fixed-shape arrays; a batch of episodes is the same
pytree with a leading batch axis. :class:`Params` lives apart from the state, as in gymnax: its shape
fields (agents, message sizes, observability) are static, its costs (frame costs, budget, view radius, room
sizes) are pytree leaves, so that a changed cost does not recompile and `jax.vmap` over stacked costs
(:func:`stack_params`) runs a sweep in one program.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import NamedTuple

import jax
import numpy as np

# Bump when the generator or the dynamics change behaviour: it is part of every episode id and of the
# gymnasium id, so that results from different versions are never mixed silently.
WORLD_VERSION = 1

SLOT_ROWS, SLOT_COLS = 2, 4
MAX_ROOMS = SLOT_ROWS * SLOT_COLS
NUM_TARGETS = 10
MAX_CONTAINERS = 5
NUM_OBJECTS = NUM_TARGETS + MAX_CONTAINERS  # targets first, then containers
CONTAINER_CAPACITY = 3
HISTORY_LEN = 10  # previous actions kept per agent for the text observation

ROOM_TYPES = (
    "Livingroom", "Kitchen", "Bedroom", "Office", "Bathroom", "Diningroom", "Storeroom", "Hallway",
)
BEDROOM = ROOM_TYPES.index("Bedroom")
KITCHEN = ROOM_TYPES.index("Kitchen")
OFFICE = ROOM_TYPES.index("Office")

TASKS = ("food", "stuff")
FOOD_TARGETS = ("bread", "burger", "loaf_bread", "apple", "banana", "orange")
STUFF_TARGETS = ("calculator", "mouse", "pen", "lighter", "purse", "iphone")
FOOD_CONTAINERS = ("bowl", "plate", "tea_tray")
STUFF_CONTAINERS = ("plastic_basket", "wicker_basket", "wood_basket")
# One name table for all objects; an object's `obj_name` indexes into it.
OBJECT_NAMES = FOOD_TARGETS + STUFF_TARGETS + FOOD_CONTAINERS + STUFF_CONTAINERS
TARGET_NAME_OFFSET = (0, len(FOOD_TARGETS))
CONTAINER_NAME_OFFSET = (
    2 * len(FOOD_TARGETS), 2 * len(FOOD_TARGETS) + len(FOOD_CONTAINERS),
)
CONTAINER_SETTINGS = ("enough", "rare")
AGENT_NAMES = ("Alice", "Bob", "Carol", "Dave", "Erin", "Frank", "Grace", "Heidi")


class Skill(enum.IntEnum):
    """High-level skills: the planners' action space."""

    NONE = 0
    GO_TO = 1  # arg0 = room index
    EXPLORE = 2
    GRASP_TARGET = 3  # arg0 = object index
    GRASP_CONTAINER = 4  # arg0 = object index
    PUT_IN = 5  # arg0 = target index, arg1 = container index
    TRANSPORT = 6
    SEND_MESSAGE = 7  # text in Action.msg
    WAIT = 8  # arg0 = frames (<= 0 means params.wait_frames)


NUM_SKILLS = len(Skill)


class Outcome(enum.IntEnum):
    """How an agent's last skill ended. RUNNING while it runs."""

    RUNNING = 0
    SUCCESS = 1
    INTERRUPTED = 2  # `go to` stopped because a new object came into view
    OBJECT_GONE = 3  # not where the agent remembered it
    HANDS_FULL = 4
    PARTNER_HOLDS = 5
    NOT_REACHABLE = 6
    UNKNOWN_OBJECT = 7  # the agent has never seen it, or no such object
    NOT_HOLDING = 8  # put-in without the object and the container in hand
    CONTAINER_FULL = 9
    WRONG_KIND = 10  # e.g. grasp a container as a target
    NOTHING_TO_TRANSPORT = 11
    ALREADY_DELIVERED = 12
    INVALID = 13  # unknown skill code or argument out of range


OUTCOME_TEXT = {
    Outcome.RUNNING: "running",
    Outcome.SUCCESS: "success",
    Outcome.INTERRUPTED: "interrupted: a new object came into view",
    Outcome.OBJECT_GONE: "failed: the object is not where I last saw it",
    Outcome.HANDS_FULL: "failed: my hands are full",
    Outcome.PARTNER_HOLDS: "failed: my partner holds it",
    Outcome.NOT_REACHABLE: "failed: not reachable",
    Outcome.UNKNOWN_OBJECT: "failed: I do not know that object",
    Outcome.NOT_HOLDING: "failed: I am not holding both the object and the container",
    Outcome.CONTAINER_FULL: "failed: the container is full",
    Outcome.WRONG_KIND: "failed: wrong kind of object",
    Outcome.NOTHING_TO_TRANSPORT: "failed: I hold nothing to transport",
    Outcome.ALREADY_DELIVERED: "failed: it is already on the bed",
    Outcome.INVALID: "failed: invalid action",
}

# Outcomes that mean the skill could not even start: counted as invalid actions.
INVALID_OUTCOMES = (
    Outcome.HANDS_FULL, Outcome.UNKNOWN_OBJECT, Outcome.NOT_HOLDING, Outcome.CONTAINER_FULL,
    Outcome.WRONG_KIND, Outcome.NOTHING_TO_TRANSPORT, Outcome.ALREADY_DELIVERED, Outcome.INVALID,
)


class MemState(enum.IntEnum):
    """What an agent believes about an object it has seen."""

    ON_FLOOR = 0
    HELD_BY_ME = 1
    HELD_BY_OTHER = 2
    IN_CONTAINER = 3
    DELIVERED = 4
    MISSING = 5  # looked where it was and it was gone


class RoomStatus(enum.IntEnum):
    NONE = 0
    PART = 1
    ALL = 2


def _check_range(name: str, value: int, low: int, high: int) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or not low <= value <= high:
        raise ValueError(f"Params.{name} must be an integer in [{low}, {high}], got {value!r}")


# Params fields that are pytree leaves (traced under jit and vmap); every other field is static.
COST_FIELDS = ("max_frames", "move_frames", "grasp_frames", "put_frames", "drop_frames", "explore_frames",
               "message_frames", "message_bytes_per_frame", "wait_frames", "view_radius", "min_room_size",
               "max_room_size")


@dataclasses.dataclass(frozen=True)
class Params:
    """World parameters. The defaults are the calibrated ones (see BENCHMARKS.md).

    Frozen and hashable. A pytree: the fields of :data:`COST_FIELDS` are its leaves, the other fields
    (shapes and observability) its static part, so `jax.jit` compiles once per static part and a cost
    change reuses the program. Every field is checked on construction; a bad value raises a ValueError
    that names the field and the allowed range (pytree unflattening, which carries tracers, skips it).
    """

    num_agents: int = 2
    max_frames: int = 3000
    move_frames: int = 17
    grasp_frames: int = 10
    put_frames: int = 10
    drop_frames: int = 10
    explore_frames: int = 80
    message_frames: int = 10
    message_bytes_per_frame: int = 4
    wait_frames: int = 20
    view_radius: int = 1
    min_room_size: int = 5
    max_room_size: int = 9
    message_len: int = 128
    message_capacity: int = 16
    message_range: int = 0  # 0: every agent hears every message; else a Chebyshev range in cells
    auto_reset: bool = False
    # Agents that see the whole house every frame (the oracle's seat); everyone else sees what is near.
    omniscient: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        _check_range("num_agents", self.num_agents, 1, len(AGENT_NAMES))
        _check_range("max_frames", self.max_frames, 1, 1_000_000)
        for name in ("move_frames", "grasp_frames", "put_frames", "drop_frames", "explore_frames",
                     "message_frames", "wait_frames"):
            _check_range(name, getattr(self, name), 1, 10_000)
        _check_range("message_bytes_per_frame", self.message_bytes_per_frame, 1, 10_000)
        _check_range("view_radius", self.view_radius, 0, 64)
        _check_range("min_room_size", self.min_room_size, 2, 32)
        _check_range("max_room_size", self.max_room_size, self.min_room_size, 32)
        _check_range("message_len", self.message_len, 8, 4096)
        _check_range("message_capacity", self.message_capacity, 1, 1024)
        _check_range("message_range", self.message_range, 0, 1024)
        if not isinstance(self.auto_reset, bool):
            raise ValueError(f"Params.auto_reset must be True or False, got {self.auto_reset!r}")
        if not isinstance(self.omniscient, tuple) or any(
            not isinstance(a, int) or not 0 <= a < self.num_agents for a in self.omniscient
        ):
            raise ValueError(
                f"Params.omniscient must be a tuple of agent indices in [0, {self.num_agents - 1}], "
                f"got {self.omniscient!r}"
            )

    def replace(self, **changes) -> "Params":
        """A copy with some fields changed (validated again)."""
        unknown = sorted(set(changes) - {f.name for f in dataclasses.fields(self)})
        if unknown:
            allowed = ", ".join(f.name for f in dataclasses.fields(self))
            raise ValueError(f"unknown Params field(s) {unknown}; allowed: {allowed}")
        return dataclasses.replace(self, **changes)

    def static(self) -> "Params":
        """These params with the default costs: a key for caches of programs that take the costs as
        arguments (two params with the same static part share one program)."""
        defaults = Params(num_agents=self.num_agents, omniscient=self.omniscient)
        return dataclasses.replace(self, **{f: getattr(defaults, f) for f in COST_FIELDS})


_STATIC_FIELDS = tuple(f.name for f in dataclasses.fields(Params) if f.name not in COST_FIELDS)


def _params_unflatten(static, costs) -> Params:
    # No __post_init__: under jit and vmap the leaves are tracers, or the axis specs of `in_axes`.
    p = object.__new__(Params)
    for name, value in zip(_STATIC_FIELDS + COST_FIELDS, tuple(static) + tuple(costs)):
        object.__setattr__(p, name, value)
    return p


jax.tree_util.register_pytree_with_keys(
    Params,
    lambda p: ([(jax.tree_util.GetAttrKey(f), getattr(p, f)) for f in COST_FIELDS],
               tuple(getattr(p, f) for f in _STATIC_FIELDS)),
    _params_unflatten,
    flatten_func=lambda p: ([getattr(p, f) for f in COST_FIELDS], tuple(getattr(p, f) for f in _STATIC_FIELDS)),
)


def stack_params(variants: "list[Params]") -> Params:
    """Params whose costs are int32 arrays with a leading axis, one entry per variant: the argument of a
    `jax.vmap` over worlds (a cost sweep, or domain randomisation). The variants must share their static
    part; each was validated when it was made."""
    if not variants:
        raise ValueError("stack_params: give at least one Params")
    statics = {tuple(getattr(p, f) for f in _STATIC_FIELDS) for p in variants}
    if len(statics) > 1:
        raise ValueError(f"stack_params: the variants differ in static fields ({', '.join(_STATIC_FIELDS)}); "
                         "only the costs may vary: " + ", ".join(COST_FIELDS))
    costs = [np.asarray([getattr(p, f) for p in variants], np.int32) for f in COST_FIELDS]
    return _params_unflatten(tuple(getattr(variants[0], f) for f in _STATIC_FIELDS), costs)


class EpisodeSpec(NamedTuple):
    """The integers an episode is generated from; an episode id is a text form of these."""

    family: jax.Array  # floorplan family (shape template)
    floorplan: jax.Array  # geometry seed within the family
    layout: jax.Array  # object placement seed
    containers: jax.Array  # index into CONTAINER_SETTINGS
    task: jax.Array  # index into TASKS


class Action(NamedTuple):
    """One skill command per agent (leading axis = agents)."""

    skill: jax.Array  # int32[A]
    arg0: jax.Array  # int32[A]
    arg1: jax.Array  # int32[A]
    msg: jax.Array  # uint8[A, L]
    msg_len: jax.Array  # int32[A]


class State(NamedTuple):
    """The whole state of one episode (add a leading axis for a batch)."""

    spec: EpisodeSpec
    # layout
    room_rect: jax.Array  # int32[R, 4]: x0, y0, x1, y1 (x1, y1 exclusive)
    room_valid: jax.Array  # bool[R]
    room_type: jax.Array  # int32[R]
    door_cell: jax.Array  # int32[R, R, 2]: cell of room a next to the door to room b, -1 if none
    next_hop: jax.Array  # int32[R, R]: next room on a shortest path, -1 if unreachable
    room_dist: jax.Array  # int32[R, R]: path length in cells between room centres
    bed_room: jax.Array  # int32[]
    bed_pos: jax.Array  # int32[2]
    bed_id: jax.Array  # int32[]
    # objects
    obj_valid: jax.Array  # bool[O]
    obj_is_container: jax.Array  # bool[O]
    obj_name: jax.Array  # int32[O] index into OBJECT_NAMES
    obj_id: jax.Array  # int32[O] the id printed as `<name> (id)`
    obj_pos: jax.Array  # int32[O, 2] (meaningful when on the floor)
    obj_room: jax.Array  # int32[O]
    obj_holder: jax.Array  # int32[O] agent index or -1
    obj_in: jax.Array  # int32[O] container index or -1
    obj_delivered: jax.Array  # bool[O]
    # agents
    agent_pos: jax.Array  # int32[A, 2]
    agent_room: jax.Array  # int32[A]
    hands: jax.Array  # int32[A, 2] object index or -1
    skill: jax.Array  # int32[A]
    skill_arg: jax.Array  # int32[A, 2]
    skill_start: jax.Array  # int32[A] frame the current/last skill started
    busy: jax.Array  # int32[A] frames left of the current primitive
    outcome: jax.Array  # int32[A] outcome of the last skill (RUNNING while running)
    new_seen: jax.Array  # bool[A] a new object came into view since the current skill started
    pending_msg: jax.Array  # uint8[A, L] text of a send-message skill
    pending_len: jax.Array  # int32[A]
    # per-agent memory
    mem_known: jax.Array  # bool[A, O]
    mem_pos: jax.Array  # int32[A, O, 2]
    mem_room: jax.Array  # int32[A, O]
    mem_state: jax.Array  # int32[A, O] MemState
    mem_frame: jax.Array  # int32[A, O] frame last seen
    room_status: jax.Array  # int32[A, R] RoomStatus
    seen_agent_frame: jax.Array  # int32[A, A] frame agent a last saw agent b (-1 never)
    seen_agent_room: jax.Array  # int32[A, A]
    seen_agent_hands: jax.Array  # int32[A, A, 2]
    # messages: one ring buffer per episode; `msg_received[a, m]` says whether agent a got message m
    msg_bytes: jax.Array  # uint8[M, L]
    msg_len: jax.Array  # int32[M]
    msg_sender: jax.Array  # int32[M]
    msg_frame: jax.Array  # int32[M]
    msg_count: jax.Array  # int32[] messages sent so far (ring position = count % M)
    msg_received: jax.Array  # bool[A, M]
    # each agent's last HISTORY_LEN skills (ring buffer; slot = count % HISTORY_LEN)
    hist_skill: jax.Array  # int32[A, H]
    hist_arg: jax.Array  # int32[A, H, 2]
    hist_frame: jax.Array  # int32[A, H] frame the skill started
    hist_outcome: jax.Array  # int32[A, H]
    hist_count: jax.Array  # int32[A]
    # counters
    frame: jax.Array  # int32[]
    done: jax.Array  # bool[]
    decisions: jax.Array  # int32[A]
    messages_sent: jax.Array  # int32[A]
    invalid_actions: jax.Array  # int32[A]
