"""Skills, failures, simultaneity, messages, observation and the stepping functions."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxworld.policies.random_agent import random_policy
from conftest import PARAMS, jitted, one_spec
from jaxworld import dynamics, episodes, messages
from jaxworld import types as T

EID = "tw1-f04-p0000007-l1-enough-food"
S = T.Skill


def act(skill, arg0=0, arg1=0, text=None, params=PARAMS):
    return dynamics.make_action(params, skill, arg0, arg1, text)


def per_agent(*commands, params=PARAMS):
    """Different commands per agent: each command is (skill, arg0, arg1)."""
    cols = np.array([list(c) + [0] * (3 - len(c)) for c in commands], np.int32).T
    z = jnp.zeros((params.num_agents, params.message_len), jnp.uint8)
    return T.Action(*(jnp.asarray(c) for c in cols), z, jnp.zeros(params.num_agents, jnp.int32))


@pytest.fixture(scope="module")
def start(world):
    return world["reset"](one_spec(EID))


def at_object(state, o, agents=(0, 1), know=True):
    """Put the given agents on object o's cell, knowing where it is."""
    pos, room = state.obj_pos[o], state.obj_room[o]
    agent_pos, agent_room = state.agent_pos, state.agent_room
    mem_known, mem_pos, mem_room, mem_state = state.mem_known, state.mem_pos, state.mem_room, state.mem_state
    for a in agents:
        agent_pos = agent_pos.at[a].set(pos)
        agent_room = agent_room.at[a].set(room)
        if know:
            mem_known = mem_known.at[a, o].set(True)
            mem_pos = mem_pos.at[a, o].set(pos)
            mem_room = mem_room.at[a, o].set(room)
            mem_state = mem_state.at[a, o].set(T.MemState.ON_FLOOR)
    return state._replace(agent_pos=agent_pos, agent_room=agent_room, mem_known=mem_known,
                          mem_pos=mem_pos, mem_room=mem_room, mem_state=mem_state)


def run_frames(world, state, action, frames=1):
    state = world["apply"](state, action, dynamics.needs_decision(state))
    for _ in range(frames):
        state = world["frame_step"](state)
    return state


@pytest.mark.parametrize("frame,winner", [(10, 0), (11, 1)])
def test_same_object_same_frame_rule(world, start, frame, winner):
    s = at_object(start, 0)._replace(frame=jnp.int32(frame))
    s = run_frames(world, s, act(S.GRASP_TARGET, 0))
    assert int(s.obj_holder[0]) == winner
    assert int(s.outcome[winner]) == T.Outcome.SUCCESS
    assert int(s.outcome[1 - winner]) == T.Outcome.PARTNER_HOLDS
    assert int(s.invalid_actions.sum()) == 0


@pytest.mark.parametrize(
    "command,outcome",
    [
        ((S.GRASP_TARGET, 3), T.Outcome.UNKNOWN_OBJECT),
        ((S.GRASP_TARGET, 99), T.Outcome.UNKNOWN_OBJECT),
        ((S.GRASP_CONTAINER, 0), T.Outcome.WRONG_KIND),
        ((S.PUT_IN, 0, 12), T.Outcome.NOT_HOLDING),
        ((S.TRANSPORT,), T.Outcome.NOTHING_TO_TRANSPORT),
        ((S.GO_TO, 7), T.Outcome.INVALID),  # this house has 7 rooms
        ((99,), T.Outcome.INVALID),
        ((S.NONE,), T.Outcome.INVALID),
        ((S.SEND_MESSAGE,), T.Outcome.INVALID),  # empty message
    ],
)
def test_a_skill_that_cannot_start_fails_at_once_and_costs_a_frame(world, start, command, outcome):
    s = at_object(start, 0)  # knows object 0 (a target), not object 3
    s = s._replace(mem_known=s.mem_known.at[:, 3].set(False))
    out = run_frames(world, s, per_agent(command, (S.WAIT, 50)))
    assert int(out.frame) == int(s.frame) + 1
    assert int(out.outcome[0]) == outcome
    assert int(out.invalid_actions[0]) == 1 and int(out.invalid_actions[1]) == 0
    assert bool(dynamics.needs_decision(out)[0])


