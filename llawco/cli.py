"""`llawco` command line: the whole chain, or one stage at a time.

    llawco run --config configs/llawco/cpu_demo.yaml
    llawco analyze --config ...   llawco laws --config ...   llawco select --config ...
    llawco reflect --config ...   llawco sft --config ...   llawco eval --config ...
    llawco backbone --config ...  (build the CPU backbone by behaviour cloning)
    llawco ablate --config ...    (the ablation table)
    llawco ceiling --config ...   (the idealised-imitation ceiling of every row, in JAX)
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

from jaxworld.cli import add_common_flags, run_parsed

EXIT_PARTIAL = 3  # as `agents eval`: some episodes ended outside the agents' play and are not scored
COMMANDS = {
    "run": "the whole chain (then the ablations when the config has an ablate section)",
    "ablate": "the ablation table: every variant of the ablate section beside Full",
    "ceiling": "the idealised-imitation ceiling of every variant (JAX, nothing trained)",
    "collect": "collect traces with the collect config (resumable)",
    "backbone": "build the CPU backbone by behaviour cloning",
    "analyze": "stage 1: a failure reason for each failed episode",
    "laws": "stage 2: at most K laws from the reasons",
    "select": "stage 3: keep the successful episodes that follow the laws",
    "reflect": "stage 4: a law-citing thought for every step of the retained episodes",
    "sft": "stage 5: fine-tune on the reflected data",
    "eval": "stage 6: law-guided inference on the test episodes",
}


def _run(args) -> int:
    from llawco.ablate import ablate_config, check_outputs
    from llawco.ablate import run as ablate
    from llawco.pipeline import load_pipeline_config, run

    cfg = load_pipeline_config(args.config, args.overrides)
    if args.command == "ceiling":
        from llawco import ceiling

        ablate_config(cfg)  # the ablate section names the rows
        result = _timed("ceiling", lambda: ceiling.ceiling(cfg, args.split, args.episodes, args.start))
        print(ceiling.markdown(result))
        js, md = ceiling.write(result, ablate_config(cfg)["output"])
        print(f"-> {md}")
        return 0
    if args.command == "ablate":
        check_outputs(cfg)  # a bad ablate section or output path fails before hours of work
        for path in args.check or ():
            if not os.path.isfile(path):
                raise ValueError(f"--check: {path} is not a file (give a committed ablations.md)")
        _timed("full chain", lambda: run(cfg))  # cached: skipped when done
        results = _timed("ablations", lambda: ablate(cfg))
        print(results["table"])
        print(f"-> {ablate_config(cfg)['output']}/ablations.md")
        if args.check:
            return _check_table(results["table"], args.check)
        return 0
    stages = None if args.command == "run" else (args.command,)
    report = _timed(args.command, lambda: run(cfg, stages))
    if args.command == "run" and cfg.get("ablate"):
        report["ablate"] = _timed("ablations", lambda: ablate(cfg))["table"]
    unscored = report.pop("unscored", 0)
    for stage, what in report.items():
        print(f"{stage}: {what if isinstance(what, str) else json.dumps(what)}")
    if unscored and not args.allow_partial:
        print(f"llawco {args.command}: {unscored} evaluation episodes are unscored (exit {EXIT_PARTIAL}; run "
              f"again to finish them, or pass --allow-partial)", file=sys.stderr)
        return EXIT_PARTIAL
    return 0


def table_of(markdown: str) -> list[str]:
    """The lines of the first Markdown table in a text."""
    lines = markdown.splitlines()
    start = next((i for i, line in enumerate(lines) if line.startswith("|")), len(lines))
    end = next((i for i in range(start, len(lines)) if not lines[i].startswith("|")), len(lines))
    return lines[start:end]


def made_on(markdown: str) -> str | None:
    """The CPU a committed table names in its "Made on:" line (None for a table made before tables named it)."""
    from llawco.ablate import MADE_ON

    line = next((line for line in markdown.splitlines() if line.startswith(MADE_ON)), None)
    return line[len(MADE_ON):].rstrip(".") if line else None


def _check_table(table: str, committed: list[str]) -> int:
    """0 when the ablation table equals the first table of one of the committed files, else 1 with the lines
    that differ from the table made on this kind of CPU (the first file when none was): a committed result
    gone stale. Several files because training is deterministic on one kind of CPU, not across them."""
    import difflib

    from agents.results import describe_machine, machine

    here = describe_machine(machine())
    texts = {}
    for path in committed:
        with open(path, encoding="utf-8") as f:
            texts[path] = f.read()
    got = table_of(table)
    for path, text in texts.items():
        if table_of(text) == got:
            print(f"llawco ablate --check: the table equals {path} (made on {made_on(text) or 'an unrecorded CPU'})")
            return 0
    nearest = next((p for p, text in texts.items() if made_on(text) == here), committed[0])
    print(f"llawco ablate --check: the table differs from {nearest}:", file=sys.stderr)
    sys.stderr.writelines(line + "\n" for line in difflib.unified_diff(table_of(texts[nearest]), got, nearest,
                                                                        "this run", lineterm=""))
    made = "; ".join(f"{p}: {made_on(t) or 'an unrecorded CPU'}" for p, t in texts.items())
    print(f"llawco ablate --check: this run was made on {here}; the committed tables on {made}. "
          f"Another kind of CPU trains another model: where none was made on this one, add this run's "
          f"ablations.md beside them and pass it with a further --check", file=sys.stderr)
    return 1


def _timed(what: str, fn):
    t0 = time.perf_counter()
    out = fn()
    print(f"[{what}: {time.perf_counter() - t0:.1f} s]", file=sys.stderr)
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="llawco", description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="commands:\n" + "\n".join(f"  {k:<9} {v}" for k, v in COMMANDS.items()))
    add_common_flags(p)
    p.add_argument("command", choices=tuple(COMMANDS), help="what to run (see below)")
    p.add_argument("--config", required=True, help="a pipeline config (configs/llawco/*.yaml)")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="dotted config overrides, e.g. k=3")
    p.add_argument("--check", action="append", default=None, metavar="FILE",
                   help="ablate: exit 1 unless the table equals the first table of FILE (a committed result); "
                   "repeat it for tables made on other kinds of CPU (any one equal passes)")
    p.add_argument("--split", default=None, help="ceiling: episodes of this split instead of the eval config's "
                   "(tune a study on train episodes, never on its test episodes)")
    p.add_argument("--episodes", type=int, default=None, help="ceiling: how many episodes")
    p.add_argument("--start", type=int, default=None, help="ceiling: the first episode's index in the split")
    p.add_argument("--allow-partial", action="store_true",
                   help=f"exit 0 even when evaluation episodes are unscored (else exit {EXIT_PARTIAL})")
    p.set_defaults(func=_run)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_intermixed_args(argv)  # KEY=VALUE may follow --config
    return run_parsed(args)


if __name__ == "__main__":
    sys.exit(main())
