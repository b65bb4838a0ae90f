"""The oracle: the heuristic's rules on the true state (full observability), with partners' fetch
targets claimed so that no two agents go for the same object. An upper bound for result tables."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxworld.policies.heuristic import decide, oracle_belief, to_action
from jaxworld import types as T


def oracle_policy(key: jax.Array, state: T.State, params: T.Params) -> T.Action:
    del key
    # Agents decide one after another so that a claim made this frame is seen by the next agent.
    def one(carry, a):
        s = carry
        act = decide(s, a, oracle_belief(s, a), params)
        s = s._replace(
            skill=s.skill.at[a].set(jnp.where(s.skill[a] == T.Skill.NONE, act[0], s.skill[a])),
            skill_arg=s.skill_arg.at[a].set(jnp.where(s.skill[a] == T.Skill.NONE, act[1:], s.skill_arg[a])),
        )
        return s, act

    _, acts = jax.lax.scan(one, state, jnp.arange(params.num_agents))
    return to_action(acts, params)
