"""Frame dynamics and the public functional API: reset, step, step_until_decision, metrics.

All functions act on one episode; `jax.vmap` them (or use :mod:`jaxworld.batch`) for batches.

Simultaneity: all agents act in the same frame, one after the other in an order that rotates with the
frame number: agent `(k + frame) % N` goes k-th. So when two agents reach for the same object in one frame,
the lower index wins on even frames and the higher on odd frames (for two agents). The rule depends only on
the frame, never on the batch position.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxworld import generator, messages, observation, skills
from jaxworld import types as T


def reset(spec: T.EpisodeSpec, params: T.Params) -> T.State:
    """Initial state of the episode `spec`, after the agents' first look around."""
    state = generator.generate(spec, params)
    return observation.observe(state, jnp.zeros(params.num_agents, bool), params)


def sample_train_spec(key: jax.Array) -> T.EpisodeSpec:
    """A random episode of the procedural `train` split (used for auto-reset)."""
    k = jax.random.split(key, 5)
    families = jnp.asarray(generator.TRAIN_FAMILIES)
    return T.EpisodeSpec(
        family=families[jax.random.randint(k[0], (), 0, len(families))],
        floorplan=jax.random.randint(k[1], (), 0, 2**30),
        layout=jax.random.randint(k[2], (), 0, 2**30),
        containers=jax.random.randint(k[3], (), 0, 2),
        task=jax.random.randint(k[4], (), 0, 2),
    )


def needs_decision(state: T.State) -> jax.Array:
    """bool[A]: agents whose skill has ended (and whose last primitive is over) in a live episode."""
    return (state.skill == T.Skill.NONE) & (state.busy == 0) & ~state.done


def delivered_targets(state: T.State) -> jax.Array:
    return jnp.sum(state.obj_delivered & ~state.obj_is_container).astype(jnp.int32)


def apply_actions(state: T.State, action: T.Action, mask: jax.Array, params: T.Params) -> T.State:
    """Start the commanded skills of the agents in `mask` (others keep what they do).

    An unknown skill code (NONE included) becomes a skill that fails at once with Outcome.INVALID.
    """
    code = action.skill.astype(jnp.int32)
    code = jnp.where((code >= 1) & (code < T.NUM_SKILLS), code, skills.INVALID_SKILL)
    m = mask & ~state.done
    args = jnp.stack([action.arg0, action.arg1], -1).astype(jnp.int32)
    length = jnp.clip(action.msg_len.astype(jnp.int32), 0, params.message_len)
    agents = jnp.arange(params.num_agents)
    # Masked-out agents write to an out-of-range slot, which the scatter drops.
    slot = jnp.where(m, state.hist_count % T.HISTORY_LEN, T.HISTORY_LEN)
    return state._replace(
        hist_skill=state.hist_skill.at[agents, slot].set(code, mode="drop"),
        hist_arg=state.hist_arg.at[agents, slot].set(args, mode="drop"),
        hist_frame=state.hist_frame.at[agents, slot].set(state.frame, mode="drop"),
        hist_outcome=state.hist_outcome.at[agents, slot].set(T.Outcome.RUNNING, mode="drop"),
        hist_count=state.hist_count + m.astype(jnp.int32),
        skill=jnp.where(m, code, state.skill),
        skill_arg=jnp.where(m[:, None], args, state.skill_arg),
        skill_start=jnp.where(m, state.frame, state.skill_start),
        outcome=jnp.where(m, T.Outcome.RUNNING, state.outcome),
        new_seen=state.new_seen & ~m,
        pending_msg=jnp.where(m[:, None], action.msg.astype(jnp.uint8), state.pending_msg),
        pending_len=jnp.where(m, length, state.pending_len),
        decisions=state.decisions + m.astype(jnp.int32),
    )


def frame_step(state: T.State, params: T.Params) -> T.State:
    """Advance one live episode by one frame (a finished one is returned unchanged)."""
    stepped = _advance(state, params)
    return jax.tree.map(lambda new, old: jnp.where(state.done, old, new), stepped, state)


