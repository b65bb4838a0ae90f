import json

import pytest

from jaxworld import types as T
from jaxworld.cli import parse_overrides


@pytest.mark.parametrize(
    "field,value,fragment",
    [
        ("num_agents", 0, "num_agents must be an integer in [1, 8]"),
        ("move_frames", -1, "move_frames"),
        ("view_radius", 100, "view_radius must be an integer in [0, 64]"),
        ("max_room_size", 3, "max_room_size"),
        ("auto_reset", "yes", "auto_reset must be True or False"),
        ("omniscient", (5,), "omniscient must be a tuple of agent indices in [0, 1]"),
        ("max_frames", 2.5, "max_frames"),
    ],
)
def test_bad_params_name_field_and_range(field, value, fragment):
    with pytest.raises(ValueError) as err:
        T.Params(**{field: value})
    assert fragment in str(err.value)


def test_replace_rejects_unknown_fields():
    with pytest.raises(ValueError, match="unknown Params field.*'speed'.*allowed: num_agents"):
        T.Params().replace(speed=3)


def test_params_are_hashable_for_jit():
    assert hash(T.Params()) == hash(T.Params())
    assert T.Params().replace(move_frames=5) != T.Params()


def test_overrides_parse_types_and_reject_bad_values():
    p = parse_overrides(["move_frames=5", "auto_reset=true", "omniscient=0,1"])
    assert (p.move_frames, p.auto_reset, p.omniscient) == (5, True, (0, 1))
    with pytest.raises(ValueError, match="world.moves: unknown world parameter; allowed: num_agents"):
        parse_overrides(["moves=5"])
    with pytest.raises(ValueError, match=r"world.move_frames: must be an integer \(got 'fast'\)"):
        parse_overrides(["move_frames=fast"])
    with pytest.raises(ValueError, match="world.auto_reset: must be true or false"):
        parse_overrides(["auto_reset=maybe"])
    with pytest.raises(ValueError, match="override must be key=value"):
        parse_overrides(["move_frames"])
    with pytest.raises(ValueError, match="view_radius must be an integer in"):
        parse_overrides(["view_radius=-1"])


# --- costs as traced values --------------------------------------------------------------------------

import jax  # noqa: E402
import numpy as np  # noqa: E402

from jaxworld import cli, economy, episodes, generator, rollout  # noqa: E402


def test_params_are_a_pytree_of_their_costs_with_a_static_rest():
    p = T.Params(move_frames=15, num_agents=3)
    leaves, tree = jax.tree.flatten(p)
    assert leaves == [getattr(p, f) for f in T.COST_FIELDS]
    assert jax.tree.unflatten(tree, leaves) == p
    # Another cost: same tree structure (the jit cache key); another static field: a different one.
    assert jax.tree.structure(p.replace(explore_frames=7)) == tree
    assert jax.tree.structure(p.replace(message_len=64)) != tree
    assert p.static() == T.Params(num_agents=3)


def test_a_changed_cost_reuses_the_compiled_rollout_and_a_sweep_equals_world_by_world():
    ids = episodes.split_ids("test", 6)
    worlds = [T.Params(max_frames=400), T.Params(max_frames=400, move_frames=9, explore_frames=40, view_radius=2)]
    first = rollout.run(ids, ("heuristic",), worlds[0], batch_size=6, shard=False)
    compiled = rollout.run_batch._cache_size()
    second = rollout.run(ids, ("heuristic",), worlds[1], batch_size=6, shard=False)
    assert rollout.run_batch._cache_size() == compiled
    swept = rollout.sweep(ids, ("heuristic",), worlds, batch_size=6)
    for k in ("delivered", "frames", "decisions", "invalid_actions"):
        np.testing.assert_array_equal(swept[k][0], first[k])
        np.testing.assert_array_equal(swept[k][1], second[k])
    assert not np.array_equal(first["decisions"], second["decisions"])  # the sweep did sweep


def test_stacked_worlds_must_share_their_static_part():
    with pytest.raises(ValueError, match="differ in static fields.*only the costs may vary: max_frames"):
        T.stack_params([T.Params(), T.Params(message_len=64)])
    with pytest.raises(ValueError, match="at least one"):
        T.stack_params([])
    s = T.stack_params([T.Params(), T.Params(move_frames=5)])
    assert s.move_frames.tolist() == [T.Params().move_frames, 5] and s.num_agents == 2


def test_the_economy_grid_takes_costs_only_and_names_them():
    with pytest.raises(ValueError, match="'num_agents' is not a cost; allowed: max_frames"):
        economy.sweep({"num_agents": [2, 3]}, count=2)
    with pytest.raises(ValueError, match="at least one value for move_frames"):
        economy.sweep({"move_frames": []}, count=2)


