"""JAX policies that play inside the jitted program: the heuristic (the paper's MHP row), the oracle
(full observability) and a random floor. Each is `policy(key, state, params) -> Action` for every agent;
agents that are not deciding ignore their entry.

    from jaxworld import policies
    team = policies.team_policy(("heuristic", "random"))   # agent i plays names[i % len(names)]
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

from jaxworld import types as T
from jaxworld.policies.heuristic import heuristic_policy
from jaxworld.policies.oracle import oracle_policy
from jaxworld.policies.population import Population
from jaxworld.policies.random_agent import random_policy

Policy = Callable[[jax.Array, T.State, T.Params], T.Action]

POLICIES: dict[str, Policy] = {
    "heuristic": heuristic_policy,
    "oracle": oracle_policy,
    "random": random_policy,
}
NAMES = tuple(POLICIES) + ("population",)


def get_policy(name: "str | Population") -> Policy:
    """The policy called `name`, or a Population's (`population` alone is the default mix)."""
    if isinstance(name, Population):
        return name.policy()
    if name == "population":
        return Population().policy()
    if name not in POLICIES:
        raise ValueError(f"unknown JAX agent {name!r}; allowed: {', '.join(NAMES)}")
    return POLICIES[name]


def team_policy(names: tuple, policies_of: dict | None = None) -> Policy:
    """Agent i follows policy names[i % len(names)] (e.g. ('heuristic', 'random'); an entry may be a
    Population). Each distinct entry is computed once. `policies_of`: entry -> policy, replacing the
    entry's own (a Population with traced rates)."""
    distinct = list(dict.fromkeys(names))
    policies = [(policies_of or {}).get(n) or get_policy(n) for n in distinct]

    def policy(key, state, params):
        acts = [p(key, state, params) for p in policies]
        if len(acts) == 1:
            return acts[0]
        pick = jnp.asarray([distinct.index(names[i % len(names)]) for i in range(params.num_agents)])
        return jax.tree.map(
            lambda *xs: jnp.choose(pick.reshape(pick.shape + (1,) * (xs[0].ndim - 1)), xs, mode="clip"), *acts
        )

    return policy


def with_oracle_seats(params: T.Params, agents: tuple[str, ...]) -> T.Params:
    """Give the agents played by the oracle full observability."""
    seats = tuple(i for i in range(params.num_agents) if agents[i % len(agents)] == "oracle")
    return params.replace(omniscient=seats)
