"""`jaxworld` command line: evaluate JAX agents, list split ids, show a house.

    jaxworld eval --split test --episodes 200 --agents heuristic
    jaxworld eval --split tdw24-test --agents heuristic,random move_frames=10
    jaxworld ids tdw24-test
    jaxworld show tw1-f04-p0000007-l1-enough-food
    jaxworld render tw1-f04-p4024377-l0-enough-food --agents heuristic -o ep.gif
    jaxworld view runs/eval/react_tiny -o view/index.html
    jaxworld play tw1-f04-p4024377-l0-enough-food --seat 0 --partner heuristic

World parameters are given as positional KEY=VALUE items (the same override syntax as every config of
the project: see jaxworld.config). Bad input ends with one line on stderr and exit code 2 (`--debug`
shows the traceback).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time

from jaxworld import types as T


def parse_overrides(items: list[str], base: T.Params | None = None) -> T.Params:
    """World Params from `key=value` items; unknown keys and bad values raise a ConfigError naming the field."""
    from jaxworld.config import apply_overrides, world_params

    return world_params(apply_overrides({}, items), base, where="world")


def _int_at_least(low: int):
    """An argparse type: an integer >= low, refused with the bound named."""
    def check(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer >= {low}, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be an integer >= {low}, got {value}")
        return value

    return check


positive_int = _int_at_least(1)
non_negative_int = _int_at_least(0)


def _cmd_eval(args) -> int:
    import numpy as np

    from jaxworld import episodes, policies, report, rollout
    from jaxworld.files import check_writable, write_json_atomic

    params = parse_overrides(args.overrides)
    names = tuple(a.strip() for a in args.agents.split(",") if a.strip())
    population = _population(args) if "population" in names else None
    if population is None and (args.habit or args.population_seed):
        raise ValueError("--habit and --population-seed are options of `--agents population`")
    agents = tuple(population if n == "population" else n for n in names)
    for name in agents:
        policies.get_policy(name)
    if args.json:
        check_writable(args.json)
    ids = episodes.split_ids(args.split, args.episodes, args.start)
    t0 = time.perf_counter()
    metrics = rollout.run(ids, agents, params, batch_size=args.batch_size)
    seconds = time.perf_counter() - t0
    summary = report.summarize(ids, metrics)
    label = "+".join(names)
    habits = None
    if population is not None:  # what each agent drew, recorded with its episode
        from jaxworld.policies.population import team_habits

        habits = team_habits(agents, episodes.specs(ids), params)
    print(f"{len(ids)} episodes of {args.split!r}, agents {label}, {seconds:.1f} s (compile included)")
    print(report.markdown_table({label: summary}))
    if args.json:
        payload = {
            "split": args.split,
            "agents": list(names),
            "params": dataclasses.asdict(params),
            "world_version": T.WORLD_VERSION,
            "seconds": seconds,
            "summary": summary,
            "episodes": [
                {"id": eid, **{k: np.asarray(v[i]).item() for k, v in metrics.items()},
                 **({"habits": habits[i]} if habits is not None else {})}
                for i, eid in enumerate(ids)
            ],
        }
        if population is not None:
            payload["population"] = {"prevalence": dict(population.prevalence), "seed": population.seed,
                                     "epsilon_rate": population.epsilon_rate}
        write_json_atomic(args.json, payload)
        print(f"wrote {args.json}")
    return 0


def _population(args):
    """The Population of `--agents population` from --habit NAME=P items and --population-seed."""
    from jaxworld.policies.population import DEFAULT_PREVALENCE, Population

    if not args.habit:
        return Population(tuple(DEFAULT_PREVALENCE.items()), args.population_seed)
    given = {}
    for item in args.habit:
        name, sep, raw = item.partition("=")
        try:
            given[name] = float(raw) if sep else math.nan
        except ValueError:
            raise ValueError(f"--habit {item!r}: the prevalence must be a number in [0, 1]") from None
    return Population.of(seed=args.population_seed, **given)


def _cmd_economy(args) -> int:
    from jaxworld import economy
    from jaxworld.files import check_writable, write_json_atomic

    params = parse_overrides(args.overrides)
    if args.json:
        check_writable(args.json)
    t0 = time.perf_counter()
    if args.grid:
        grid = {}
        for item in args.grid:
            name, sep, raw = item.partition("=")
            try:
                grid[name] = [int(v) for v in raw.split(",") if v.strip()] if sep else []
            except ValueError:
                raise ValueError(f"--grid {item!r}: expected FIELD=INT,INT,... (e.g. move_frames=16,17)") from None
        worlds = economy.sweep(grid, args.split, args.episodes, params, batch_size=args.batch_size)
        print(f"{args.episodes} episodes of {args.split!r}, world v{T.WORLD_VERSION}, {len(worlds)} worlds; "
              f"{time.perf_counter() - t0:.0f} s")
        print(economy.sweep_markdown(worlds))
        if args.json:
            write_json_atomic(args.json, {"split": args.split, "world_version": T.WORLD_VERSION, "worlds": worlds,
                                          "params": dataclasses.asdict(params)})
            print(f"wrote {args.json}")
        return 0
    result = economy.economy(args.split, args.episodes, params, batch_size=args.batch_size)
    result["seconds"] = time.perf_counter() - t0
    print(f"{args.episodes} episodes of {args.split!r}, world v{T.WORLD_VERSION}: plain heuristic Comp. "
          f"{result['heuristic']:.3f}; {result['seconds']:.0f} s")
    print(economy.markdown(result))
    if args.json:
        write_json_atomic(args.json, {**result, "params": dataclasses.asdict(params)})
        print(f"wrote {args.json}")
    return 0


def _cmd_ids(args) -> int:
    from jaxworld import episodes

    for eid in episodes.split_ids(args.split, args.count, args.start):
        print(eid)
    return 0


def _cmd_show(args) -> int:
    from jaxworld import ascii_map

    print(ascii_map.house_text(args.episode_id, parse_overrides(args.overrides)))
    return 0


def _cmd_render(args) -> int:
    from jaxworld import viewer

    if args.trace:  # an episode of a trace folder (LLM or JAX seats): the world at each of its decisions
        if args.overrides:
            raise ValueError("render --trace replays the run's own world params; drop the KEY=VALUE items "
                             f"{args.overrides}")
        frames, params = viewer.record_trace(args.trace, args.episode_id)
    else:
        params = parse_overrides(args.overrides)
        agents = tuple(a.strip() for a in args.agents.split(",") if a.strip())
        frames = viewer.record(args.episode_id, agents, params, every=args.every)
    written = viewer.save(frames, params, gif=args.output, png_dir=args.png, fps=args.fps)
    print(f"{len(frames)} frames of {args.episode_id} -> {written[0] if written else 'nothing'}"
          + (f" (+{len(written) - 1} more)" if len(written) > 1 else ""))
    return 0


def _cmd_view(args) -> int:
    import os

    from jaxworld import html_view
    from jaxworld.files import check_writable

    if args.episode_id:
        out = args.output or os.path.join(args.run_dir, "view", html_view.page_name(args.episode_id))
        check_writable(out)
        html_view.write_episode(args.run_dir, args.episode_id, out)
        print(f"wrote {out}")
        return 0
    out = args.output or os.path.join(args.run_dir, "view", "index.html")
    check_writable(out)
    path, pages, failed = html_view.write_run(args.run_dir, out, log=print if args.verbose else (lambda s: None))
    print(f"wrote {path} and {pages} episode pages beside it" + (f" ({failed} episodes could not be replayed: "
                                                               "see the index)" if failed else ""))
    return 0


def _cmd_play(args) -> int:
    from jaxworld import play

    play.play(args.episode_id, seat=args.seat, partner=args.partner, style=args.style,
              params=parse_overrides(args.overrides))
    return 0


def build_parser() -> argparse.ArgumentParser:
    from jaxworld import episodes

    parser = argparse.ArgumentParser(prog="jaxworld", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    ev = sub.add_parser("eval", help="run JAX agents (heuristic, oracle, random) on a split")
    ev.add_argument("--split", default="test", choices=episodes.SPLITS, help="which episodes (default: test)")
    ev.add_argument("--episodes", type=positive_int, default=None,
                    help="how many (default: the whole split; 100 for train)")
    ev.add_argument("--start", type=non_negative_int, default=0, help="first episode index")
    ev.add_argument("--agents", default="heuristic",
                    help="comma-separated (heuristic, oracle, random, population), agent i plays name[i %% n]")
    ev.add_argument("--habit", action="append", default=[], metavar="NAME=P",
                    help="population: a habit's prevalence in [0, 1] (repeat; default: every habit at 0.15)")
    ev.add_argument("--population-seed", type=int, default=0, help="population: the seed of the habit draw")
    ev.add_argument("--batch-size", type=positive_int, default=1024, help="episodes per compiled batch")
    ev.add_argument("--json", default=None, help="write per-episode metrics and the summary here")
    ev.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="world parameters, e.g. move_frames=10")
    ev.set_defaults(func=_cmd_eval)

    eco = sub.add_parser("economy", help="paired differences: each habit, rare vs enough, room division")
    eco.add_argument("--split", default="test", choices=episodes.SPLITS, help="which episodes (default: test)")
    eco.add_argument("--episodes", type=positive_int, default=512, help="how many episodes (paired)")
    eco.add_argument("--batch-size", type=positive_int, default=512, help="episodes per compiled batch")
    eco.add_argument("--json", default=None, help="write the rows here")
    eco.add_argument("--grid", action="append", default=[], metavar="FIELD=V1,V2",
                     help="sweep a cost over these values (repeatable; every combination is one world, all "
                          "in one compiled program): heuristic, oracle, no_containers and rare_vs_enough per world")
    eco.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="world parameters")
    eco.set_defaults(func=_cmd_economy)

    ids = sub.add_parser("ids", help="print the episode ids of a split")
    ids.add_argument("split", choices=episodes.SPLITS, help="a split: " + ", ".join(episodes.SPLITS))
    ids.add_argument("--count", type=positive_int, default=None, help="how many (default: the whole split)")
    ids.add_argument("--start", type=non_negative_int, default=0, help="first episode index")
    ids.set_defaults(func=_cmd_ids)

    show = sub.add_parser("show", help="print a house as text")
    show.add_argument("episode_id", help="an episode id (see `jaxworld ids`)")
    show.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="world parameters")
    show.set_defaults(func=_cmd_show)

    render = sub.add_parser("render", help="draw an episode as a GIF and/or PNG frames")
    render.add_argument("episode_id", help="an episode id (see `jaxworld ids`)")
    render.add_argument("--agents", default="heuristic", help="comma-separated JAX agents")
    render.add_argument("--trace", default=None, metavar="RUN_DIR",
                        help="draw the episode as traced in this run folder (any seats, LLM too): one picture "
                             "per decision, replayed from the trace")
    render.add_argument("-o", "--output", default=None, help="GIF path")
    render.add_argument("--png", default=None, help="folder for PNG frames")
    render.add_argument("--every", type=positive_int, default=10, help="frames between pictures")
    render.add_argument("--fps", type=positive_int, default=10, help="GIF frames per second")
    render.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="world parameters")
    render.set_defaults(func=_cmd_render)

    view = sub.add_parser("view", help="write HTML pages that replay the episodes of a trace folder",
                          description="Write self-contained HTML pages (no network, no server) that replay "
                                      "traced episodes: the map at each decision, a timeline, prompts, answers, "
                                      "messages and memory. Without EPISODE_ID: an index of the run and one page "
                                      "per episode beside it.")
    view.add_argument("run_dir", metavar="RUN_DIR", help="a folder with traces-*.jsonl (the output of agents eval)")
    view.add_argument("episode_id", nargs="?", default=None, metavar="EPISODE_ID",
                      help="one episode of the run (default: all of them, with an index page)")
    view.add_argument("-o", "--output", default=None,
                      help="the page to write (default: RUN_DIR/view/EPISODE_ID.html, or RUN_DIR/view/index.html)")
    view.add_argument("-v", "--verbose", action="store_true", help="print each episode as its page is written")
    view.set_defaults(func=_cmd_view)

    play = sub.add_parser("play", help="play one agent from the terminal",
                          description="Play one agent from the terminal. At the prompt: a letter (B), an option's "
                                      "text, 'send a message: ...', 'help', or 'quit' (also Ctrl-D or Ctrl-C), "
                                      "which stops and prints the episode's metrics so far.")
    play.add_argument("episode_id", help="an episode id (see `jaxworld ids`)")
    play.add_argument("--seat", type=non_negative_int, default=0, help="which agent you play (0 = Alice)")
    play.add_argument("--partner", default="heuristic", choices=("heuristic", "human"), help="who plays the other seat")
    play.add_argument("--style", default="full", choices=("full", "compact"), help="how observations are written")
    play.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="world parameters")
    play.set_defaults(func=_cmd_play)
    add_common_flags(parser)
    return parser


def add_common_flags(parser: argparse.ArgumentParser) -> None:
    """--version and --debug, as every command line of the project has them."""
    from importlib import metadata

    try:
        version = metadata.version("jaxworld")
    except metadata.PackageNotFoundError:
        version = "unknown"
    parser.add_argument("--version", action="version", version=f"%(prog)s {version} (world v{T.WORLD_VERSION})")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error")
    for action in parser._actions:  # subcommands take --debug too (`jaxworld eval --debug ...`)
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                sub.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                                 help="show the traceback of an error")


def run_parsed(args) -> int:
    """Run a parsed subcommand (with JAX's persistent compilation cache on, see jaxworld.compile_cache).
    Bad input (a ValueError, a missing file) is one line on stderr and exit code 2; `--debug` raises it
    with its traceback instead."""
    from jaxworld import compile_cache

    compile_cache.enable()
    try:
        return args.func(args)
    except (ValueError, OSError) as e:
        if getattr(args, "debug", False):
            raise
        message = str(e).splitlines()[0] if str(e) else type(e).__name__
        print(f"error: {message}", file=sys.stderr)
        return 2


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if getattr(args, "split", None) == "train" and getattr(args, "episodes", 1) is None:
        args.episodes = 100
    return run_parsed(args)


if __name__ == "__main__":
    sys.exit(main())
