"""LLM decision throughput: an 8B-shaped Llama of random weights (no download) on a GPU, a tiny shape on the CPU.

    python benchmarks/llm_throughput.py                    # 8b on CUDA, tiny elsewhere
    python benchmarks/llm_throughput.py --shape tiny --model-dir /tmp/m --vllm-url http://127.0.0.1:8000/v1 \
        --vllm-model m     # with `python -m vllm.entrypoints.openai.api_server --model /tmp/m --served-model-name m`

A decision is one request the harness sends: a real prompt of the world (the `full` style, ReAct's
template) and `--max-tokens` new tokens. For each batch size it measures decisions/s and generated tokens/s
of the `hf` backend (and of vLLM: in process when `vllm` imports, or a server at `--vllm-url` that serves
the model folder this script writes), then projects the time of 1000 episodes from the best rate and the
decisions an episode takes (`--decisions-per-episode`, else measured: the heuristic team's decisions per
episode on the tdw24-test split). Random weights never end a turn early, so every answer is exactly
`--max-tokens` long: an upper bound on the answer length of a real model with the same settings.

Goal (issue 15): 1000 episodes of an 8B-shaped model on one H100 in under 20 minutes. Prints a table and
writes JSON under benchmarks/results/.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time

SHAPES = {
    # Llama-3-8B: 32 layers, hidden 4096, 32 heads / 8 KV heads, MLP 14336, vocabulary 128256.
    "8b": {"hidden_size": 4096, "intermediate_size": 14336, "num_hidden_layers": 32, "num_attention_heads": 32,
           "num_key_value_heads": 8, "vocab_size": 128256, "max_position_embeddings": 8192},
    # Small enough for a test on 2 CPU cores (head size 32, which vLLM's CPU attention also supports).
    "tiny": {"hidden_size": 128, "intermediate_size": 256, "num_hidden_layers": 2, "num_attention_heads": 4,
             "num_key_value_heads": 4, "vocab_size": 2048, "max_position_embeddings": 4096},
}


def build_model(folder: str, shape: str, device: str) -> str:
    """A Llama of `shape` with random weights and the project's world-text tokenizer, saved to `folder`."""
    import torch
    from transformers import LlamaConfig, LlamaForCausalLM

    from agents.tiny_model import build_tokenizer, world_corpus

    tokenizer = build_tokenizer(world_corpus(8, 12), vocab_size=2048)
    dims = dict(SHAPES[shape])
    dims["vocab_size"] = max(dims["vocab_size"], len(tokenizer))
    config = LlamaConfig(**dims, pad_token_id=tokenizer.pad_token_id, eos_token_id=tokenizer.eos_token_id,
                         bos_token_id=None, tie_word_embeddings=False)
    dtype = torch.bfloat16 if device == "cuda" else torch.float32
    torch.manual_seed(0)
    previous = torch.get_default_dtype()
    torch.set_default_dtype(dtype)
    try:
        with torch.device(device):
            model = LlamaForCausalLM(config)
    finally:
        torch.set_default_dtype(previous)
    model.generation_config.eos_token_id = [tokenizer.eos_token_id]
    model.generation_config.pad_token_id = tokenizer.pad_token_id
    model.save_pretrained(folder)
    tokenizer.save_pretrained(folder)
    del model
    return folder


def world_requests(n: int, max_tokens: int, style: str = "full"):
    """`n` decision requests of the ReAct planner on real observations of test episodes."""
    import jax

    from agents.llm.base import Sampling
    from agents.planners import Decision, make_planner
    from jaxworld import dynamics, episodes
    from jaxworld import types as T
    from jaxworld.text.round import render_round

    params = T.Params()
    ids = episodes.split_ids("tdw24-test")
    state = jax.jit(jax.vmap(lambda s: dynamics.reset(s, params)))(episodes.specs(ids))
    _, prompts = render_round(state, params, style=style)
    planner = make_planner("react", sampling=Sampling(temperature=0.0, max_tokens=max_tokens))
    return [planner.action_request(Decision(ids[p.episode], p.agent, 0, p.text, i))
            for i, p in ((i, prompts[i % len(prompts)]) for i in range(n))]


def measure(backend, requests, batch: int, repeats: int) -> dict:
    """Best of `repeats` calls of one batch (after one warm-up call)."""
    reqs = requests[:batch]
    backend.generate(reqs)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = backend.generate(reqs)
        best = min(best, time.perf_counter() - t0)
    generated = sum(r.completion_tokens for r in out)
    prompt = sum(r.prompt_tokens for r in out)
    return {"batch": batch, "seconds": best, "decisions_per_s": batch / best, "tokens_per_s": generated / best,
            "prompt_tokens": prompt / batch, "new_tokens": generated / batch}


class InProcessVLLM:
    """vLLM's offline engine as a backend (when `vllm` imports in this Python)."""

    def __init__(self, folder: str, max_len: int):
        from vllm import LLM

        self.llm = LLM(model=folder, max_model_len=max_len, enforce_eager=False)
        self.name = "vllm"

    def generate(self, requests):
        from vllm import SamplingParams

        from agents.llm.base import Response

        params = SamplingParams(temperature=0.0, max_tokens=requests[0].sampling.max_tokens, ignore_eos=True)
        outs = self.llm.chat([r.message_dicts() for r in requests], params, use_tqdm=False)
        return [Response(o.outputs[0].text, len(o.prompt_token_ids), len(o.outputs[0].token_ids)) for o in outs]


