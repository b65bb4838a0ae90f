"""Whole episodes of JAX policies (:mod:`jaxworld.policies`) inside one jitted program, batched and sharded
over local devices."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import PartitionSpec

from jaxworld import batch, dynamics, episodes
from jaxworld import types as T
from jaxworld.policies import Policy, get_policy, team_policy, with_oracle_seats
from jaxworld.policies.population import HABITS, Population

def compiler_options() -> dict:
    """XLA options for the whole-episode programs: on the CPU, LLVM's optimisation level 1 instead of the
    default 2, which compiles these large programs about a quarter faster and runs them as fast
    (BENCHMARKS.md, world throughput); elsewhere XLA's defaults (not measured off the CPU)."""
    return {"xla_backend_optimization_level": 1} if jax.default_backend() == "cpu" else {}


def _world_jit(static_argnames: tuple[str, ...]):
    """jax.jit with :func:`compiler_options`, decided at the first call (when the backend is known; at
    import it would start the backend before a CLI has set its flags)."""

    def wrap(fun):
        jitted = []

        def compiled():
            if not jitted:
                jitted.append(jax.jit(fun, static_argnames=static_argnames, compiler_options=compiler_options()))
            return jitted[0]

        @functools.wraps(fun)
        def call(*args, **kwargs):
            return compiled()(*args, **kwargs)

        call.lower = lambda *args, **kwargs: compiled().lower(*args, **kwargs)
        call._cache_size = lambda: compiled()._cache_size()
        return call

    return wrap


# Frames per decision round. Under vmap a round lasts as long as its slowest episode, so a bound keeps
# one long skill from holding the batch; results do not depend on it (BENCHMARKS.md, world throughput, on the round length).
ROUND_FRAMES = 32
# play_batch ends a round once no more than this share of the live episodes still advance: deciding
# costs the batch less than one frame does, so the episodes that wait are served at once rather than held
# for the slowest one. Results do not depend on it (BENCHMARKS.md, world throughput, on the round quorum).
ROUND_QUORUM = 0.75


def decision_round(policy: Policy, params: T.Params):
    """One decision round of an episode, `state -> state`: the deciding agents get the policy's action,
    then the world advances until someone must decide again (at most ROUND_FRAMES frames). A finished
    episode's round returns its state bit for bit (nobody decides; its frame loop stops at once)."""
    key = jax.random.key(0)

    def one_round(s: T.State) -> T.State:
        return dynamics.step_until_decision(s, policy(key, s, params), params, ROUND_FRAMES)

    return one_round


def run_episode(spec: T.EpisodeSpec, policy: Policy, params: T.Params) -> T.State:
    """One episode to its end: deciding agents get the policy's action, in bounded decision rounds.

    Frame for frame the same as applying the policy's action to the deciding agents before every frame
    (the policy is a function of the state; agents that do not decide ignore it), but the policy runs
    once per round and quiet frames are jumped over (dynamics.step_until_decision).
    """
    return jax.lax.while_loop(lambda s: ~s.done, decision_round(policy, params), dynamics.reset(spec, params))


