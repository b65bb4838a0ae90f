"""`agents` command line: evaluate planners, serve a local model, build a tiny model.

    agents eval --config configs/eval/react_tiny.yaml episodes=4 sampling.temperature=0
    agents eval --config configs/eval/react_vllm.yaml --shard 0/4      # then: agents merge DIR... -o OUT
    agents serve --model runs/tiny-model --port 8000
    agents tiny-model --out runs/tiny-model
"""

from __future__ import annotations

import argparse
import os
import sys

from jaxworld.cli import add_common_flags, non_negative_int, positive_int, run_parsed
from jaxworld.files import check_writable

EXIT_PARTIAL = 3  # `agents eval`: some episodes are unscored (backend errors), unless --allow-partial


def _cmd_eval(args) -> int:
    from agents.config import load_config
    from agents.harness import Harness

    cfg = load_config(args.config, args.overrides)
    if args.shard is not None:  # each shard in its own folder: `agents merge` joins them
        from agents.shards import shard_folder

        cfg["output"] = shard_folder(cfg["output"], args.shard)
    check_writable(os.path.join(cfg["output"], "results.json"))
    results = Harness(cfg, shard=args.shard).run(progress=not args.quiet)
    print(results["table"])
    print(f"statuses: {results['statuses']}  ->  {cfg['output']}/results.json")
    return _exit_code(results, args, "eval", "run again to finish them")


def _cmd_merge(args) -> int:
    from agents.shards import merge

    check_writable(os.path.join(args.output, "results.json"))
    results = merge(args.folders, args.output)
    print(results["table"])
    print(f"merged {len(args.folders)} folders: statuses {results['statuses']}  ->  {args.output}/results.json")
    return _exit_code(results, args, "merge", "finish the shards that miss them")


def _exit_code(results: dict, args, command: str, remedy: str) -> int:
    """0, or EXIT_PARTIAL (with a line saying why) when episodes are unscored and no --allow-partial."""
    if results["scored"] < results["asked"] and not args.allow_partial:
        print(f"agents {command}: {results['asked'] - results['scored']} of {results['asked']} episodes are "
              f"unscored (exit {EXIT_PARTIAL}; {remedy}, or pass --allow-partial)", file=sys.stderr)
        return EXIT_PARTIAL
    return 0


def _shard(text: str):
    from agents.shards import parse_shard

    try:
        return parse_shard(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _cmd_serve(args) -> int:
    from agents.serve import serve

    serve(args.model, adapter=args.adapter, host=args.host, port=args.port, batch_size=args.batch_size,
          name=args.name)
    return 0


def _cmd_tiny(args) -> int:
    from agents.tiny_model import make_tiny_model

    out = make_tiny_model(args.out, episodes=args.episodes, rounds=args.rounds, vocab_size=args.vocab,
                          hidden=args.hidden, layers=args.layers, seed=args.seed)
    print(f"saved a tiny model to {out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="agents", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    ev = sub.add_parser("eval", help="run planners on a split (resumable)")
    ev.add_argument("--config", required=True, help="an eval config (configs/eval/*.yaml)")
    ev.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="dotted config overrides, e.g. episodes=4")
    ev.add_argument("--quiet", action="store_true", help="no progress bar")
    ev.add_argument("--allow-partial", action="store_true",
                    help=f"exit 0 even when episodes are unscored (else exit {EXIT_PARTIAL})")
    ev.add_argument("--shard", type=_shard, default=None, metavar="I/N",
                    help="play only shard I of N (0 <= I < N: every N-th episode from the I-th on), written "
                         "to OUTPUT/shard-I-of-N; join the shards with `agents merge`")
    ev.set_defaults(func=_cmd_eval)
    mg = sub.add_parser("merge", help="join the folders of a run's shards into the results of one run",
                        description="Join run folders of one config (the shards of `agents eval --shard`) into "
                                    "one run: the episodes' traces in one folder, results.json and results.md "
                                    "over the config's whole episode list, as an unsharded run writes them.")
    mg.add_argument("folders", nargs="+", metavar="DIR", help="run folders (e.g. runs/eval/x/shard-*-of-4)")
    mg.add_argument("-o", "--output", required=True, help="the merged run's folder (e.g. runs/eval/x)")
    mg.add_argument("--allow-partial", action="store_true",
                    help=f"exit 0 even when episodes are unscored or missing (else exit {EXIT_PARTIAL})")
    mg.set_defaults(func=_cmd_merge)
    sv = sub.add_parser("serve", help="serve a local hf model over an OpenAI-compatible API")
    sv.add_argument("--model", required=True, help="a local model folder")
    sv.add_argument("--adapter", default=None, help="a LoRA adapter folder to apply")
    sv.add_argument("--host", default="127.0.0.1", help="address to listen on")
    sv.add_argument("--port", type=non_negative_int, default=8000, help="port (0: any free one)")
    sv.add_argument("--batch-size", type=positive_int, default=16, help="requests generated together")
    sv.add_argument("--name", default=None, help="the model name clients ask for")
    sv.set_defaults(func=_cmd_serve)
    tm = sub.add_parser("tiny-model", help="train a tokenizer on world text and save a tiny Llama model")
    tm.add_argument("--out", default="runs/tiny-model", help="output folder")
    tm.add_argument("--episodes", type=positive_int, default=32, help="episodes of text for the tokenizer")
    tm.add_argument("--rounds", type=positive_int, default=30, help="decision rounds per episode")
    tm.add_argument("--vocab", type=positive_int, default=2048, help="tokenizer vocabulary size")
    tm.add_argument("--hidden", type=positive_int, default=128, help="hidden size")
    tm.add_argument("--layers", type=positive_int, default=4, help="transformer layers")
    tm.add_argument("--seed", type=int, default=0, help="weights seed")
    tm.set_defaults(func=_cmd_tiny)
    add_common_flags(p)
    return p


def main(argv: list[str] | None = None) -> int:
    return run_parsed(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