def test_hands_full(world, start):
    s = start._replace(hands=start.hands.at[0].set(jnp.array([1, 2])),
                       obj_holder=start.obj_holder.at[1].set(0).at[2].set(0))
    s = at_object(s, 0)
    out = run_frames(world, s, per_agent((S.GRASP_TARGET, 0), (S.WAIT, 50)))
    assert int(out.outcome[0]) == T.Outcome.HANDS_FULL


def test_put_in_and_transport_deliver_a_full_load(world, start, params):
    c = T.NUM_TARGETS  # first container
    s = start._replace(
        hands=start.hands.at[0].set(jnp.array([c, 0])),
        obj_holder=start.obj_holder.at[c].set(0).at[0].set(0),
        obj_in=start.obj_in.at[1].set(c).at[2].set(c),
    )
    s = run_frames(world, s, per_agent((S.PUT_IN, 0, c), (S.WAIT, 500)))
    assert int(s.outcome[0]) == T.Outcome.SUCCESS and int(s.obj_in[0]) == c
    assert int(s.busy[0]) == params.put_frames - 1
    out = world["step_until_decision"](s, act(S.WAIT))
    while int(out.skill[0]) != S.NONE or int(out.busy[0]) != 0:
        out = world["frame_step"](out)
    out = world["step_until_decision"](out, per_agent((S.TRANSPORT,), (S.WAIT, 500)))
    while int(out.outcome[0]) == T.Outcome.RUNNING:
        out = world["step_until_decision"](out, per_agent((S.WAIT, 1), (S.WAIT, 500)))
    assert int(out.outcome[0]) == T.Outcome.SUCCESS
    assert int(dynamics.delivered_targets(out)) == 3
    assert bool(out.obj_delivered[c])  # the container is consumed with its load
    assert (np.asarray(out.hands[0]) == -1).all()
    assert (np.asarray(out.agent_pos[0]) == np.asarray(out.bed_pos)).all()


def test_messages_reach_everyone_but_the_speaker(world, start, params):
    text = "Bob, I take the kitchen. Ça va?"
    out = run_frames(world, start, act(S.SEND_MESSAGE, text=text))
    got = messages.inbox(jax.tree.map(np.asarray, out), 1, params)
    assert [m["text"] for m in got] == [text, text][: len(got)] and got[0]["sender"] in (0, 1)
    for a in (0, 1):
        inbox = messages.inbox(jax.tree.map(np.asarray, out), a, params)
        assert [m["sender"] for m in inbox] == [1 - a]  # each hears the other, never itself
    n = len(text.encode())
    assert int(out.busy[0]) == params.message_frames + n // params.message_bytes_per_frame - 1


@pytest.mark.parametrize("frame", [10, 11])
def test_messages_of_one_frame_keep_its_turn_order(world, start, params, frame):
    """Both agents talk in the same frame: the ring buffer holds the messages in that frame's turn order
    (agent `frame % 2` first), stamped with the frame, as pushing each at its turn did before
    dynamics.deliver pushed them at the frame's end."""
    msg = np.zeros((2, params.message_len), np.uint8)
    msg[0, :3], msg[1, :5] = 65, 66
    action = per_agent((S.SEND_MESSAGE,), (S.SEND_MESSAGE,))._replace(msg=jnp.asarray(msg),
                                                                      msg_len=jnp.array([3, 5]))
    out = run_frames(world, start._replace(frame=jnp.int32(frame)), action)
    first = frame % 2
    assert int(out.msg_count) == 2
    assert np.asarray(out.msg_sender[:2]).tolist() == [first, 1 - first]
    assert np.asarray(out.msg_len[:2]).tolist() == [[3, 5][first], [3, 5][1 - first]]
    assert np.asarray(out.msg_frame[:2]).tolist() == [frame, frame]
    assert np.asarray(out.msg_received[:, :2]).tolist() == [[first == 1, first == 0], [first == 0, first == 1]]


