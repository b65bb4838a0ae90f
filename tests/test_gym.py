import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import jaxworld  # noqa: F401  (registers the env)
from jaxworld import gym_env


@pytest.fixture(scope="module")
def env():
    return gymnasium.make("jaxworld/Transport-v0", split="tdw24-test").unwrapped


def test_check_env_passes(env):
    check_env(env, skip_render_check=True)


def test_episode_by_menu_index_and_by_text(env):
    obs, info = env.reset(seed=3, options={"episode_id": "tw0-f04-p4024377-l0-enough-food"})
    assert info["episode_id"] == "tw0-f04-p4024377-l0-enough-food"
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
