"""Local transformers models: batched generation with left padding, per-request seeds, allowed answers.

- Requests are sorted by prompt length and cut into batches of `batch_size`, left padded.
- Greedy (temperature 0) or sampled (temperature / top_p) decoding in one loop with a KV cache; each
  sampled row draws from its own `torch.Generator` seeded by the request, so an answer does not depend on
  which other requests share its batch.
- `allowed` answers are scored by log-likelihood (sum over the answer's tokens) and the best is returned:
  no parse failure is possible.
- An optional peft LoRA adapter is loaded on top of the base model.
"""

from __future__ import annotations

import os
from typing import Sequence

import torch

from agents.llm.base import BackendError, Request, Response


class HFBackend:
    def __init__(self, model: str, adapter: str | None = None, batch_size: int = 32, device: str = "cpu",
                 dtype: str = "float32", max_prompt_tokens: int = 4096):
        from transformers import AutoModelForCausalLM, AutoTokenizer

        offline = os.environ.get("HF_HUB_OFFLINE") == "1" or os.path.isdir(model)
        try:
            self.tokenizer = AutoTokenizer.from_pretrained(model, local_files_only=offline)
            self.model = AutoModelForCausalLM.from_pretrained(
                model, local_files_only=offline, dtype=getattr(torch, dtype)
            )
        except OSError as e:
            raise BackendError(f"cannot load model {model!r}: {e}") from e
        if adapter:
            from peft import PeftModel

            self.model = PeftModel.from_pretrained(self.model, adapter)
        self.model.to(device).eval()
        self.device, self.batch_size, self.max_prompt_tokens = device, batch_size, max_prompt_tokens
        self.name = f"hf:{os.path.basename(os.path.normpath(model))}" + (f"+{os.path.basename(adapter)}" if adapter else "")
        if self.tokenizer.pad_token_id is None:
            self.tokenizer.pad_token = self.tokenizer.eos_token
        eos = self.model.generation_config.eos_token_id
        eos = eos if isinstance(eos, list) else [eos]
        self.stop_ids = {i for i in eos + [self.tokenizer.eos_token_id] if i is not None}

    # -- prompts
    def prompt_text(self, r: Request) -> str:
        if r.prompt is not None:
            return r.prompt
        return self.tokenizer.apply_chat_template(r.message_dicts(), add_generation_prompt=True, tokenize=False)

    def _encode(self, text: str) -> list[int]:
        ids = self.tokenizer(text, add_special_tokens=False)["input_ids"]
        return ids[-self.max_prompt_tokens:]

    # -- public
    def generate(self, requests: Sequence[Request]) -> list[Response]:
        out: list[Response | None] = [None] * len(requests)
        free = [i for i, r in enumerate(requests) if r.allowed is None]
        scored = [i for i, r in enumerate(requests) if r.allowed is not None]
        prompts = {i: self._encode(self.prompt_text(requests[i])) for i in range(len(requests))}
        for i in scored:
            out[i] = self._choose(prompts[i], requests[i].allowed)
        # Length-sorted batches waste less padding.
        free.sort(key=lambda i: len(prompts[i]))
        for lo in range(0, len(free), self.batch_size):
            chunk = free[lo: lo + self.batch_size]
            for i, resp in zip(chunk, self._generate([prompts[i] for i in chunk], [requests[i] for i in chunk])):
                out[i] = resp
        return out

    # -- decoding
    def _generate(self, prompts: list[list[int]], requests: list[Request]) -> list[Response]:
        if all(r.sampling.greedy for r in requests):
            return self._generate_greedy(prompts, requests)
        return self._generate_sampled(prompts, requests)

    def _padded(self, prompts: list[list[int]]):
        width = max(len(p) for p in prompts)
        ids = torch.full((len(prompts), width), self.tokenizer.pad_token_id, dtype=torch.long)
        mask = torch.zeros((len(prompts), width), dtype=torch.long)
        for row, p in enumerate(prompts):
            ids[row, width - len(p):] = torch.tensor(p)
            mask[row, width - len(p):] = 1
        return ids.to(self.device), mask.to(self.device)

    def _finish(self, tokens: list[int], request: Request, prompt_len: int) -> Response:
        """Cut at the first stop token and stop string."""
        reason = "length"
        for k, tok in enumerate(tokens):
            if tok in self.stop_ids:
                tokens, reason = tokens[:k], "stop"
                break
        tokens = tokens[: request.sampling.max_tokens]
        text = self.tokenizer.decode(tokens, skip_special_tokens=True)
        for s in request.sampling.stop:
            at = text.find(s)
            if at >= 0:
                text, reason = text[:at], "stop"
        return Response(text, prompt_len, len(tokens), reason)

    @torch.no_grad()
    def _generate_greedy(self, prompts: list[list[int]], requests: list[Request]) -> list[Response]:
        """Greedy rows through `generate` (its batched decoding is the fast path)."""
        ids, mask = self._padded(prompts)
        out = self.model.generate(
            input_ids=ids, attention_mask=mask, do_sample=False, max_new_tokens=max(r.sampling.max_tokens for r in requests),
            eos_token_id=sorted(self.stop_ids), pad_token_id=self.tokenizer.pad_token_id,
        )
        new = out[:, ids.shape[1]:].tolist()
        return [self._finish(toks, r, len(p)) for toks, r, p in zip(new, requests, prompts)]

    @torch.no_grad()
    def _generate_sampled(self, prompts: list[list[int]], requests: list[Request]) -> list[Response]:
        """Our own decoding loop: each row samples from its own generator, seeded by its request."""
        n, pad = len(prompts), self.tokenizer.pad_token_id
        ids, mask = self._padded(prompts)
        gens = [torch.Generator(device="cpu").manual_seed(int(r.seed) if r.seed is not None else 0) for r in requests]
        produced: list[list[int]] = [[] for _ in range(n)]
        finished = [False] * n
        past, step_ids = None, ids
        position = (mask.cumsum(-1) - 1).clamp(min=0)
        for _ in range(max(r.sampling.max_tokens for r in requests)):
            outputs = self.model(input_ids=step_ids, attention_mask=mask, position_ids=position,
                                 cache=past, use_cache=True, logits_to_keep=1)
            past = outputs.cache
            logits = outputs.logits[:, -1, :].float().cpu()
            greedy = torch.argmax(logits, -1).tolist()  # one call for all greedy rows
            next_tokens = []
            for row, r in enumerate(requests):
                if finished[row]:
                    next_tokens.append(pad)
                    continue
                s = r.sampling
                tok = greedy[row] if s.greedy else self._pick(logits[row], s.temperature, s.top_p, gens[row])
                produced[row].append(tok)
                finished[row] = tok in self.stop_ids or len(produced[row]) >= s.max_tokens
                next_tokens.append(tok)
            if all(finished):
                break
            step_ids = torch.tensor(next_tokens, dtype=torch.long, device=self.device)[:, None]
            mask = torch.cat([mask, torch.ones((n, 1), dtype=torch.long, device=self.device)], 1)
            position = position[:, -1:] + 1
        return [self._finish(toks, r, len(p)) for toks, r, p in zip(produced, requests, prompts)]

    @staticmethod
    def _pick(logits: torch.Tensor, temperature: float, top_p: float, gen: torch.Generator) -> int:
        if temperature == 0.0:
            return int(torch.argmax(logits))
        probs = torch.softmax(logits / temperature, -1)
        if top_p < 1.0:
            sorted_p, order = torch.sort(probs, descending=True)
            keep = sorted_p.cumsum(-1) - sorted_p < top_p
            probs = torch.zeros_like(probs).scatter(0, order[keep], sorted_p[keep])
            probs = probs / probs.sum()
        return int(torch.multinomial(probs, 1, generator=gen))

    @torch.no_grad()
    def _choose(self, prompt: list[int], allowed: Sequence[str]) -> Response:
        """The allowed answer with the highest log-likelihood after the prompt (ties: the first)."""
        if not allowed:
            raise BackendError("a request with allowed answers needs at least one")
        scores = []
        for lo in range(0, len(allowed), self.batch_size):
            chunk = allowed[lo: lo + self.batch_size]
            answers = [self.tokenizer(a, add_special_tokens=False)["input_ids"] or [self.tokenizer.eos_token_id]
                       for a in chunk]
            seqs = [prompt + a for a in answers]
            width = max(len(s) for s in seqs)
            ids = torch.full((len(seqs), width), self.tokenizer.pad_token_id, dtype=torch.long)
            mask = torch.zeros_like(ids)
            for row, s in enumerate(seqs):  # right padding: positions of the prompt stay aligned
                ids[row, : len(s)] = torch.tensor(s)
                mask[row, : len(s)] = 1
            logp = torch.log_softmax(self.model(input_ids=ids, attention_mask=mask).logits.float(), -1)
            for row, a in enumerate(answers):
                start = len(prompt)
                positions = torch.arange(start - 1, start - 1 + len(a))
                scores.append(float(logp[row, positions, torch.tensor(a)].sum()))
        best = max(range(len(scores)), key=lambda i: (scores[i], -i))
        return Response(allowed[best], len(prompt), len(self.tokenizer(allowed[best], add_special_tokens=False)["input_ids"]),
                        "choice")