@pytest.mark.parametrize("count", [0, 5, 16, 37])  # the ring buffer empty, part full, full, wrapped
def test_a_push_that_is_not_sent_changes_nothing(start, params, count):
    """`push(..., when=False)` leaves every bit of the state as it was (its writes are dropped), and
    `when=True` is the plain push, under jit and vmap alike."""
    s = start._replace(msg_count=jnp.int32(count),
                       pending_msg=start.pending_msg.at[1].set(jnp.arange(params.message_len, dtype=jnp.uint8)),
                       pending_len=start.pending_len.at[1].set(7))
    batch = jax.tree.map(lambda x: jnp.stack([x, x]), s)
    pushed = jax.jit(jax.vmap(lambda st, w: messages.push(st, 1, params, when=w)))(batch, jnp.array([False, True]))
    kept, sent = (jax.tree.map(lambda x, i=i: x[i], pushed) for i in (0, 1))
    for new, old in zip(jax.tree.leaves(kept), jax.tree.leaves(s)):
        np.testing.assert_array_equal(np.asarray(new), np.asarray(old))
    for new, old in zip(jax.tree.leaves(sent), jax.tree.leaves(messages.push(s, 1, params))):
        np.testing.assert_array_equal(np.asarray(new), np.asarray(old))
    assert int(sent.msg_count) == count + 1 and int(sent.msg_len[count % params.message_capacity]) == 7


def test_message_range_limits_delivery(start):
    params = PARAMS.replace(message_range=1)
    world = jitted(params)
    s = start._replace(agent_pos=start.agent_pos.at[1].set(start.agent_pos[0] + jnp.array([0, 3])))
    s = run_frames(world, s, per_agent((S.SEND_MESSAGE,), (S.WAIT, 10), params=params)._replace(
        msg=jnp.ones((2, params.message_len), jnp.uint8) * 65, msg_len=jnp.array([5, 0])))
    assert not bool(s.msg_received[1].any())


def test_explore_reveals_the_room(world, start):
    room = int(start.agent_room[0])
    out = run_frames(world, start, per_agent((S.EXPLORE,), (S.WAIT, 500)))
    assert int(out.room_status[0, room]) == T.RoomStatus.ALL
    in_room = np.asarray(start.obj_valid & (start.obj_room == room))
    assert np.asarray(out.mem_known[0])[in_room].all()


def test_memory_goes_stale_and_is_corrected_on_sight(world, start):
    # Agent 0 saw object 0; agent 1 carries it away. Agent 0 still believes it lies there.
    s = at_object(start, 0, agents=(0,))
    s = s._replace(agent_pos=s.agent_pos.at[0].set(s.agent_pos[0]), obj_holder=s.obj_holder.at[0].set(1),
                   hands=s.hands.at[1, 0].set(0))
    far_room = int((int(s.obj_room[0]) + 3) % 7)
    centre = (s.room_rect[far_room, :2] + s.room_rect[far_room, 2:] - 1) // 2
    s = s._replace(agent_pos=s.agent_pos.at[1].set(centre), agent_room=s.agent_room.at[1].set(far_room),
                   mem_state=s.mem_state.at[0, 0].set(T.MemState.ON_FLOOR))
    # Move agent 0 away first so it does not see the change, then let it look again.
    assert int(s.mem_state[0, 0]) == T.MemState.ON_FLOOR
    out = world["frame_step"](s)  # agent 0 stands on the cell: it sees the object is gone
    assert int(out.mem_state[0, 0]) == T.MemState.MISSING
    assert int(out.mem_state[1, 0]) == T.MemState.HELD_BY_ME


def test_go_to_is_interrupted_only_by_new_objects(world, test_ids):
    interrupted = 0
    for eid in test_ids[:6]:
        s = world["reset"](one_spec(eid))
        target = int(s.bed_room)
        for _ in range(40):
            before = int(s.mem_known[0].sum())
            s = world["step_until_decision"](s, per_agent((S.GO_TO, target), (S.WAIT, 3000)))
            if int(s.outcome[0]) == T.Outcome.INTERRUPTED:
                interrupted += 1
                assert int(s.mem_known[0].sum()) > before
            elif int(s.outcome[0]) == T.Outcome.SUCCESS:
                assert int(s.agent_room[0]) == target
                break
    assert interrupted > 0


@functools.lru_cache(maxsize=None)
def _trajectory_fn(frames: int):
    params = PARAMS

    def run(spec):
        s = dynamics.reset(spec, params)

        def body(s, _):
            a = random_policy(jax.random.key(0), s, params)
            s = dynamics.apply_actions(s, a, dynamics.needs_decision(s), params)
            s = dynamics.frame_step(s, params)
            return s, (s.agent_pos, s.agent_room)

        return jax.lax.scan(body, s, None, length=frames)

    return jax.jit(jax.vmap(run))


