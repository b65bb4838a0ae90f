"""JAX agents end to end: ordering, batch invariance, sharding, teams and golden trajectories."""

import hashlib

import numpy as np
import pytest

from jaxworld import policies, rollout
from jaxworld import batch, episodes
from jaxworld import types as T


@pytest.fixture(scope="module")
def tdw24():
    return episodes.split_ids("tdw24-test")


@pytest.fixture(scope="module")
def results(tdw24):
    return {name: rollout.run(tdw24, (name,), batch_size=24) for name in ("random", "heuristic", "oracle")}


def test_random_below_heuristic_below_oracle(results):
    rate = {k: float(v["transport_rate"].mean()) for k, v in results.items()}
    assert rate["random"] < rate["heuristic"] < rate["oracle"]
    assert rate["oracle"] >= 0.95
    assert results["heuristic"]["messages"].sum() == 0  # the heuristic never talks


def test_results_do_not_depend_on_batch_size_or_sharding(tdw24, results):
    ids = tdw24[:24]
    small_unsharded = rollout.run(ids, ("heuristic",), batch_size=10, shard=False)
    for key, ref in results["heuristic"].items():
        np.testing.assert_array_equal(small_unsharded[key], ref, err_msg=key)


def test_each_device_plays_its_share_in_its_own_loop(tdw24):
    """With 2 devices (conftest), run_batch gives each device its own episode loop: the compiled
    program has no cross-device collective, and its states equal one global loop's bit for bit."""
    import jax

    assert jax.device_count() == 2
    specs, params = batch.shard(episodes.specs(tdw24[:6])), T.Params()
    split, one_loop = (rollout.run_batch.lower(specs, ("heuristic",), params, split=s).compile()
                       for s in (True, False))
    assert "all-reduce" not in split.as_text() and "all-gather" not in split.as_text()
    assert "all-reduce" in one_loop.as_text()  # the one loop's condition, gathered from both devices
    for got, want in zip(jax.tree.leaves(split(specs, params)), jax.tree.leaves(one_loop(specs, params))):
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want))


def test_mixed_team(tdw24):
    m = rollout.run(tdw24[:4], ("heuristic", "random"), batch_size=4)
    assert m["transport_rate"].shape == (4,)
    with pytest.raises(ValueError, match="unknown JAX agent 'greedy'; allowed: heuristic, oracle, random"):
        rollout.run(tdw24[:4], ("greedy",))


def test_episodes_in_decision_rounds_equal_the_policy_before_every_frame(tdw24):
    """run_episode steps in decision rounds; the reference applies the team's action to the deciding
    agents before every frame. Same final states, for a team of an oracle and a random agent."""
    import jax

    from jaxworld import dynamics

    agents = ("oracle", "random")
    params = policies.with_oracle_seats(T.Params(max_frames=800), agents)
    policy = policies.team_policy(agents)

    def frame_loop(spec):
        key = jax.random.key(0)

        def body(s):
            s = dynamics.apply_actions(s, policy(key, s, params), dynamics.needs_decision(s), params)
            return dynamics.frame_step(s, params)

        return jax.lax.while_loop(lambda s: ~s.done, body, dynamics.reset(spec, params))

    specs = episodes.specs(tdw24[:4])
    fast = jax.jit(jax.vmap(lambda sp: rollout.run_episode(sp, policy, params)))(specs)
    ref = jax.jit(jax.vmap(frame_loop))(specs)
    for name, x, y in zip(T.State._fields, fast, ref):
        for a, b in zip(jax.tree.leaves(x), jax.tree.leaves(y)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=name)
    assert np.asarray(fast.decisions).sum() > 20