def decisions_per_episode(episodes_n: int = 24) -> float:
    """Mean decisions of a heuristic team per episode of the tdw24-test split (the JAX rollout)."""
    from jaxworld import episodes, rollout

    m = rollout.run(episodes.split_ids("tdw24-test")[:episodes_n], ("heuristic",))
    return float(m["decisions"].mean())


def run(args) -> dict:
    import torch

    from agents.llm.hf import HFBackend

    device = "cuda" if torch.cuda.is_available() else "cpu"
    shape = args.shape if args.shape != "auto" else ("8b" if device == "cuda" else "tiny")
    batches = [int(b) for b in args.batches.split(",")] if args.batches else \
        ([1, 2, 4, 8, 16, 32, 64, 128, 256] if device == "cuda" else [1, 8, 32])
    requests = world_requests(max(batches), args.max_tokens)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.model_dir or os.path.join(tmp, "model")
        if not os.path.exists(os.path.join(folder, "config.json")):  # a kept folder is reused (a server serves it)
            build_model(folder, shape, device)
        hf = HFBackend(folder, batch_size=max(batches), device=device,
                       dtype="bfloat16" if device == "cuda" else "float32")
        for b in batches:
            r = measure(hf, requests, b, args.repeats)
            rows.append({"backend": "hf", **r})
            print(f"hf batch {b}: {r['decisions_per_s']:.2f} decisions/s", file=sys.stderr)
        del hf
        if device == "cuda":
            torch.cuda.empty_cache()
        vllm_backend = None
        if args.vllm_url:
            from agents.llm.openai_backend import OpenAIBackend

            vllm_backend = OpenAIBackend(args.vllm_model or folder, args.vllm_url, concurrency=max(batches),
                                         timeout=600)
        elif args.vllm != "off":
            try:
                vllm_backend = InProcessVLLM(folder, 8192 if shape == "8b" else 2048)
            except ImportError:
                if args.vllm == "on":
                    raise
        if vllm_backend is not None:
            for b in batches:
                rows.append({"backend": "vllm", **measure(vllm_backend, requests, b, args.repeats)})
    per_episode = args.decisions_per_episode or decisions_per_episode()
    best = max(rows, key=lambda r: r["decisions_per_s"])
    projected = 1000 * per_episode / best["decisions_per_s"]
    name = torch.cuda.get_device_name(0) if device == "cuda" else f"{platform.processor() or platform.machine()} CPU"
    return {"date": time.strftime("%Y-%m-%d"), "device": name, "cpus": os.cpu_count(), "shape": shape,
            "dims": SHAPES[shape], "max_tokens": args.max_tokens, "decisions_per_episode": per_episode,
            "rows": rows, "best": {"backend": best["backend"], "batch": best["batch"]},
            "projected_1000_episodes_s": projected, "goal_s": 1200 if shape == "8b" else None}


def table(result: dict) -> str:
    lines = [f"{result['shape']} Llama, random weights, on {result['device']}; {result['max_tokens']} new tokens "
             f"per decision", "", "| backend | batch | prompt tokens | decisions/s | new tokens/s |",
             "|---|---|---|---|---|"]
    for r in result["rows"]:
        lines.append(f"| {r['backend']} | {r['batch']} | {r['prompt_tokens']:.0f} | {r['decisions_per_s']:,.2f} | "
                     f"{r['tokens_per_s']:,.0f} |")
    minutes = result["projected_1000_episodes_s"] / 60
    lines += ["", f"1000 episodes x {result['decisions_per_episode']:.0f} decisions at the best rate "
                  f"({result['best']['backend']}, batch {result['best']['batch']}): {minutes:,.1f} minutes"
                  + (" (goal: under 20)" if result["goal_s"] else "")]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shape", choices=("auto", "8b", "tiny"), default="auto")
    ap.add_argument("--batches", default=None, help="comma-separated batch sizes (GPU: 1..256; CPU: 1,8,32)")
    ap.add_argument("--max-tokens", type=int, default=32, help="new tokens per decision")
    ap.add_argument("--repeats", type=int, default=2, help="timed calls per batch (best is kept)")
    ap.add_argument("--vllm", choices=("auto", "on", "off"), default="auto", help="in-process vLLM when it imports")
    ap.add_argument("--model-dir", default=None, help="write (or reuse) the random model here, not in a temp dir")
    ap.add_argument("--vllm-url", default=None, help="a vLLM server serving the model folder instead")
    ap.add_argument("--vllm-model", default=None, help="the model name that server serves")
    ap.add_argument("--decisions-per-episode", type=float, default=None,
                    help="else measured: a heuristic team's decisions per tdw24-test episode")
    ap.add_argument("--json", default=None, help="default: benchmarks/results/llm_throughput-<shape>.json")
    args = ap.parse_args(argv)
    result = run(args)
    print(table(result))
    from jaxworld.files import write_json_atomic

    path = args.json or os.path.join(os.path.dirname(os.path.abspath(__file__)), "results",
                                     f"llm_throughput-{result['shape']}.json")
    write_json_atomic(path, result)
    print(f"wrote {path}")
    return result


if __name__ == "__main__":
    main()
