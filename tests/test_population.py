"""The behaviour population: habits drawn per episode, fired as described, batch invariant; the economy."""

import hashlib

import jax
import numpy as np
import pytest

from agents.harness import Harness
from jaxworld import economy, episodes, rollout
from jaxworld import types as T
from jaxworld.policies.population import CHATTER_TEXT, HABITS, Population
from jaxworld.trace import load_records

WORLD = {"max_frames": 600}


def _digest(tree) -> str:
    h = hashlib.sha256()
    for x in jax.tree.leaves(tree):
        h.update(np.ascontiguousarray(np.asarray(x)).tobytes())
    return h.hexdigest()


def test_a_population_without_habits_is_the_heuristic_bit_for_bit():
    ids = episodes.split_ids("tdw24-test", 6)
    specs = episodes.specs(ids)
    params = T.Params(**WORLD)
    plain, _ = rollout.run_batch(specs, ("heuristic",), params)
    none, _ = rollout.run_batch(specs, (Population.of(chatter=0.0, wander=0.0),), params)
    assert _digest(plain) == _digest(none)


def test_habits_are_drawn_per_episode_with_their_prevalence_at_any_batch_size():
    params = T.Params()
    ids = episodes.split_ids("train", 400)
    pop = Population.of(seed=1, chatter=0.5, wander=0.1)
    flags = pop.draw(episodes.specs(ids), params)
    assert flags.shape == (400, 2, len(HABITS))
    share = flags.mean((0, 1))
    assert abs(share[HABITS.index("chatter")] - 0.5) < 0.06 and abs(share[HABITS.index("wander")] - 0.1) < 0.04
    assert share[HABITS.index("re_explore")] == 0.0
    alone = np.stack([pop.draw(episodes.specs([e]), params)[0] for e in ids[:5]])
    assert np.array_equal(alone, flags[:5])  # the same episode draws the same habits in any batch
    other = Population.of(seed=2, chatter=0.5, wander=0.1).draw(episodes.specs(ids), params)
    assert not np.array_equal(other, flags)  # the seed is part of the draw


@pytest.mark.parametrize("options, message", [
    ({"chater": 0.5}, "unknown habit 'chater'; allowed: no_containers"),
    ({"chatter": 1.5}, r"prevalence of chatter must be a number in \[0, 1\], got 1.5"),
    ({"chatter": -0.1}, r"prevalence of chatter must be a number in \[0, 1\]"),
    ({"chatter": "often"}, r"prevalence of chatter must be a number in \[0, 1\], got 'often'"),
])
def test_bad_habits_are_refused_before_anything_compiles(options, message):
    with pytest.raises(ValueError, match=message):
        Population.of(**options)


def test_habits_fire_as_described(tmp_path):
    """A mixed population in the harness: each agent's traced decisions follow the habits it drew."""
    prevalence = {"no_containers": 0.5, "chatter": 0.5, "small_trips": 0.5}
    cfg = {"name": "mix", "split": "train", "episodes": 8, "batch_size": 8, "world": WORLD,
           "agents": [{"planner": "population", "options": {"prevalence": prevalence, "seed": 4}}],
           "output": str(tmp_path)}
    Harness(cfg, {}).run(progress=False)
    seen = {h: [False, False] for h in prevalence}  # each habit seen on and off
    for rec in load_records(str(tmp_path)):
        for a, habits in enumerate(rec.habits):
            mine = rec.of(a)
            skills = [d.command.skill for d in mine]
            for h in prevalence:
                seen[h][h in habits] = True
            if "no_containers" in habits:
                assert "grasp_container" not in skills
            said = [d.choice.text for d in mine if d.command.skill == "send_message"]
            if "chatter" in habits:
                assert said and all(t == f"send a message: {CHATTER_TEXT}" for t in said)
            else:
                assert not said
            if "small_trips" in habits:  # off to the bed with whatever it holds, full or not
                for d, nxt in zip(mine, mine[1:]):
                    if d.command.skill == "grasp_target" and d.result == "success":
                        assert nxt.command.skill in ("transport", "put_in", "send_message"), nxt
    assert all(all(v) for v in seen.values()), seen


def test_economy_rows_are_paired_differences():
    r = economy.paired(np.array([0.5, 0.7, 0.9]), np.array([0.5, 0.6, 0.6]))
    assert r["n"] == 3 and abs(r["diff"] - (0.0 + 0.1 + 0.3) / 3) < 1e-12 and r["ci95"] > 0
    eid = episodes.split_ids("test", 1)[0]
    rare = economy.with_setting(eid, "rare")
    assert "-rare-" in rare and economy.with_setting(rare, "enough") == economy.with_setting(eid, "enough")
    assert episodes.parse_id(rare)[:3] == episodes.parse_id(eid)[:3]
    result = economy.economy("tdw24-test", 4, T.Params(**WORLD), batch_size=4, habits=("chatter",))
    assert set(result["rows"]) == {"chatter", "rare_vs_enough"}
    assert result["rows"]["chatter"]["n"] == 4 and result["rows"]["chatter"]["diff"] <= 0.0
    assert "| chatter |" in economy.markdown(result)


def test_each_population_seat_is_its_own_and_other_jax_seats_take_no_options(tmp_path):
    """Regression: only the first population seat's options were read (a second one's, even bad ones, were
    ignored), and options on a heuristic seat were dropped without a word."""
    seat = lambda **o: {"planner": "population", "options": o}  # noqa: E731
    base = {"split": "tdw24-test", "episodes": 1, "batch_size": 1, "world": WORLD, "output": str(tmp_path)}
    with pytest.raises(ValueError, match=r"population seat: unknown option\(s\) \['bogus'\]"):
        Harness({**base, "agents": [seat(seed=1), seat(bogus=3)]}, {})
    with pytest.raises(ValueError, match=r"seat 'heuristic' takes no options, got \['seed'\]"):
        Harness({**base, "agents": [{"planner": "heuristic", "options": {"seed": 1}}]}, {})
    h = Harness({**base, "agents": [seat(prevalence={"chatter": 1.0}), seat(prevalence={"wander": 1.0})]}, {})
    assert h._habits(episodes.split_ids("tdw24-test", 1)[0]) == [["chatter"], ["wander"]]


def test_team_habits_name_only_population_agents_and_the_draw_compiles_once():
    from jaxworld.policies import population as P

    pop = Population.of(chatter=1.0)
    specs = episodes.specs(episodes.split_ids("tdw24-test", 3))
    assert P.team_habits((pop, "heuristic"), specs, T.Params()) == [[["chatter"], []]] * 3
    before = P._drawer.cache_info().misses
    pop.draw(specs, T.Params())
    pop.draw(specs, T.Params())
    assert P._drawer.cache_info().misses == before  # compiled by the first draw above, not once per call


def test_world_omniscient_is_refused_in_eval_configs():
    from agents.config import validate_eval_config

    with pytest.raises(ValueError, match="world: omniscient: the oracle.s seats see everything"):
        validate_eval_config({"world": {"omniscient": [0]}})
