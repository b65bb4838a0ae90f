"""The evaluation harness and trace collector: many episodes in lock-step decision rounds.

    results = Harness(load_config("configs/eval/react_tiny.yaml")).run()

Each round: one device-to-host transfer, menus and texts of the deciding agents only, every pending
request of the batch sent to its backend together, answers parsed (re-asked, then a stated default), one
jitted step of the whole batch (:mod:`agents.rounds`, :mod:`agents.decide`). Finished episodes are
written at once (one JSON line each, :mod:`jaxworld.trace`) and their slots refilled with the next ones.

Running the same command again finishes only the missing episodes (those without a final record, and
those that ended in a backend error); the results equal an uninterrupted run's, since every answer
depends only on (seed, episode, agent, decision) and the world is batch invariant.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Iterator

from agents import results as R
from agents.config import EvalConfig, build_backends, validate_eval_config
from agents.decide import Decider
from agents.llm.base import Sampling
from agents.planners import make_planner
from agents.progress import Progress
from agents.rounds import RoundLoop, compile_world
from agents.shards import check_shard
from jaxworld.trace import UNSCORED, EpisodeTrace, TraceWriter, read_records
from jaxworld import episodes, policies
from jaxworld.config import world_params
from jaxworld.policies.population import Population, team_habits
from jaxworld import types as T


def jax_entry(seat: "Seat"):
    """A JAX seat's entry of the team policy: its name, or a population seat's Population built from its
    options (prevalence: habit -> p, seed, epsilon_rate). Other JAX seats take no options."""
    options = seat.options
    if seat.planner != "population":
        if options:
            raise ValueError(f"seat {seat.planner!r} takes no options, got {sorted(options)}")
        return seat.planner
    unknown = sorted(set(options) - {"prevalence", "seed", "epsilon_rate"})
    if unknown:
        raise ValueError(f"population seat: unknown option(s) {unknown}; allowed: prevalence, seed, epsilon_rate")
    common = {"seed": options.get("seed", 0), "epsilon_rate": options.get("epsilon_rate", 0.2)}
    if "prevalence" not in options:
        return Population(**common)
    prevalence = options["prevalence"]
    if not isinstance(prevalence, dict):
        raise ValueError(f"population seat: prevalence must be a mapping of habit -> p, got {prevalence!r}")
    return Population.of(**common, **prevalence)


@dataclasses.dataclass
class Seat:
    """One agent of the team: a JAX planner, or an LLM planner on a backend."""

    planner: str
    backend: str | None = None
    options: dict = dataclasses.field(default_factory=dict)

    @property
    def is_jax(self) -> bool:
        return self.planner in policies.NAMES


class Harness:
    def __init__(self, config: dict | EvalConfig, backends: dict[str, Any] | None = None, lanes: int = 1,
                 shard: tuple[int, int] | None = None):
        """`config`: an eval config (see configs/eval/*.yaml and agents.config). `backends`: ready backend
        objects by name (else built from config['backends']). `lanes`: how many lanes the batch steps in
        (more overlap one lane's step with the others' decisions, which pays only with a free core or an
        accelerator; results do not depend on it). `shard`: (i, n) plays only shard i of n of the
        config's episodes (see `episode_ids`; :func:`merge` joins the shards' folders into one run)."""
        self.shard = check_shard(shard)
        self.config = cfg = validate_eval_config(config)
        self.config_hash = R.config_hash(cfg)
        self.seats = [Seat(s["planner"], s.get("backend"), dict(s.get("options") or {})) for s in cfg["agents"]]
        self.params = policies.with_oracle_seats(world_params(cfg["world"]), tuple(s.planner for s in self.seats))
        self.backends = backends if backends is not None else build_backends(cfg["backends"])
        for s in self.seats:
            if not s.is_jax and s.backend not in self.backends:
                raise ValueError(f"agents: seat {s.planner!r} names backend {s.backend!r}; "
                                 f"defined backends: {sorted(self.backends)}")
        self.planners = {i: make_planner(s.planner, sampling=self._seat_sampling(s), prompt_dir=cfg["prompt_dir"],
                                         **s.options)
                         for i, s in enumerate(self.seats) if not s.is_jax}
        self.team = [s.planner for s in self.seats]
        A = self.params.num_agents
        # Each JAX seat's team entry (a population seat's own Population); an LLM seat's place in the JAX team
        # policy is never used, so it repeats a JAX seat's entry (computed once).
        self.entries = [jax_entry(s) if s.is_jax else s.planner for s in self.seats]
        filler = next((e for e, s in zip(self.entries, self.seats) if s.is_jax), "heuristic")
        jax_team = tuple(self.entries[self.seat_of(i)] if self.seats[self.seat_of(i)].is_jax else filler
                         for i in range(A))
        self.world = compile_world(self.params, jax_team, cfg["round_frames"])
        self.decider = Decider(self.planners, self.team, self.seat_of, self._ask, self.params, cfg["style"],
                               cfg["seed"], cfg["reask"], cfg["default_action"], cfg["trace_prompts"],
                               cfg["trace_jax_prompts"], cfg["explore_status"])
        self.lanes = lanes
        self._world_params = dataclasses.asdict(self.params)

    def _seat_sampling(self, seat: Seat) -> Sampling:
        over = seat.options.pop("sampling", None) if seat.options else None
        return Sampling(**{**self.config["sampling"], **(over or {})})

    def _habits(self, episode_id: str) -> list[list[str]] | None:
        """Per agent, the habits its population seat drew in this episode (None without such a seat)."""
        if not any(isinstance(e, Population) for e in self.entries):
            return None
        return team_habits(tuple(self.entries), episodes.specs([episode_id]), self.params)[0]

    def seat_of(self, agent: int) -> int:
        return agent % len(self.seats)

    def _ask(self, seat: int, requests: list) -> list:
        return self.backends[self.seats[seat].backend].generate(requests)

    def episode_ids(self) -> list[str]:
        """The episodes this config asks for, in order; with a shard (i, n), every n-th of them from the
        i-th on (a function of the config alone, so shards never overlap and together cover the run)."""
        cfg = self.config
        ids = episodes.split_ids(cfg["split"], cfg["episodes"], cfg["start"])
        if self.shard is not None:
            i, n = self.shard
            ids = ids[i::n]
        return ids

    def todo(self) -> list[str]:
        """The episodes still to play: without a final record, or ended by a backend error."""
        done = read_records(self.config["output"], self.config_hash)
        return [e for e in self.episode_ids() if e not in done or not done[e].scored]

    def run(self, progress: bool = True) -> dict:
        """Play the missing episodes, then write and return the results of the whole split."""
        todo = self.todo()
        if todo:
            with TraceWriter(self.config["output"]) as writer:
                for _ in self.rounds(todo, writer, progress):
                    pass
        return self.write_results()

    def rounds(self, todo: list[str], writer: TraceWriter, progress: bool = False) -> Iterator[int]:
        """The decision loop over the episodes `todo`, as a generator: yields how many agents decided in
        each lane round (a benchmark can run a few rounds of the real loop)."""
        bar = Progress(len(todo), progress)

        def finish(trace: EpisodeTrace, metrics: dict, status: str) -> None:
            writer.write(trace.finish(status, metrics, self.config_hash, T.WORLD_VERSION, self._world_params,
                                      self.team, self._habits(trace.episode_id)))
            if status not in UNSCORED:
                bar.episode_done()

        loop = RoundLoop(self.world, self.decider, {i for i, s in enumerate(self.seats) if s.is_jax},
                         set(self.planners), self.seat_of, self.params, self.config["batch_size"],
                         self.config["max_invalid"], finish, self.lanes)
        try:
            for decided in loop.rounds(todo):
                yield decided
                bar.update(loop.stats.decisions, loop.stats.tokens)
        finally:
            bar.close()

    def write_results(self) -> dict:
        """results.json and results.md over every episode of the config found in the output folder."""
        records = read_records(self.config["output"], self.config_hash)
        return R.write_results(self.config, self.config_hash, self.team, T.WORLD_VERSION, self.episode_ids(),
                               records)