def _advance(state: T.State, params: T.Params) -> T.State:
    """frame_step for an episode known to be live. (The guard for finished episodes selects the whole
    state; a loop that never steps a finished episode does without it.)"""
    stepped, outbox = _advance_held(state, params)
    return deliver(stepped, outbox, params)


def _advance_held(state: T.State, params: T.Params) -> tuple[T.State, messages.Outbox]:
    """_advance with the frame's messages returned, not pushed (see :func:`deliver`)."""
    reveal = (state.skill == T.Skill.EXPLORE) & (state.busy == 0)
    A = params.num_agents

    def agent_turn(k, c):
        s, sent, heard_by = c
        a = (k + s.frame) % A
        s, send, hear = skills.run_skill(s, a, params)
        return s, sent.at[a].set(send), heard_by.at[a].set(hear)

    no_mail = (jnp.zeros(A, bool), jnp.zeros((A, A), bool))
    stepped, sent, heard_by = jax.lax.fori_loop(0, A, agent_turn, (state, *no_mail))
    stepped = observation.observe(stepped, reveal, params)
    frame = stepped.frame + 1
    done = (delivered_targets(stepped) >= T.NUM_TARGETS) | (frame >= params.max_frames)
    return stepped._replace(frame=frame, done=done), messages.Outbox(sent, heard_by)


def deliver(state: T.State, outbox: messages.Outbox, params: T.Params) -> T.State:
    """Push the messages that the turns of the frame just stepped sent (`outbox`), in the frame's turn
    order, stamped with its frame: the state that pushing each at its turn gives. (No turn and no look
    reads the messages, and who hears one was decided at its turn.) An empty outbox changes nothing."""
    frame = state.frame - 1
    for k in range(params.num_agents):
        a = (k + frame) % params.num_agents
        state = messages.push(state, a, params, when=outbox.sent[a], heard_by=outbox.heard_by[a], frame=frame)
    return state


def step(key: jax.Array, state: T.State, action: T.Action, params: T.Params):
    """One frame: start the actions of the agents that need a decision, then advance.

    Returns (state, reward, done) with reward = targets delivered in this frame. With
    `params.auto_reset`, a finished episode is replaced by a fresh `train` episode drawn from `key`
    (the returned `done` still reports the finish).
    """
    before = delivered_targets(state)
    state = apply_actions(state, action, needs_decision(state), params)
    state = frame_step(state, params)
    reward = (delivered_targets(state) - before).astype(jnp.float32)
    done = state.done
    if params.auto_reset:
        fresh = reset(sample_train_spec(key), params)
        state = jax.tree.map(lambda f, s: jnp.where(done, f, s), fresh, state)
    return state, reward, done


def step_until_decision(state: T.State, action: T.Action, params: T.Params,
                        max_frames: int | None = None) -> T.State:
    """Start the actions of the deciding agents, then advance until some agent must decide again or
    the episode ends. Under vmap, episodes that already wait for a decision do not advance.

    `max_frames` bounds one call (the episode may then return with nobody deciding; call again). Under
    vmap a call lasts as long as its slowest episode, so a bound keeps one long skill (an explore) from
    holding the whole batch; outcomes are the same, frame for frame.

    Frames in which every agent only waits out its primitive are jumped over (see `_skip_quiet`): the
    states are those of stepping every frame, for any state that reset, step or step_until_decision gave
    with the same params (each ends with a look). A state edited by hand (an agent moved, say), or one
    observed under other params (view radius, omniscient seats), should take one frame_step (with
    apply_actions) first.
    """
    state = apply_actions(state, action, needs_decision(state), params)
    # The loop stops before a finished episode would step (also under vmap, where the loop keeps the old
    # value of every episode whose condition is false), so it steps without frame_step's guard.
    if max_frames is None:
        max_frames = params.max_frames  # (no call can take more frames than an episode has)
    return jax.lax.while_loop(lambda c: (c[0] < max_frames) & running(c[1]),
                              lambda c: advance_to_event(c[0], c[1], max_frames, params), (0, state))[1]


def running(state: T.State) -> jax.Array:
    """bool: the episode goes on and nobody has to decide (what step_until_decision advances)."""
    return ~state.done & ~jnp.any(needs_decision(state))


