import jax
import numpy as np
import pytest

from jaxworld import episodes, generator
from jaxworld import types as T


def test_id_round_trip():
    eid = episodes.episode_id(4, 7, 1, 1, 0)
    assert eid == "tw1-f04-p0000007-l1-rare-food"
    assert episodes.parse_id(eid) == (4, 7, 1, 1, 0)


@pytest.mark.parametrize(
    "bad,fragment",
    [
        ("nonsense", "malformed episode id"),
        ("tw9-f04-p0000007-l1-rare-food", "world version 9"),
        ("tw1-f99-p0000007-l1-rare-food", "family must be in [0, 39]"),
        ("tw1-f04-p0000007-l1-many-food", "malformed"),
    ],
)
def test_bad_ids_are_explained(bad, fragment):
    with pytest.raises(ValueError) as err:
        episodes.parse_id(bad)
    assert fragment in str(err.value)


def test_split_shapes():
    assert len(episodes.split_ids("test")) == 1000
    assert len(set(episodes.split_ids("test"))) == 1000
    for split, families in (("tdw24-test", generator.TEST_FAMILIES), ("tdw24-train", generator.TRAIN_FAMILIES)):
        ids = episodes.split_ids(split)
        parsed = [episodes.parse_id(e) for e in ids]
        assert len(ids) == 24
        assert len({(f, p) for f, p, *_ in parsed}) == 2  # 2 floorplans
        assert len({(f, p, l) for f, p, l, *_ in parsed}) == 6  # x 3 layouts
        assert {(c, t) for *_, c, t in parsed} == {(0, 0), (0, 1), (1, 0), (1, 1)}
        assert all(f in families for f, *_ in parsed)
    test_fp = {episodes.parse_id(e)[:2] for e in episodes.split_ids("tdw24-test")}
    train_fp = {episodes.parse_id(e)[:2] for e in episodes.split_ids("tdw24-train")}
    assert not test_fp & train_fp


def test_train_and_test_use_disjoint_floorplan_families():
    assert not set(generator.TRAIN_FAMILIES) & set(generator.TEST_FAMILIES)
    train = {episodes.parse_id(e)[0] for e in episodes.split_ids("train", 300)}
    test = {episodes.parse_id(e)[0] for e in episodes.split_ids("test", 300)}
    assert train <= set(generator.TRAIN_FAMILIES) and test <= set(generator.TEST_FAMILIES)


def test_split_ids_are_stable_and_sliceable():
    assert episodes.split_ids("train", 5, start=10) == episodes.split_ids("train", 15)[10:]
    with pytest.raises(ValueError, match="unknown split 'dev'; allowed: train, test"):
        episodes.split_ids("dev")
    with pytest.raises(ValueError, match="has 24 episodes"):
        episodes.split_ids("tdw24-test", 30)
    with pytest.raises(ValueError, match="unlimited"):
        episodes.split_ids("train")


def test_same_id_regenerates_identically(world):
    from conftest import one_spec

    eid = episodes.split_ids("test", 1)[0]
    a = world["reset"](one_spec(eid))
    b = jax.jit(lambda s: __import__("jaxworld.dynamics").dynamics.reset(s, T.Params()))(one_spec(eid))
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
