"""A random agent: a uniformly random skill with random arguments among what it knows.

A floor for result tables (random < heuristic < oracle). Its randomness comes from the episode's own
key, the frame and the agent index, so results do not depend on the batch.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxworld.policies.heuristic import to_action
from jaxworld import generator
from jaxworld import types as T

_SKILLS = jnp.asarray(
    [T.Skill.GO_TO, T.Skill.EXPLORE, T.Skill.GRASP_TARGET, T.Skill.GRASP_CONTAINER, T.Skill.PUT_IN,
     T.Skill.TRANSPORT],
    jnp.int32,
)


def random_policy(key: jax.Array, state: T.State, params: T.Params) -> T.Action:
    del key
    _, layout_key = generator.spec_keys(state.spec)
    frame_key = jax.random.fold_in(jax.random.fold_in(layout_key, 7), state.frame)

    def one(a):
        k = jax.random.split(jax.random.fold_in(frame_key, a), 4)
        skill = _SKILLS[jax.random.randint(k[0], (), 0, len(_SKILLS))]
        room = jax.random.categorical(k[1], jnp.where(state.room_valid, 0.0, -jnp.inf))
        known = state.mem_known[a]
        obj = jax.random.categorical(k[2], jnp.where(known, 0.0, -1e9))
        held = state.hands[a]
        arg0 = jnp.where(skill == T.Skill.GO_TO, room, jnp.where(skill == T.Skill.PUT_IN, held[0], obj))
        arg1 = held[1]
        return jnp.stack([skill, arg0, arg1]).astype(jnp.int32)

    return to_action(jax.vmap(one)(jnp.arange(params.num_agents)), params)