def test_walls_hold_and_rooms_change_only_through_doors(test_ids):
    specs = episodes.specs(test_ids[:8])
    final, (pos, room) = _trajectory_fn(800)(specs)
    final, pos, room = jax.tree.map(np.asarray, (final, pos, room))
    for e in range(len(test_ids[:8])):
        rect = final.room_rect[e]
        for a in range(PARAMS.num_agents):
            p, r = pos[e, :, a], room[e, :, a]
            x0, y0, x1, y1 = rect[r].T
            assert ((x0 <= p[:, 0]) & (p[:, 0] < x1) & (y0 <= p[:, 1]) & (p[:, 1] < y1)).all()
            steps = np.abs(np.diff(p, axis=0)).sum(-1)
            assert steps.max() <= 1
            for t in np.flatnonzero(np.diff(r)):
                a_room, b_room = r[t], r[t + 1]
                assert (final.door_cell[e, a_room, b_room] == p[t]).all()
                assert (final.door_cell[e, b_room, a_room] == p[t + 1]).all()


def test_step_until_decision_batched_equals_one_by_one(test_ids):
    params = PARAMS
    sud = jax.jit(jax.vmap(lambda s, a: dynamics.step_until_decision(s, a, params)))
    reset = jax.jit(jax.vmap(lambda sp: dynamics.reset(sp, params)))
    specs = episodes.specs(test_ids[:4])
    states = reset(specs)
    actions = jax.tree.map(lambda x: jnp.stack([x] * 4), per_agent((S.EXPLORE,), (S.GO_TO, 0)))
    actions = actions._replace(skill=actions.skill.at[1, 0].set(S.WAIT), arg0=actions.arg0.at[1, 0].set(7))
    batched = sud(states, actions)
    for i in range(4):
        single = sud(jax.tree.map(lambda x: x[i : i + 1], states), jax.tree.map(lambda x: x[i : i + 1], actions))
        for x, y in zip(jax.tree.leaves(batched), jax.tree.leaves(single)):
            np.testing.assert_array_equal(np.asarray(x)[i], np.asarray(y)[0])
    frames = np.asarray(batched.frame)
    assert frames[1] == 7  # that episode stopped at its own decision point, not at the batch's last
    assert np.asarray(jax.vmap(lambda s: dynamics.needs_decision(s).any())(batched)).all()


def _frame_by_frame(state, action, params, max_frames=None):
    """The reference for step_until_decision: start the actions, then frame_step one frame at a time."""
    state = dynamics.apply_actions(state, action, dynamics.needs_decision(state), params)
    bound = params.max_frames if max_frames is None else max_frames

    def waiting(c):
        return (c[0] < bound) & ~c[1].done & ~dynamics.needs_decision(c[1]).any()

    return jax.lax.while_loop(waiting, lambda c: (c[0] + 1, dynamics.frame_step(c[1], params)), (0, state))[1]


@pytest.mark.parametrize("max_frames", [None, 40])
def test_step_until_decision_equals_stepping_frame_by_frame(test_ids, max_frames):
    """step_until_decision jumps over frames in which every agent waits out a primitive: the states it
    gives are those of stepping every frame, bit for bit, also at the end of the frame budget (short here,
    so that every episode reaches it), with the oracle's full view, messages and waits."""
    params = PARAMS.replace(max_frames=700, omniscient=(1,))

    def run(spec, key, stepper):
        def body(i, c):
            s, key = c
            key, k = jax.random.split(key)
            return stepper(s, _mixed_commands(i, k, s, params), params, max_frames), key

        return jax.lax.fori_loop(0, 45, body, (dynamics.reset(spec, params), key))[0]

    specs, keys = episodes.specs(test_ids[:6]), jax.random.split(jax.random.PRNGKey(3), 6)
    fast, ref = (jax.jit(jax.vmap(functools.partial(run, stepper=f)))(specs, keys)
                 for f in (dynamics.step_until_decision, _frame_by_frame))
    for name, x, y in zip(T.State._fields, fast, ref):
        for a, b in zip(jax.tree.leaves(x), jax.tree.leaves(y)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=name)
    assert np.asarray(fast.done).all() and np.asarray(fast.decisions).sum() > 50
    assert np.asarray(fast.msg_count).sum() > 0


def test_step_rewards_and_auto_reset():
    params = PARAMS.replace(max_frames=5, auto_reset=True)
    step = jax.jit(lambda k, s, a: dynamics.step(k, s, a, params))
    s = jax.jit(lambda sp: dynamics.reset(sp, params))(one_spec(EID))
    a = act(S.EXPLORE, params=params)
    dones = []
    for t in range(6):
        s, reward, done = step(jax.random.key(t), s, a)
        dones.append(bool(done))
        assert float(reward) == 0.0
    assert dones == [False, False, False, False, True, False]
    assert int(s.frame) == 1  # a fresh episode started after the finish