def play_batch(specs: T.EpisodeSpec, policy: Policy, params: T.Params,
               quorum: float = ROUND_QUORUM) -> T.State:
    """Final states of a batch of episodes, bit for bit those of vmapping :func:`run_episode`, in one loop
    of rounds over the batch.

    A round gives the deciding agents the policy's action, then runs the frame loop of
    dynamics.step_until_decision for the whole batch at once, each episode stepping while it is
    `running` (for at most ROUND_FRAMES frames), and stops once no more than `quorum` (a share in
    [0, 1]) of the live episodes still step: 0 holds every round for its slowest episode. An episode
    stopped mid-skill goes on in the next round, where none of its agents decides (the action goes to
    deciding agents only), so its frames are those of run_episode. A finished episode is never stepped
    and its round keeps its state. A frame's messages are pushed only when some episode sent one
    (dynamics.advance_to_event_held): under vmap a push writes every episode's buffer."""
    if not 0.0 <= quorum <= 1.0:
        raise ValueError(f"play_batch: quorum must be a share in [0, 1], got {quorum}")
    key = jax.random.key(0)
    decide = jax.vmap(lambda s: dynamics.apply_actions(s, policy(key, s, params), dynamics.needs_decision(s), params))
    advance = jax.vmap(lambda taken, s: dynamics.advance_to_event_held(taken, s, ROUND_FRAMES, params))
    deliver = jax.vmap(lambda s, outbox: dynamics.deliver(s, outbox, params))

    def post(s, outbox):  # under vmap a push writes every episode's buffer: push only when one was sent
        return jax.lax.cond(jnp.any(outbox.sent), deliver, lambda s, _: s, s, outbox)

    def stepping(taken, s):
        return (taken < ROUND_FRAMES) & jax.vmap(dynamics.running)(s)

    def go_on(c):
        taken, s, first = c
        step = stepping(taken, s)
        return jnp.any(step) & (first | (jnp.sum(step) > quorum * jnp.sum(~s.done)))

    def frame_loop_body(c):
        taken, s, _ = c
        step = stepping(taken, s)
        keep = lambda new, old: jnp.where(step.reshape(step.shape + (1,) * (new.ndim - 1)), new, old)  # noqa: E731
        new_taken, new_s, outbox = advance(taken, s)
        s = jax.tree.map(keep, new_s, s)  # (the message buffers pass through unchanged: no select)
        outbox = outbox._replace(sent=outbox.sent & step[:, None])
        return keep(new_taken, taken), post(s, outbox), jnp.zeros((), bool)

    def one_round(s):
        taken = jnp.zeros(s.done.shape, jnp.int32)
        return jax.lax.while_loop(go_on, frame_loop_body, (taken, decide(s), jnp.ones((), bool)))[1]

    state = jax.vmap(lambda sp: dynamics.reset(sp, params))(specs)
    return jax.lax.while_loop(lambda s: ~jnp.all(s.done), one_round, state)


@_world_jit(static_argnames=("agents", "split"))
def run_batch(specs: T.EpisodeSpec, agents: tuple[str, ...], params: T.Params, split: bool = True):
    """Final states and metrics of a batch of episode specs played to their end by the team `agents`.
    The costs of `params` are traced: another cost reuses the compiled program. With `split`, a batch
    that divides by the local device count is split over the devices, each playing its share in its
    own loop; without it, one loop plays the whole batch. The results are the same."""
    policy = team_policy(agents)

    def play(specs, params):
        final = play_batch(specs, policy, params)
        return final, jax.vmap(dynamics.metrics)(final)

    return (_per_device(play, specs) if split else play)(specs, params)


def _per_device(play, specs):
    """`play(specs, params)` run by each local device on its share of the batch, in its own loop.

    Under plain jit a sharded batch's while loop is one loop for all devices: each iteration's
    condition is an all-reduce, so every device waits for the slowest lane anywhere. shard_map gives
    each device its own loop, which ends with its own episodes. A batch that does not divide by the
    device count (or one device) runs as it is. The world has no collectives, so shard_map's
    varying-axis checks (check_vma) are off."""
    mesh = batch.mesh()
    n = jax.tree.leaves(specs)[0].shape[0]
    if mesh.size == 1 or n % mesh.size:
        return play
    return jax.shard_map(play, mesh=mesh, in_specs=(PartitionSpec("batch"), PartitionSpec()),
                         out_specs=PartitionSpec("batch"), check_vma=False)


@_world_jit(static_argnames=("agents",))
def sweep_batch(specs: T.EpisodeSpec, agents: tuple[str, ...], worlds: T.Params):
    """Metrics [W, B] of every episode of `specs` in every world of `worlds` (:func:`types.stack_params`),
    in one program (vmap over the costs of one loop over the episodes; under that vmap the loop selects
    each world's state after every round again)."""
    policy = team_policy(agents)

    def one_world(params):
        final = play_batch(specs, policy, params)
        return jax.vmap(dynamics.metrics)(final)

    return jax.vmap(one_world)(worlds)