def test_the_economy_grid_reports_every_world(tmp_path):
    worlds = economy.sweep({"move_frames": [9, 17]}, count=4, params=T.Params(max_frames=300), batch_size=4)
    assert [w["costs"] for w in worlds] == [{"move_frames": 9}, {"move_frames": 17}]
    for w in worlds:
        assert set(w["rows"]) == {"no_containers", "rare_vs_enough"} and w["rows"]["no_containers"]["n"] == 4
        assert 0.0 <= w["heuristic"] <= 1.0 and 0.0 <= w["oracle"] <= 1.0
    assert "| move_frames | heuristic | oracle |" in economy.sweep_markdown(worlds)


def test_economy_grid_sweeps_costs_and_refuses_bad_grids(tmp_path, capsys):
    """`jaxworld economy --grid`: the sweep above from the command line. Beside it in this file, with its
    batch shape, so that it runs on the programs the sweep above compiled (max_frames is a traced cost)."""
    out = tmp_path / "grid.json"
    assert cli.main(["economy", "--split", "tdw24-test", "--episodes", "4", "--batch-size", "4",
                     "--grid", "move_frames=9,17", "--json", str(out), "max_frames=200"]) == 0
    printed = capsys.readouterr().out
    assert "2 worlds" in printed and "| move_frames | heuristic | oracle |" in printed
    data = json.loads(out.read_text())
    assert [w["costs"] for w in data["worlds"]] == [{"move_frames": 9}, {"move_frames": 17}]
    assert data["params"]["max_frames"] == 200
    assert cli.main(["economy", "--episodes", "2", "--grid", "move_frames=fast"]) == 2
    assert "--grid 'move_frames=fast': expected FIELD=INT,INT" in capsys.readouterr().err
    assert cli.main(["economy", "--episodes", "2", "--grid", "num_agents=2,3"]) == 2
    assert "'num_agents' is not a cost; allowed: max_frames" in capsys.readouterr().err


# --- world v1 --------------------------------------------------------------------------------------

def test_world_v0_ids_are_refused_naming_the_version():
    with pytest.raises(ValueError, match="from world version 0; this is version 1"):
        episodes.parse_id("tw0-f04-p0000007-l1-enough-food")


def test_an_episode_and_its_rare_twin_differ_in_the_containers_only():
    params = T.Params()
    for eid in episodes.split_ids("test", 8):
        enough = generator.generate(jax.tree.map(lambda x: x[0], episodes.specs([economy.with_setting(eid, "enough")])), params)
        rare = generator.generate(jax.tree.map(lambda x: x[0], episodes.specs([economy.with_setting(eid, "rare")])), params)
        t = slice(0, T.NUM_TARGETS)
        for name in ("room_rect", "room_type", "bed_room", "bed_pos", "agent_pos", "agent_room"):
            np.testing.assert_array_equal(getattr(enough, name), getattr(rare, name), err_msg=name)
        for name in ("obj_pos", "obj_room", "obj_name", "obj_id"):
            np.testing.assert_array_equal(getattr(enough, name)[t], getattr(rare, name)[t], err_msg=name)
        assert int(enough.obj_valid.sum()) == T.NUM_TARGETS + 5 and int(rare.obj_valid.sum()) == T.NUM_TARGETS + 2
        # The placement rules of v1: the Bedroom is the room farthest from the start, no target there, the
        # targets in at most TARGET_ROOMS rooms, rare's containers in one room.
        start = int(enough.agent_room[0])
        dist = np.where(np.asarray(enough.room_valid), np.asarray(enough.room_dist[start]), -1)
        assert dist[int(enough.bed_room)] == dist.max()
        rooms = set(np.asarray(enough.obj_room[t]).tolist())
        assert int(enough.bed_room) not in rooms and len(rooms) <= generator.TARGET_ROOMS
        assert len(set(np.asarray(rare.obj_room)[T.NUM_TARGETS:T.NUM_TARGETS + 2].tolist())) == 1


def test_the_batch_programs_compile_at_llvm_level_1_on_the_cpu_and_give_the_same_episodes():
    """On the CPU the whole-episode programs compile with LLVM's level 1 (a quarter faster to compile);
    their episodes are bit for bit those of XLA's default level."""
    if jax.default_backend() != "cpu":
        pytest.skip("the option is the CPU's only")
    assert rollout.compiler_options() == {"xla_backend_optimization_level": 1}
    specs, params = episodes.specs(episodes.split_ids("test", 2)), T.Params(max_frames=300)
    plain = jax.jit(rollout.run_batch.__wrapped__, static_argnames=("agents",))
    for got, want in zip(jax.tree.leaves(rollout.run_batch(specs, ("heuristic",), params)),
                         jax.tree.leaves(plain(specs, ("heuristic",), params))):
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