def test_message_codec_round_trip_and_truncation():
    enc = messages.encode("héllo wörld", 6)
    assert enc.truncated and messages.decode(enc.data, enc.length) == "héllo"
    enc = messages.encode("ok", 8)
    assert not enc.truncated and messages.decode(enc.data, enc.length) == "ok"


def _mixed_commands(i, k, s, params):
    """Round i's commands: random or heuristic, and in some rounds scripted ones for everyone (messages,
    empty messages, waits, unknown skills, random put-ins)."""
    from jaxworld.policies.heuristic import heuristic_policy

    A = params.num_agents
    pol = jax.lax.cond(i % 3 == 0, lambda s: random_policy(k, s, params),
                       lambda s: heuristic_policy(None, s, params), s)
    special = jnp.select([i % 7 == 1, i % 11 == 2, i % 13 == 3, i % 17 == 4, i % 19 == 5],
                         [S.SEND_MESSAGE, S.WAIT, 42, S.PUT_IN, S.SEND_MESSAGE], 0)
    args = jax.random.randint(k, (2, A), -2, 17)
    msg = jnp.broadcast_to(jnp.arange(params.message_len, dtype=jnp.uint8) + 65, (A, params.message_len))
    length = jnp.where(i % 19 == 5, 0, 5 + i % 4) * jnp.ones(A, jnp.int32)
    scripted = T.Action(jnp.full(A, special, jnp.int32), args[0], args[1], msg, length)
    return jax.tree.map(lambda x, y: jnp.where(special > 0, x, y), scripted, pol)


def _pinned_rollout(specs, keys):
    """Mixed commands (_mixed_commands) for 60 bounded decision rounds, then 40 frames of `step`."""
    from jaxworld.policies.heuristic import heuristic_policy

    params = PARAMS

    def run(spec, key):
        s = dynamics.reset(spec, params)

        def body(i, c):
            s, key = c
            key, k = jax.random.split(key)
            return dynamics.step_until_decision(s, _mixed_commands(i, k, s, params), params, 40), key

        s, key = jax.lax.fori_loop(0, 60, body, (s, key))
        return jax.lax.fori_loop(
            0, 40, lambda i, s: dynamics.step(None, s, heuristic_policy(None, s, params), params)[0], s)

    return jax.jit(jax.vmap(run))(specs, keys)


def test_dynamics_match_the_pinned_world(test_ids):
    """The world's behaviour is pinned: a change to reset, skills, observation or messages that alters any
    state bit must bump types.WORLD_VERSION and this digest together (optimisations must leave it as is)."""
    import hashlib

    specs = episodes.specs(test_ids[:8])
    final = _pinned_rollout(specs, jax.random.split(jax.random.PRNGKey(0), 8))
    digest = hashlib.sha256()
    for name, leaf in zip(T.State._fields, jax.device_get(final)):
        for x in jax.tree.leaves(leaf):
            digest.update(name.encode() + np.ascontiguousarray(x).astype(np.int64).tobytes())
    assert int(np.sum(final.msg_count)) > 0 and int(np.sum(final.invalid_actions)) > 0  # all paths ran
    assert T.WORLD_VERSION == 1
    assert digest.hexdigest() == PINNED_WORLD_DIGEST


PINNED_WORLD_DIGEST = "f24c308a649f12b4438c2f4c2f4c2377296c1f83a1498c5130811569de7c3042"


def test_rates_are_exact_from_integer_counts():
    """7 of 10 delivered is exactly 0.7 on the host (float32 under jit gives 0.699999988, and tau=0.7 then
    filed a 7/10 episode as a failure)."""
    import json

    m = dynamics.exact_metrics({"delivered": np.array([7, 10, 0]), "frames": np.array([1, 2, 3])})
    assert m["transport_rate"].tolist() == [0.7, 1.0, 0.0] and m["success"].tolist() == [False, True, False]
    one = dynamics.exact_metrics({"delivered": 7})
    assert one["transport_rate"] == 0.7 and one["transport_rate"] >= 0.7 and json.dumps(one["transport_rate"]) == "0.7"
    assert one["success"] is False
