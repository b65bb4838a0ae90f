"""`jaxworld` command line: evaluate JAX agents, list split ids, show a house.

    jaxworld eval --split test --episodes 200 --agents heuristic
    jaxworld eval --split tdw24-test --agents heuristic,random --set move_frames=10
    jaxworld ids tdw24-test
    jaxworld show tw0-f04-p0000007-l1-enough-food
    jaxworld render tw0-f04-p4024377-l0-enough-food --agents heuristic -o ep.gif
    jaxworld play tw0-f04-p4024377-l0-enough-food --seat 0 --partner heuristic
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

from jaxworld import types as T


def parse_overrides(items: list[str], base: T.Params | None = None) -> T.Params:
    """Params from `key=value` strings; unknown keys and bad values raise ValueError naming the field."""
    base = base or T.Params()
    fields = {f.name: f for f in dataclasses.fields(T.Params)}
    changes = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep:
            raise ValueError(f"expected key=value, got {item!r}")
        if key not in fields:
            raise ValueError(f"unknown world parameter {key!r}; allowed: {', '.join(fields)}")
        current = getattr(base, key)
        try:
            if isinstance(current, bool):
                if raw.lower() not in ("true", "false", "1", "0"):
                    raise ValueError
                value = raw.lower() in ("true", "1")
            elif isinstance(current, tuple):
                value = tuple(int(v) for v in raw.split(",") if v.strip())
            else:
                value = int(raw)
        except ValueError:
            raise ValueError(f"world parameter {key!r} needs a {type(current).__name__}, got {raw!r}") from None
        changes[key] = value
    return base.replace(**changes)


def _cmd_eval(args) -> int:
    import numpy as np

    from agents import rollout
    from jaxworld import episodes, report

    params = parse_overrides(args.set)
    agents = tuple(a.strip() for a in args.agents.split(",") if a.strip())
    for name in agents:
        rollout.get_policy(name)
    ids = episodes.split_ids(args.split, args.episodes, args.start)
    t0 = time.perf_counter()
    metrics = rollout.run(ids, agents, params, batch_size=args.batch_size)
    seconds = time.perf_counter() - t0
    summary = report.summarize(ids, metrics)
    label = "+".join(agents)
    print(f"{len(ids)} episodes of {args.split!r}, agents {label}, {seconds:.1f} s (compile included)")
    print(report.markdown_table({label: summary}))
    if args.json:
        payload = {
            "split": args.split,
            "agents": list(agents),
            "params": dataclasses.asdict(params),
            "world_version": T.WORLD_VERSION,
            "seconds": seconds,
            "summary": summary,
            "episodes": [
                {"id": eid, **{k: np.asarray(v[i]).item() for k, v in metrics.items()}}
                for i, eid in enumerate(ids)
            ],
        }
        with open(args.json, "w") as f:
            json.dump(payload, f, indent=1)
        print(f"wrote {args.json}")
    return 0


def _cmd_ids(args) -> int:
    from jaxworld import episodes

    for eid in episodes.split_ids(args.split, args.count, args.start):
        print(eid)
    return 0


def _cmd_show(args) -> int:
    from jaxworld import ascii_map

    print(ascii_map.house_text(args.episode_id, parse_overrides(args.set)))
    return 0


def _cmd_render(args) -> int:
    from jaxworld import viewer

    params = parse_overrides(args.set)
    agents = tuple(a.strip() for a in args.agents.split(",") if a.strip())
    frames = viewer.record(args.episode_id, agents, params, every=args.every)
    written = viewer.save(frames, params, gif=args.output, png_dir=args.png, fps=args.fps)
    print(f"{len(frames)} frames of {args.episode_id} -> {written[0] if written else 'nothing'}"
          + (f" (+{len(written) - 1} more)" if len(written) > 1 else ""))
    return 0


def _cmd_play(args) -> int:
    from jaxworld import play

    play.play(args.episode_id, seat=args.seat, partner=args.partner, style=args.style,
              params=parse_overrides(args.set))
    return 0


def build_parser() -> argparse.ArgumentParser:
    from jaxworld import episodes

    parser = argparse.ArgumentParser(prog="jaxworld", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    ev = sub.add_parser("eval", help="run JAX agents (heuristic, oracle, random) on a split")
    ev.add_argument("--split", default="test", choices=episodes.SPLITS)
    ev.add_argument("--episodes", type=int, default=None, help="how many (default: the whole split)")
    ev.add_argument("--start", type=int, default=0, help="first episode index")
    ev.add_argument("--agents", default="heuristic", help="comma-separated, agent i plays name[i %% n]")
    ev.add_argument("--batch-size", type=int, default=1024)
    ev.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="world parameters")
    ev.add_argument("--json", default=None, help="write per-episode metrics and the summary here")
    ev.set_defaults(func=_cmd_eval)

    ids = sub.add_parser("ids", help="print the episode ids of a split")
    ids.add_argument("split", choices=episodes.SPLITS)
    ids.add_argument("--count", type=int, default=None)
    ids.add_argument("--start", type=int, default=0)
    ids.set_defaults(func=_cmd_ids)

    show = sub.add_parser("show", help="print a house as text")
    show.add_argument("episode_id")
    show.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    show.set_defaults(func=_cmd_show)

    render = sub.add_parser("render", help="draw an episode as a GIF and/or PNG frames")
    render.add_argument("episode_id")
    render.add_argument("--agents", default="heuristic")
    render.add_argument("-o", "--output", default=None, help="GIF path")
    render.add_argument("--png", default=None, help="folder for PNG frames")
    render.add_argument("--every", type=int, default=10, help="frames between pictures")
    render.add_argument("--fps", type=int, default=10)
    render.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    render.set_defaults(func=_cmd_render)

    play = sub.add_parser("play", help="play one agent from the terminal")
    play.add_argument("episode_id")
    play.add_argument("--seat", type=int, default=0, help="which agent you play (0 = Alice)")
    play.add_argument("--partner", default="heuristic", choices=("heuristic", "human"))
    play.add_argument("--style", default="full", choices=("full", "compact"))
    play.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    play.set_defaults(func=_cmd_play)
    return parser


def run_parsed(args) -> int:
    """Run a parsed subcommand; bad input (a ValueError) is printed as one line and exits with 2."""
    try:
        return args.func(args)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if getattr(args, "split", None) == "train" and getattr(args, "episodes", 1) is None:
        args.episodes = 100
    return run_parsed(args)


if __name__ == "__main__":
    sys.exit(main())