def run(ids: list[str], agents: tuple[str, ...] = ("heuristic",), params: T.Params = T.Params(),
        batch_size: int = 1024, shard: bool = True):
    """Run the episodes `ids` with JAX agents; returns per-episode metrics as numpy arrays.

    Episodes run in batches of `batch_size`, sharded over all local devices when `shard`.
    """
    agents = tuple(agents)
    for name in agents:
        get_policy(name)
    params = with_oracle_seats(params, agents)
    out: dict[str, list[np.ndarray]] = {}
    for lo in range(0, len(ids), batch_size):
        chunk = ids[lo : lo + batch_size]
        specs, n = batch.pad_to_devices(episodes.specs(chunk)) if shard else (episodes.specs(chunk), len(chunk))
        if shard:
            specs = batch.shard(specs)
        _, m = run_batch(specs, agents, params, split=shard)
        for k, v in m.items():
            out.setdefault(k, []).append(np.asarray(v)[:n])
    return dynamics.exact_metrics({k: np.concatenate(v) for k, v in out.items()})


def sweep(ids: list[str], agents: tuple[str, ...], worlds: list[T.Params], batch_size: int = 512):
    """Per-world, per-episode metrics ([len(worlds), len(ids)] numpy arrays) of the team `agents` on the
    episodes `ids` in each of `worlds`, which may differ in their costs only: one compiled program for
    the whole sweep (the costs are a vmapped pytree). The same figures as `run` world by world."""
    agents = tuple(agents)
    for name in agents:
        get_policy(name)
    stacked = T.stack_params([with_oracle_seats(p, agents) for p in worlds])
    out: dict[str, list[np.ndarray]] = {}
    for lo in range(0, len(ids), batch_size):
        chunk = ids[lo : lo + batch_size]
        m = sweep_batch(episodes.specs(chunk), agents, stacked)
        for k, v in m.items():
            out.setdefault(k, []).append(np.asarray(v))
    return dynamics.exact_metrics({k: np.concatenate(v, axis=1) for k, v in out.items()})


@_world_jit(static_argnames=("agents", "population"))
def mix_sweep_batch(specs: T.EpisodeSpec, agents: tuple, population: Population, rates: jax.Array,
                    params: T.Params):
    """Metrics [M, B] of every episode of `specs` for every habit mix of `rates` (float[M, len(HABITS)]):
    the team's `population` entries play with each row of rates in turn, in one program."""

    def one_mix(r):
        policy = team_policy(agents, {population: population.policy(r)})
        final = play_batch(specs, policy, params)
        return jax.vmap(dynamics.metrics)(final)

    return jax.vmap(one_mix)(rates)


def mix_sweep(ids: list[str], agents: tuple, population: Population, mixes: list[dict[str, float]],
              params: T.Params = T.Params(), batch_size: int = 256):
    """Per-mix, per-episode metrics ([len(mixes), len(ids)] numpy arrays) of the team `agents`, whose
    `population` entries play each habit mix (habit -> prevalence; habits not named are off) in turn.
    The mixes share the population's draw (its seed): an episode's agents are paired across mixes, and a
    habit an agent has at prevalence p it keeps at any prevalence above p. One compiled program for any
    number of mixes of the same count."""
    agents = tuple(agents)
    if population not in agents:
        raise ValueError("mix_sweep: the population must be one of the team's entries")
    for name in agents:
        get_policy(name)
    for mix in mixes:
        Population.of(**mix)  # names and ranges checked, with the population's own errors
    rates = np.asarray([[float(m.get(h, 0.0)) for h in HABITS] for m in mixes], np.float32)
    params = with_oracle_seats(params, agents)
    out: dict[str, list[np.ndarray]] = {}
    for lo in range(0, len(ids), batch_size):
        m = mix_sweep_batch(episodes.specs(ids[lo: lo + batch_size]), agents, population, rates, params)
        for k, v in m.items():
            out.setdefault(k, []).append(np.asarray(v))
    return dynamics.exact_metrics({k: np.concatenate(v, axis=1) for k, v in out.items()})