@pytest.mark.parametrize("agents", [("oracle", "random"), "population"])
def test_one_loop_over_the_batch_equals_a_loop_per_episode(tdw24, agents):
    """rollout.play_batch drops vmap's per-episode select after each round, and ends a round at a quorum
    of waiting episodes (those stopped mid-skill go on in the next); it relies on a finished episode's
    round keeping the state bit for bit. All are checked on a batch whose episodes end in different
    rounds (so finished ones do take rounds), at the default quorum and at both ends of its range, for a
    team with a message-sending population seat; the heuristic team is covered by the golden digest,
    which run_batch plays with play_batch."""
    import jax
    import jax.numpy as jnp

    from jaxworld import dynamics
    from jaxworld.policies.population import Population

    population = agents == "population"
    if population:
        agents = (Population.of(chatter=0.5, wander=0.5, epsilon=0.5), "random")
    params = policies.with_oracle_seats(T.Params(max_frames=800), agents)
    policy = policies.team_policy(agents)
    one_round = jax.vmap(rollout.decision_round(policy, params))
    ids = tdw24[:6]
    specs, n = episodes.specs(ids), len(ids)

    def assert_equal(x, y, what):
        for name, a, b in zip(T.State._fields, x, y):
            for u, v in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
                np.testing.assert_array_equal(np.asarray(u), np.asarray(v), err_msg=f"{what}: {name}")

    @jax.jit
    def programs(specs):
        per_episode = jax.vmap(lambda sp: rollout.run_episode(sp, policy, params))(specs)
        one_loop = rollout.play_batch(specs, policy, params)
        quorums = [rollout.play_batch(specs, policy, params, quorum=q) for q in (0.0, 1.0)]
        # the rounds each episode needs: the batch's loop runs the longest, the others idle in it
        start = jax.vmap(lambda sp: dynamics.reset(sp, params))(specs)
        _, rounds = jax.lax.while_loop(lambda c: ~jnp.all(c[0].done),
                                       lambda c: (one_round(c[0]), c[1] + ~c[0].done), (start, jnp.zeros(n, int)))
        # a finished episode whose agents would decide if it were live: the ~done guards are what hold it
        ready = one_loop._replace(skill=jnp.zeros_like(one_loop.skill), busy=jnp.zeros_like(one_loop.busy))
        return per_episode, one_loop, quorums, rounds, one_round(one_loop), ready, one_round(ready)

    per_episode, one_loop, quorums, rounds, after_one_more, ready, ready_after = programs(specs)
    assert np.ptp(np.asarray(rounds)) > 0, "the episodes end in the same round: nothing idles in the loop"
    assert np.asarray(one_loop.done).all()
    if population:
        assert np.asarray(one_loop.messages_sent).sum() > 0
    assert_equal(per_episode, one_loop, "one loop against a loop per episode")
    for q, final in zip((0.0, 1.0), quorums):
        assert_equal(per_episode, final, f"one loop at quorum {q} against a loop per episode")
    assert_equal(one_loop, after_one_more, "a finished round moved")
    assert_equal(ready, ready_after, "a finished round with idle agents moved")


def test_play_batch_refuses_a_quorum_outside_0_1(tdw24):
    specs = episodes.specs(tdw24[:2])
    with pytest.raises(ValueError, match=r"play_batch: quorum must be a share in \[0, 1\], got 1.5"):
        rollout.play_batch(specs, policies.team_policy(("heuristic",)), T.Params(), quorum=1.5)


# Golden trajectories: exact outcomes of fixed episodes. A change here is a change of the world or of
# the heuristic: bump WORLD_VERSION (jaxworld/types.py) and update these numbers in the same commit.
GOLDEN = {
    "tw1-f24-p4308819-l0-enough-food": (8, 3000, 36, 0),
    "tw1-f24-p4308819-l0-enough-stuff": (4, 3000, 38, 0),
    "tw1-f24-p4308819-l0-rare-food": (7, 3000, 33, 0),
    "tw1-f24-p4308819-l0-rare-stuff": (4, 3000, 35, 0),
}
# sha256 of the final positions, deliveries and memories of all 24 tdw24-test episodes.
GOLDEN_DIGEST = "117daad1b46ba922a940d637fc3eea79b5f4cbb84e830f57dd3b9f58b7c3a025"


def test_golden_heuristic_trajectories(tdw24, results):
    got = {
        eid: tuple(int(results["heuristic"][k][i]) for k in ("delivered", "frames", "decisions", "invalid_actions"))
        for i, eid in enumerate(tdw24[:4])
    }
    assert got == GOLDEN, f"golden trajectories changed: {got}"
    final, _ = rollout.run_batch(batch.shard(episodes.specs(tdw24)), ("heuristic",), T.Params())
    h = hashlib.sha256()
    for x in (final.agent_pos, final.obj_delivered, final.mem_known, final.mem_pos, final.room_status, final.frame):
        h.update(np.ascontiguousarray(np.asarray(x)).tobytes())
    assert h.hexdigest() == GOLDEN_DIGEST
