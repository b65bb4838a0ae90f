"""A behaviour population: the heuristic with per-episode habits, for trace collection and the law study.

Each agent of an episode draws its habits from a seeded distribution (each habit on with its prevalence),
from the episode's own key: the same episode id gives the same habits at any batch size. Inside an
episode a habit fires deterministically (the draw is per episode, not per decision), so that a student
that imitates what most traces do still inherits the habits of the traces it learns from.

Habits (:data:`HABITS`):
- `no_containers`: never fetch a container;
- `re_explore`: explore the room it is in again, even when it has seen all of it (each time it did
  something else there since);
- `chatter`: every fourth decision, send a message with a fixed text (it costs frames, says nothing);
- `wander`: every third decision, walk into the nearest room it has fully seen, when nothing is to fetch;
- `return_late`: head for the bed with too small a margin on the way back;
- `small_trips`: go to the bed as soon as it carries anything;
- `epsilon`: take a random action (as the random agent) with probability `epsilon_rate` at each decision;
- `divide_rooms`: first announce a division of the rooms (this agent takes the rooms r with r % A == a),
  in a message that costs its frames; every population agent that has received a division honours it
  (explores its own rooms first; the partner's once its own are done).

    from jaxworld.policies.population import Population
    pop = Population.of(no_containers=0.3, chatter=0.2, seed=1)
    team = (pop,)                        # a team entry, like "heuristic" (see jaxworld.policies)
    flags = pop.draw(specs, params)      # bool[B, A, len(HABITS)]: what each agent drew
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from jaxworld import generator, messages
from jaxworld import types as T
from jaxworld.policies.heuristic import Habits, decide, memory_belief, to_action
from jaxworld.policies.random_agent import random_policy

HABITS = ("no_containers", "re_explore", "chatter", "wander", "return_late", "small_trips", "epsilon",
          "divide_rooms")
CHATTER_TEXT = "I am still working on it."
DIVIDE_TEXT = "Let us divide the rooms: I explore mine, you explore yours."
# The default mix: each habit in about one agent in six.
DEFAULT_PREVALENCE = {h: 0.15 for h in HABITS}
_STREAM = 0x5EED  # folds the population's draw away from the world's own random streams


@dataclasses.dataclass(frozen=True)
class Population:
    """Habit prevalences (habit -> probability in [0, 1]), the draw's seed and the epsilon habit's rate.
    Frozen and hashable: a team entry and a static argument of jitted rollouts."""

    prevalence: tuple[tuple[str, float], ...] = tuple(DEFAULT_PREVALENCE.items())
    seed: int = 0
    epsilon_rate: float = 0.2  # how often the epsilon habit acts at random

    def __post_init__(self):
        seen = set()
        for name, p in self.prevalence:
            if name not in HABITS:
                raise ValueError(f"population: unknown habit {name!r}; allowed: {', '.join(HABITS)}")
            if name in seen:
                raise ValueError(f"population: habit {name!r} given twice")
            seen.add(name)
            if not isinstance(p, (int, float)) or isinstance(p, bool) or not (0.0 <= p <= 1.0) or math.isnan(p):
                raise ValueError(f"population: prevalence of {name} must be a number in [0, 1], got {p!r}")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool):
            raise ValueError(f"population: seed must be an integer, got {self.seed!r}")
        if not isinstance(self.epsilon_rate, (int, float)) or not 0.0 <= self.epsilon_rate <= 1.0:
            raise ValueError(f"population: epsilon_rate must be a number in [0, 1], got {self.epsilon_rate!r}")

    @classmethod
    def of(cls, seed: int = 0, epsilon_rate: float = 0.2, **prevalence: float) -> "Population":
        """Only the habits named have a prevalence (the others 0): `Population.of(chatter=1.0)`."""
        return cls(tuple(prevalence.items()), seed, epsilon_rate)

    @classmethod
    def only(cls, habit: str, seed: int = 0) -> "Population":
        """Every agent has `habit` and no other (for the economy's paired rows)."""
        return cls.of(seed=seed, **{habit: 1.0})

    def rates(self) -> jax.Array:
        given = dict(self.prevalence)
        return jnp.asarray([given.get(h, 0.0) for h in HABITS], jnp.float32)

    def flags(self, spec: T.EpisodeSpec, num_agents: int, rates: jax.Array | None = None) -> jax.Array:
        """bool[A, len(HABITS)]: the habits of each agent of the episode `spec` (vmap for a batch).
        `rates` (float[len(HABITS)], may be traced) replaces the prevalences; the draw's uniforms stay the
        same, so two rate vectors give paired draws (an agent with a habit under lower rates keeps it)."""
        _, layout_key = generator.spec_keys(spec)
        key = jax.random.fold_in(jax.random.fold_in(layout_key, _STREAM), self.seed)
        return jax.random.uniform(key, (num_agents, len(HABITS))) < (self.rates() if rates is None else rates)

    def draw(self, specs: T.EpisodeSpec, params: T.Params) -> np.ndarray:
        """bool[B, A, len(HABITS)] for a batch of specs, on the host."""
        return np.asarray(_drawer(self, params.num_agents)(specs))

    def policy(self, rates: jax.Array | None = None):
        """The team policy entry; `rates` (may be traced) replaces the prevalences (see `flags`)."""
        return lambda key, state, params: population_policy(self, state, params, rates)


@functools.lru_cache(maxsize=32)
def _drawer(pop: Population, num_agents: int):
    """The jitted batch draw of a population, compiled once (the harness draws at every finished episode)."""
    return jax.jit(jax.vmap(lambda s: pop.flags(s, num_agents)))


def team_habits(team: tuple, specs: T.EpisodeSpec, params: T.Params) -> list[list[list[str]]]:
    """Per episode of `specs`, per agent, the habits it drew: agent a plays team[a % len(team)], and only
    Population entries draw habits (every other agent has none)."""
    A = params.num_agents
    per_agent = [team[a % len(team)] for a in range(A)]
    drawn = {pop: pop.draw(specs, params) for pop in set(e for e in per_agent if isinstance(e, Population))}
    B = int(np.asarray(specs.family).shape[0])
    return [[[h for h, on in zip(HABITS, drawn[e][b, a]) if on] if isinstance(e, Population) else []
             for a, e in enumerate(per_agent)] for b in range(B)]


def _division_heard(state: T.State, a, marker: jax.Array) -> jax.Array:
    """Whether agent a has sent or received a room-division message."""
    n = marker.shape[0]
    is_division = jnp.all(state.msg_bytes[:, :n] == marker, axis=1) & (state.msg_len > 0)
    slots = jnp.arange(state.msg_len.shape[0])
    filled = slots < jnp.minimum(state.msg_count, state.msg_len.shape[0])
    mine = state.msg_sender == a
    return jnp.any(is_division & filled & (state.msg_received[a] | mine))


def population_policy(pop: Population, state: T.State, params: T.Params, rates: jax.Array | None = None) -> T.Action:
    """Actions of every agent of one episode under their habits (deciding agents' entries are used).
    `rates` replaces the prevalences (a traced vector: one program for many mixes); the epsilon habit's
    random branch is compiled in when the population or `rates` can give it."""
    A = params.num_agents
    flags = pop.flags(state.spec, A, rates)
    on = {h: flags[:, i] for i, h in enumerate(HABITS)}
    chatter = messages.encode(CHATTER_TEXT, params.message_len)
    divide = messages.encode(DIVIDE_TEXT, params.message_len)
    marker = jnp.asarray(divide.data[: min(24, divide.length)])
    rooms = jnp.arange(T.MAX_ROOMS)

    def one(a):
        heard = _division_heard(state, a, marker)
        habits = Habits(
            no_containers=on["no_containers"][a], re_explore=on["re_explore"][a], chatter=on["chatter"][a],
            wander=on["wander"][a], return_late=on["return_late"][a], small_trips=on["small_trips"][a],
            announce=on["divide_rooms"][a] & (state.decisions[a] == 0),
            my_rooms=jnp.where(heard, rooms % A == a, True))
        return decide(state, a, memory_belief(state, a), params, habits)

    decisions = jax.vmap(one)(jnp.arange(A))
    act = to_action(decisions, params)
    # The message of a send-message decision: the division's first, the chatter's otherwise.
    first = on["divide_rooms"] & (state.decisions == 0)
    msg = jnp.where(first[:, None], jnp.asarray(divide.data), jnp.asarray(chatter.data))
    length = jnp.where(first, divide.length, chatter.length)
    sending = act.skill == T.Skill.SEND_MESSAGE
    act = act._replace(msg=jnp.where(sending[:, None], msg, act.msg), msg_len=jnp.where(sending, length, act.msg_len))
    if rates is None and dict(pop.prevalence).get("epsilon", 0.0) == 0.0:
        return act
    # epsilon: a random action, drawn from the episode's own key, the frame and the agent.
    _, layout_key = generator.spec_keys(state.spec)
    u = jax.random.uniform(jax.random.fold_in(jax.random.fold_in(layout_key, _STREAM + 1), state.frame), (A,))
    rand = random_policy(None, state, params)
    coin = on["epsilon"] & (u < pop.epsilon_rate)
    return jax.tree.map(lambda r, x: jnp.where(coin.reshape(coin.shape + (1,) * (x.ndim - 1)), r, x), rand, act)
