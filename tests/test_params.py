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
