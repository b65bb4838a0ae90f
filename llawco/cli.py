"""`llawco` command line: the whole chain, or one stage at a time.

    llawco run --config configs/llawco/cpu_demo.yaml
    llawco analyze --config ...   llawco laws --config ...   llawco select --config ...
    llawco reflect --config ...   llawco sft --config ...   llawco eval --config ...
    llawco backbone --config ...  (build the CPU backbone by behaviour cloning)
    llawco ablate --config ...    (the ablation table)
"""

from __future__ import annotations

import argparse
import json
import sys

STAGES = ("collect", "backbone", "analyze", "laws", "select", "reflect", "sft", "eval")


def main(argv: list[str] | None = None) -> int:
    from llawco.pipeline import load_pipeline_config, run

    p = argparse.ArgumentParser(prog="llawco", description=__doc__.splitlines()[0])
    p.add_argument("command", choices=("run", "ablate") + STAGES)
    p.add_argument("--config", required=True)
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE")
    args = p.parse_intermixed_args(argv)  # KEY=VALUE may follow --config
    try:
        cfg = load_pipeline_config(args.config, args.overrides)
        if args.command == "ablate":
            from llawco.ablate import ablate_config, run as ablate

            ablate_config(cfg)  # a bad ablate section fails before hours of work
            run(cfg)  # the Full chain first (cached: skipped when done)
            results = ablate(cfg)
            print(results["table"])
            print(f"-> {ablate_config(cfg)['output']}/ablations.md")
            return 0
        stages = None if args.command == "run" else (args.command,)
        report = run(cfg, stages)
        if args.command == "run" and cfg.get("ablate"):
            from llawco.ablate import run as ablate

            report["ablate"] = ablate(cfg)["table"]
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for stage, what in report.items():
        print(f"{stage}: {what if isinstance(what, str) else json.dumps(what)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
