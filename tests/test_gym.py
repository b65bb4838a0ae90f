import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import jaxworld  # registers the env
from jaxworld import gym_env
from jaxworld import types as T


@pytest.fixture(scope="module")
def env():
    return gymnasium.make(jaxworld.ENV_ID, split="tdw24-test").unwrapped


def test_check_env_passes(env):
    check_env(env, skip_render_check=True)


def test_episode_by_menu_index_and_by_text(env):
    obs, info = env.reset(seed=3, options={"episode_id": "tw1-f04-p4024377-l0-enough-food"})
    assert info["episode_id"] == "tw1-f04-p4024377-l0-enough-food"
    assert obs["Alice"]["decide"] == 1 and "Available actions:" in obs["Alice"]["text"]
    assert env.observation_space.contains(obs)
    total = 0.0
    for t in range(60):
        explore = [next(i for i, o in enumerate(env.menus[a]) if o.command.skill == 2) for a in range(2)]
        if t % 2:
            obs, r, term, trunc, info = env.step(np.array(explore))
        else:
            letters = {name: env.menus[a][explore[a]].letter for a, name in enumerate(env.agents)}
            obs, r, term, trunc, info = env.step_text(letters)
            assert set(info["parse_status"].values()) == {"ok"}
        total += r
        if term or trunc:
            break
    assert trunc and not term and info["frames"] == 3000
    assert total == info["delivered"] == 0  # exploring forever delivers nothing


def test_bad_actions(env):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="2 menu indices"):
        env.step(np.array([1, 2, 3]))
    obs, *_ , info = env.step(np.array([31, 31]))  # past the menu: an invalid action
    assert info["invalid_actions"] >= 1
    with pytest.raises(ValueError, match="unknown text style"):
        gym_env.TransportEnv(style="fancy")


def test_vector_env_keeps_batches_in_jax():
    venv = gym_env.TransportVectorEnv(4, split="tdw24-test")
    obs, info = venv.reset(seed=0)
    assert len(obs["Alice"]["text"]) == 4 and all(obs["Alice"]["text"])
    for _ in range(5):
        obs, reward, term, trunc, info = venv.step(np.zeros((4, 2), np.int64))
        assert reward.shape == (4,)
        for name in venv.agents:
            for e in range(4):
                assert bool(obs[name]["text"][e]) == bool(obs[name]["decide"][e])


def run_fresh(code: str) -> str:
    """Run code in a fresh interpreter (nothing imported), return its stdout."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600,
                         env={**__import__("os").environ, "JAX_PLATFORMS": "cpu"})
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout


def test_make_and_make_vec_without_importing_jaxworld_first():
    got = run_fresh(
        "import gymnasium, sys\n"
        f"env = gymnasium.make('jaxworld:{jaxworld.ENV_ID}', split='tdw24-test')\n"
        "obs, info = env.reset(seed=0)\n"
        "venv = gymnasium.make_vec('jaxworld:" + jaxworld.ENV_ID + "', num_envs=2, split='tdw24-test')\n"
        "vobs, vinfo = venv.reset(seed=0)\n"
        "print(type(env.unwrapped).__name__, type(venv.unwrapped).__name__, len(vobs['Alice']['text']),"
        " sorted(vinfo)[:3])\n")
    assert got.split()[:3] == ["TransportEnv", "TransportVectorEnv", "2"]


def test_action_mask_marks_the_menu_of_deciding_agents(env):
    obs, _ = env.reset(seed=0, options={"episode_id": "tw1-f04-p4024377-l0-enough-food"})
    for _ in range(8):
        for a, name in enumerate(env.agents):
            o = obs[name]
            assert o["action_mask"].shape == (gym_env.MAX_MENU,) and o["action_mask"].dtype == np.int8
            if o["decide"]:
                assert o["action_mask"].sum() == o["menu_size"] == len(env.menus[a]) > 0
                assert o["action_mask"][: o["menu_size"]].all()
            else:
                assert o["action_mask"].tolist() == [1] + [0] * (gym_env.MAX_MENU - 1)
        assert env.observation_space.contains(obs)
        # A masked random choice is always a menu entry: never an invalid action.
        pick = [int(env.np_random.choice(np.flatnonzero(obs[n]["action_mask"]))) for n in env.agents]
        obs, r, term, trunc, info = env.step(np.array(pick))
        assert info["invalid_actions"] == 0


def test_message_text_arrives_as_written_utf8():
    env = gym_env.TransportEnv(split="tdw24-test", allow_message=True)
    env.reset(seed=0, options={"episode_id": "tw1-f04-p4024377-l0-enough-food"})
    obs, *_ = env.step_text({"Alice": "send a message: Le café est dans la cuisine 🍞", "Bob": "A"})
    while not obs["Bob"]["decide"]:
        obs, *_ = env.step_text({})
    assert "Le café est dans la cuisine 🍞" in obs["Bob"]["text"]
    assert env.observation_space.contains(obs)
    assert not env.observation_space["Bob"]["text"].contains("bell\x07")
    assert gym_env._clean("a\x07b\nc") == "a?b\nc"


def test_vector_env_info_has_metrics_and_make_vec_works():
    venv = gymnasium.make_vec(jaxworld.ENV_ID, num_envs=3, split="tdw24-test")
    assert isinstance(venv.unwrapped, gym_env.TransportVectorEnv)
    obs, info = venv.reset(seed=0)
    assert obs["Alice"]["action_mask"].shape == (3, gym_env.MAX_MENU)
    for key in ("transport_rate", "success", "delivered", "frames", "decisions", "messages", "invalid_actions"):
        assert info[key].shape == (3,)
    for _ in range(4):
        obs, reward, term, trunc, info = venv.step(np.zeros((3, 2), np.int64))
    assert (info["frames"] > 0).all() and (info["decisions"] > 0).all()
    assert np.allclose(info["transport_rate"], info["delivered"] / 10)
    with pytest.raises(ValueError, match="num_envs must be an integer >= 1"):
        gym_env.TransportVectorEnv(0)


def test_an_explore_under_way_is_not_reported_as_a_success():
    # Quick moves, so that Bob's walk ends well before Alice's explore.
    env = gym_env.TransportEnv(split="tdw24-test", params=T.Params(move_frames=2, explore_frames=200))
    obs, _ = env.reset(seed=0, options={"episode_id": "tw1-f04-p4024377-l0-enough-food"})
    explore = next(i for i, o in enumerate(env.menus[0]) if o.command.skill == 2)
    go = next(i for i, o in enumerate(env.menus[1]) if o.command.skill == 1)  # Bob: a short walk
    obs, *_ = env.step(np.array([explore, go]))
    assert not obs["Alice"]["decide"] and obs["Bob"]["decide"]  # Alice explores for 200 frames
    line = [ln for ln in obs["Alice"]["text"].splitlines() if "explore current room" in ln and "frame 0" in ln]
    assert line and "running" in line[0] and "success" not in line[0]
    while not obs["Alice"]["decide"]:
        obs, *_ = env.step(np.array([0, 0]))
    line = [ln for ln in obs["Alice"]["text"].splitlines() if "explore current room" in ln and "frame 0" in ln]
    assert line and "success" in line[0]