def advance_to_event(taken, state: T.State, max_frames, params: T.Params):
    """One iteration of step_until_decision's frame loop, `(taken, state) -> (taken, state)`: jump over
    the quiet frames ahead (leaving the call, which has taken `taken` of its `max_frames` frames, at least
    one), then step one frame. For a `running` state with `taken < max_frames` only: it does not guard a
    finished episode."""
    taken, stepped, outbox = advance_to_event_held(taken, state, max_frames, params)
    return taken, deliver(stepped, outbox, params)


def advance_to_event_held(taken, state: T.State, max_frames, params: T.Params):
    """:func:`advance_to_event` with the stepped frame's messages returned, not pushed: `(taken, state,
    outbox)`, and `deliver(state, outbox, params)` is advance_to_event's state. Under vmap a push writes
    every episode's message buffer; a batch's loop can push only when some episode sent something."""
    skipped = _skip_quiet(state, max_frames - 1 - taken, params)
    stepped, outbox = _advance_held(skipped, params)
    return taken + 1 + (skipped.frame - state.frame), stepped, outbox


def _skip_quiet(state: T.State, limit, params: T.Params) -> T.State:
    """Jump over the frames ahead in which every agent only waits out its primitive (all `busy`), at
    most `limit` of them and never onto the episode's last frame: the state is exactly what as many
    `_advance` calls give, at the cost of one look. When a skill has ended and its agent is to decide
    after its last busy frame, that frame is left to the caller, which steps it and then looks.

    Why this is exact: in such a frame nothing moves and nothing is taken, dropped or sent, `busy` only
    counts down, and no agent's explore ends (so `reveal` is false). Every state of the loop has just been
    observed, and looking again at an unchanged scene changes memory only by the frame stamped on what is
    in view (observation.restamp): in a run of quiet frames, that of the run's last frame.
    """
    ahead = state.busy - (state.skill == T.Skill.NONE)  # quiet frames before each agent acts or decides
    quiet = jnp.minimum(jnp.min(ahead), jnp.minimum(limit, params.max_frames - 1 - state.frame))
    quiet = jnp.maximum(quiet, 0)
    state = observation.restamp(state, state.frame + quiet - 1, quiet > 0, params)
    return state._replace(busy=state.busy - quiet, frame=state.frame + quiet)


def metrics(state: T.State) -> dict[str, jax.Array]:
    """Per-episode metrics (vmap-able): transport rate, success, frames, decisions, messages, invalid."""
    delivered = delivered_targets(state)
    return {
        "transport_rate": delivered.astype(jnp.float32) / T.NUM_TARGETS,
        "success": delivered >= T.NUM_TARGETS,
        "delivered": delivered,
        "frames": state.frame,
        "decisions": jnp.sum(state.decisions),
        "messages": jnp.sum(state.messages_sent),
        "invalid_actions": jnp.sum(state.invalid_actions),
    }


def exact_metrics(m: dict) -> dict:
    """Host copies of `metrics` (numpy arrays or Python scalars) with the rates computed exactly from the
    integer counts: 7 of 10 delivered is exactly 0.7 (float32 division under jit gives 0.699999988, which
    a threshold of 0.7 would file as a failure)."""
    out = dict(m)
    delivered = np.asarray(m["delivered"]).astype(np.int64)
    rate = delivered / np.float64(T.NUM_TARGETS)
    out["transport_rate"] = rate if rate.ndim else float(rate)
    success = delivered >= T.NUM_TARGETS
    out["success"] = success if success.ndim else bool(success)
    return out


def make_action(params: T.Params, skill, arg0=0, arg1=0, text: str | None = None, agent_count=None):
    """Host-side helper: the same command for every agent (handy in tests and examples)."""
    A = params.num_agents if agent_count is None else agent_count
    msg = np.zeros((A, params.message_len), np.uint8)
    length = np.zeros(A, np.int32)
    if text is not None:
        enc = messages.encode(text, params.message_len)
        msg[:] = enc.data
        length[:] = enc.length
    full = lambda v: jnp.full(A, int(v), jnp.int32)  # noqa: E731
    return T.Action(full(skill), full(arg0), full(arg1), jnp.asarray(msg), jnp.asarray(length))
