"""Local transformers models: batched generation with left padding, per-request seeds, allowed answers.

- Requests are sorted by prompt length and cut into batches of `batch_size`, left padded.
- Greedy (temperature 0) or sampled (temperature / top_p) decoding in one loop with a KV cache; each
  sampled row draws from its own `torch.Generator` seeded by the request, so an answer does not depend on
  which other requests share its batch.
- `allowed` answers are scored by log-likelihood (sum over the answer's tokens) and the best is returned:
  no parse failure is possible. The prompt runs once; the prefix tree of its answers' tokens is then fed
  once after it, with a mask that keeps each answer to its own tokens. `allowed_decoding: greedy` instead
  decodes greedily through the prefix tree of the allowed answers (what vLLM's `choice` does): one short
  batched decode, stopping as soon as one answer is left, and no bias towards short answers from an
  uncertain model. `allowed_decoding: sample`
  walks the same tree but draws each step from the request's temperature / top_p, restricted to the tokens
  that continue an allowed answer (greedy at temperature 0): the model's own distribution over the menu,
  which is what a policy cloned from a mixture of behaviours reproduces (greedy keeps only its mode).
- Rows of a batch that share a long prompt prefix (a law planner's system prompt and laws) run it once
  and share its KV cache (`share_prefix`, on by default); the answers are those of the whole prompts.
- Our decoding loops keep a static KV cache sized for the batch (`kv_cache: static`, the default): a
  dynamic one (`kv_cache: dynamic`) is copied whole at every token.
- An optional peft LoRA adapter is loaded on top of the base model.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
import re
from typing import Sequence

import torch

from agents.llm.base import BackendError, Request, Response


# Below this many shared tokens a batch is run whole: the extra pass over the prefix saves too little.
MIN_SHARED_PREFIX = 16
# Scoring runs a group of prompts with all their answers at once: at most this many (query, key) pairs of
# attention per head, so that its masks and weights stay within a few hundred MB.
SCORE_ATTENTION_CELLS = 1 << 25
# How allowed answers are decoded (see the module's docstring).
ALLOWED_DECODINGS = ("score", "greedy", "sample")
# Answers whose tokens are kept (a menu's options and fixed messages); the memo is emptied when full.
ANSWER_MEMO = 4096


def _shared_prefix(prompts: list[list[int]]) -> int:
    """The length of the token prefix all prompts share, leaving every prompt at least one token of its
    own (the first logits come from the rows' own tokens)."""
    n = min(len(p) for p in prompts) - 1
    first = prompts[0]
    for p in prompts[1:]:
        k = 0
        while k < n and p[k] == first[k]:
            k += 1
        n = k
    return max(n, 0)


def _generator(seed: int | None) -> torch.Generator:
    """A request's own random stream: its seed when it has one, else a fresh one (unseeded sampled calls
    differ from call to call, as a served model's do)."""
    gen = torch.Generator(device="cpu")
    if seed is None:
        gen.seed()
    else:
        gen.manual_seed(int(seed))
    return gen


@functools.lru_cache(maxsize=1)
def _static_cache_class():
    """transformers' StaticCache when its layers fill themselves in order (`cumulative_length`, as in
    transformers 5.2x), which a shared prefix's cache is copied into; None otherwise (a dynamic cache).
    Only models whose layers all get plain static layers use it (`HFBackend._usable_static_cache`)."""
    try:
        from transformers.cache_utils import StaticCache, StaticLayer
    except ImportError:
        return None
    return StaticCache if hasattr(StaticLayer(max_cache_len=1), "cumulative_length") else None


def _copyable(cache) -> bool:
    """Whether answers can be fed after this dynamic cache and see the whole prompt: plain layers, which keep
    every position (a sliding window's would drop the prompt's start)."""
    from transformers.cache_utils import DynamicLayer

    return cache is not None and all(type(layer) is DynamicLayer for layer in cache.layers)


def _takes_float_masks(model) -> bool:
    """Whether the model's attention adds a 4-D float mask as given (eager and SDPA attention, the CPU's);
    flash-attention kernels take padding masks only, so the answers' tree cannot be fed to them."""
    return getattr(model.config, "_attn_implementation", None) in ("eager", "sdpa")


class _AnswerTree:
    """The prefix tree of one prompt's answers, as `HFBackend._score_after` feeds it: the nodes that have
    children, each once (`tokens`, parents before children), with its parent's index among them (-1 for an
    answer's first token) and its depth; and for each answer, the nodes that predict its second token on
    (`paths`)."""

    def __init__(self, answers: list[list[int]]):
        self.tokens: list[int] = []
        self.parents: list[int] = []
        self.depths: list[int] = []
        self.paths: list[list[int]] = []
        index: dict[tuple[int, int], int] = {}  # (parent node, token) -> node
        for toks in answers:
            node, path = -1, []
            for k, tok in enumerate(toks[:-1]):
                key = (node, tok)
                if key not in index:
                    index[key] = len(self.tokens)
                    self.tokens.append(tok), self.parents.append(node), self.depths.append(k)
                node = index[key]
                path.append(node)
            self.paths.append(path)


class _Decoding:
    """One batch's decoding loop: the KV cache, the tokens of the next forward, the attention mask and the
    positions. A static cache is allocated once with room for the prompts and `room` new tokens, and the
    mask covers all of it (unfilled slots masked out): a dynamic cache is copied whole at every token, and at
    a law planner's batch size that copy outweighed the step's arithmetic (BENCHMARKS.md)."""

    def __init__(self, model, cache, ids: torch.Tensor, mask: torch.Tensor, position: torch.Tensor, filled: int | None):
        self.model, self.cache, self.ids, self.mask, self.position = model, cache, ids, mask, position
        self.filled = filled  # slots in use, the pending tokens' included (static cache); None: a growing mask

    def logits(self) -> torch.Tensor:
        """The next-token logits of every row (float32, on the CPU) after the pending tokens."""
        out = self.model(input_ids=self.ids, attention_mask=self.mask, position_ids=self.position, cache=self.cache,
                         use_cache=True, logits_to_keep=1)
        self.cache = out.cache
        return out.logits[:, -1, :].float().cpu()

    def feed(self, tokens: list[int]) -> None:
        """One new token per row, for the next forward."""
        n = len(tokens)
        self.ids = torch.tensor(tokens, dtype=torch.long, device=self.mask.device)[:, None]
        self.position = self.position[:, -1:] + 1
        if self.filled is None:
            self.mask = torch.cat([self.mask, torch.ones((n, 1), dtype=torch.long, device=self.mask.device)], 1)
            return
        if self.filled >= self.mask.shape[1]:
            raise BackendError(f"decoding ran past the {self.mask.shape[1]} slots its static cache was given")
        self.mask[:, self.filled] = 1
        self.filled += 1


_HUB_ID = re.compile(r"^[A-Za-z0-9][\w.-]*/[\w.-]+$")


def check_model_path(model: str, what: str = "model") -> str:
    """A model (or adapter) folder that exists, or a hub id ("org/name") when there is no such folder;
    ValueError naming the path otherwise, instead of a hub connection error about a folder that is missing."""
    if os.path.isdir(model):
        return model
    if os.path.exists(model):
        raise ValueError(f"{what} {model!r} is a file: give the folder that save_pretrained wrote")
    if what == "adapter" or model.startswith((".", "/", "~")) or not _HUB_ID.match(model):
        raise ValueError(f"{what} path {model!r} does not exist (no such folder)")
    if os.environ.get("HF_HUB_OFFLINE") == "1":
        raise ValueError(f"{what} {model!r}: no such folder here, and HF_HUB_OFFLINE=1 rules out the hub")
    return model


def _model_fingerprint(folder: str) -> tuple:
    """What makes two local model folders the same model: the config (less its name) and the weights."""
    with open(os.path.join(folder, "config.json"), encoding="utf-8") as f:
        config = {k: v for k, v in json.load(f).items() if k not in ("_name_or_path", "transformers_version")}
    files = sorted(n for n in os.listdir(folder) if n.endswith((".safetensors", ".bin")))
    sizes = [os.path.getsize(os.path.join(folder, n)) for n in files]
    if sum(sizes) > 256 << 20:  # large models: names and sizes
        return json.dumps(config, sort_keys=True), tuple(zip(files, sizes))
    digest = hashlib.sha256()
    for n in files:
        with open(os.path.join(folder, n), "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                digest.update(chunk)
    return json.dumps(config, sort_keys=True), digest.hexdigest()


def same_model(a: str, b: str) -> bool:
    """Whether two model names or folders name one model: the same folder, two copies of it, or (for
    what is not a local folder here) the same last path part, e.g. Qwen/Qwen3-14B and /models/Qwen3-14B."""
    if os.path.isdir(a) and os.path.isdir(b):
        if os.path.realpath(a) == os.path.realpath(b):
            return True
        try:
            return _model_fingerprint(a) == _model_fingerprint(b)
        except OSError:
            return False
    name = lambda p: os.path.basename(os.path.normpath(p)).lower()  # noqa: E731
    return name(a) == name(b)


def check_adapter_base(adapter: str, model: str) -> None:
    """Refuse a peft adapter trained for another base model, naming both."""
    check_model_path(adapter, "adapter")
    path = os.path.join(adapter, "adapter_config.json")
    if not os.path.exists(path):
        raise ValueError(f"adapter {adapter!r} has no adapter_config.json: not a peft adapter folder")
    with open(path, encoding="utf-8") as f:
        recorded = json.load(f).get("base_model_name_or_path")
    if recorded and not same_model(recorded, model):
        raise ValueError(f"adapter {adapter!r} was trained for base model {recorded!r}, not for {model!r}")


class HFBackend:
    def __init__(self, model: str, adapter: str | None = None, batch_size: int = 32, device: str = "cpu",
                 dtype: str = "float32", max_prompt_tokens: int = 4096, allowed_decoding: str = "score",
                 share_prefix: bool = True, kv_cache: str = "static"):
        if allowed_decoding not in ALLOWED_DECODINGS:
            raise ValueError(f"hf allowed_decoding must be one of {', '.join(ALLOWED_DECODINGS)}, "
                             f"got {allowed_decoding!r}")
        if kv_cache not in ("static", "dynamic"):
            raise ValueError(f"hf kv_cache must be static or dynamic, got {kv_cache!r}")
        self.allowed_decoding = allowed_decoding
        self.share_prefix = bool(share_prefix)  # run a batch's shared prompt prefix once (see _start)
        from transformers import AutoModelForCausalLM, AutoTokenizer

        check_model_path(model)
        if adapter:
            check_adapter_base(adapter, model)
        offline = os.environ.get("HF_HUB_OFFLINE") == "1" or os.path.isdir(model)
        try:
            self.tokenizer = AutoTokenizer.from_pretrained(model, local_files_only=offline)
            self.model = AutoModelForCausalLM.from_pretrained(
                model, local_files_only=offline, dtype=getattr(torch, dtype)
            )
        except OSError as e:
            if not os.path.isdir(model):  # a hub id: say that no folder of that name is here either
                raise ValueError(f"model {model!r}: no such folder here, and the hub has no such model or "
                                 f"cannot be reached ({str(e).splitlines()[0]})") from e
            raise BackendError(f"cannot load model {model!r}: {e}") from e
        if adapter:
            from peft import PeftModel

            self.model = PeftModel.from_pretrained(self.model, adapter)
        self.model.to(device).eval()
        self.device, self.batch_size, self.max_prompt_tokens = device, batch_size, max_prompt_tokens
        self.name = f"hf:{os.path.basename(os.path.normpath(model))}" + (f"+{os.path.basename(adapter)}" if adapter else "")
        if self.tokenizer.pad_token_id is None:
            self.tokenizer.pad_token = self.tokenizer.eos_token
        self._static_cache = self._usable_static_cache() if kv_cache == "static" else None
        eos = self.model.generation_config.eos_token_id
        eos = eos if isinstance(eos, list) else [eos]
        self.stop_ids = {i for i in eos + [self.tokenizer.eos_token_id] if i is not None}
        self._answer_memo: dict[tuple[str, str], list[int]] = {}

    def _usable_static_cache(self):
        """StaticCache when this transformers and this model both suit it, else None (the dynamic cache):
        sliding-window layers (Mistral, Gemma) keep their own rolling slots, which the shared prefix's
        copy and the slot-per-token mask of `_Decoding` do not fit."""
        static = _static_cache_class()
        if static is None:
            return None
        from transformers.cache_utils import StaticLayer

        layers = static(config=self.model.config, max_cache_len=1).layers
        return static if all(type(layer) is StaticLayer for layer in layers) else None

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
        prompts = {i: self._encode(self.prompt_text(r)) for i, r in enumerate(requests)}
        think = [i for i, r in enumerate(requests) if r.answer_after is not None]
        one_pass = self.allowed_decoding != "score"  # thought and answer in one decoding loop
        free = [i for i, r in enumerate(requests) if r.allowed is None or (r.answer_after is not None and not one_pass)]
        # Two passes (scored answers): free text up to the marker, then the answer is scored after it.
        two_pass = {i: dataclasses.replace(requests[i], sampling=dataclasses.replace(
                        requests[i].sampling, stop=tuple(requests[i].sampling.stop) + (requests[i].answer_after,)))
                    for i in free if requests[i].answer_after is not None}
        for chunk in self._chunks(free, prompts):
            for i, resp in zip(chunk, self._generate([prompts[i] for i in chunk], [two_pass.get(i, requests[i]) for i in chunk])):
                out[i] = resp
        if one_pass:
            for chunk in self._chunks(think, prompts):
                for i, resp in zip(chunk, self._think_then_choose([prompts[i] for i in chunk], [requests[i] for i in chunk])):
                    out[i] = resp
        scored = [i for i, r in enumerate(requests) if r.allowed is not None and not (one_pass and i in think)]
        contexts = {}  # (text before the answer, space before it, prompt tokens it follows)
        for i in scored:
            if i in two_pass:
                # The answer follows the marker after a space, as written in training data ("Action: B").
                lead = self._lead(out[i].text, requests[i].answer_after)
                contexts[i] = (lead, " ", self._encode(self.prompt_text(requests[i]) + lead))
            else:
                contexts[i] = ("", "", prompts[i])
        if self.allowed_decoding == "score":
            chosen = self._choose([contexts[i][2] for i in scored], [requests[i].allowed for i in scored],
                                  [contexts[i][1] for i in scored])
        else:
            chosen = self._choose_in_tree([contexts[i][2] for i in scored], [requests[i] for i in scored],
                                          [contexts[i][1] for i in scored])
        for i, (choice, n_answer) in zip(scored, chosen):
            lead, space = contexts[i][0], contexts[i][1]
            thought_tokens = out[i].completion_tokens if i in two_pass else 0
            out[i] = Response(lead + space + choice, len(prompts[i]), thought_tokens + n_answer, "choice")
        return out

    def _chunks(self, rows: list[int], prompts: dict[int, list[int]]):
        """Length-sorted batches (they waste less padding)."""
        rows = sorted(rows, key=lambda i: len(prompts[i]))
        for lo in range(0, len(rows), self.batch_size):
            yield rows[lo: lo + self.batch_size]

    @staticmethod
    def _lead(thought: str, marker: str) -> str:
        return thought.rstrip() + ("\n" if thought.strip() else "") + marker

    @torch.no_grad()
    def _think_then_choose(self, prompts: list[list[int]], requests: list[Request]) -> list[Response]:
        """One decoding loop per batch, one KV cache: each row writes its thought (greedy or sampled with
        its own seeded generator) until it writes the marker (`answer_after`), ends, or runs out of tokens;
        then the marker is fed if it was not written; then the answer is decoded greedily through the
        prefix tree of the row's allowed answers. No second pass over the prompt."""
        n, pad = len(prompts), self.tokenizer.pad_token_id
        # Tokens a row may feed: its thought, the marker (forced after a thought cut short), the answer.
        room = max(r.sampling.max_tokens + len(self._encode("\n" + r.answer_after)) + 1
                   + max(len(t) for t in self._answer_tokens(r.allowed, " ") + self._answer_tokens(r.allowed, "")) + 1
                   for r in requests)
        decoding = self._start(prompts, room)
        gens = [_generator(r.seed) for r in requests]
        phase = ["think"] * n  # think -> force (feed the marker) -> choose -> done
        thought: list[list[int]] = [[] for _ in range(n)]
        forced: list[list[int]] = [[] for _ in range(n)]
        options: list[list[list[int]] | None] = [None] * n
        alive: list[list[int]] = [[] for _ in range(n)]
        depth = [0] * n
        while True:
            for row, r in enumerate(requests):  # rows whose answer is already decided need no forward
                if phase[row] == "choose" and options[row] is None:
                    written = self.tokenizer.decode(thought[row], skip_special_tokens=True)
                    space = "" if written.endswith((" ", "\n")) and r.answer_after in written else " "
                    options[row] = self._answer_tokens(r.allowed, space)
                    alive[row] = list(range(len(r.allowed)))
                if phase[row] == "choose" and len(alive[row]) == 1:
                    phase[row] = "done"
            if all(p == "done" for p in phase):
                break
            logits = decoding.logits()
            greedy = torch.argmax(logits, -1).tolist()
            feed = []
            for row, r in enumerate(requests):
                if phase[row] == "think":
                    s = r.sampling
                    tok = greedy[row] if s.greedy else self._pick(logits[row], s.temperature, s.top_p, gens[row])
                    if tok in self.stop_ids or len(thought[row]) >= s.max_tokens:
                        marker = self.tokenizer(self._lead(self.tokenizer.decode(thought[row], skip_special_tokens=True),
                                                           r.answer_after)[-len(r.answer_after) - 1:],
                                                add_special_tokens=False)["input_ids"]
                        forced[row], phase[row] = marker, "force"
                    else:
                        thought[row].append(tok)
                        if r.answer_after in self.tokenizer.decode(thought[row], skip_special_tokens=True):
                            phase[row] = "choose"
                        feed.append(tok)
                        continue
                if phase[row] == "force":
                    feed.append(forced[row].pop(0))
                    if not forced[row]:
                        phase[row] = "choose"
                    continue
                if phase[row] == "choose":
                    best, alive[row] = self._tree_step(options[row], alive[row], depth[row], logits[row],
                                                       self._answer_sampling(r), gens[row])
                    depth[row] += 1
                    feed.append(best)
                    continue
                feed.append(pad)
            decoding.feed(feed)
        out = []
        for row, r in enumerate(requests):
            text = self.tokenizer.decode(thought[row], skip_special_tokens=True)
            text = text[: text.find(r.answer_after)] if r.answer_after in text else text
            j = min(alive[row])
            out.append(Response(self._lead(text, r.answer_after) + " " + r.allowed[j], len(prompts[row]),
                                len(thought[row]) + len(options[row][j]), "choice"))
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

    @torch.no_grad()
    def _start(self, prompts: list[list[int]], room: int, dynamic: bool = False) -> _Decoding:
        """The decoding state to start a loop on a batch that will feed at most `room` tokens per row.
        When the rows share a long prefix (the system prompt and the laws of a law planner's batch), it is
        run once and its cache repeated for every row; each row's rest follows it, left padded, so the pads
        sit between the prefix and the rest, masked out, and positions continue the prefix. Without a
        shared prefix: the whole prompts left padded. The cache is static unless `kv_cache: dynamic`, or
        this transformers or this model does not suit one (`_usable_static_cache`), or `dynamic` asks for
        one (scoring appends its answers' tree to it, see `_choose`)."""
        n = len(prompts)
        shared = _shared_prefix(prompts) if self.share_prefix and n > 1 else 0
        if shared < MIN_SHARED_PREFIX:
            shared = 0
        ids, rest = self._padded([p[shared:] for p in prompts])
        width = shared + ids.shape[1]
        head = None
        if shared:
            head = self.model(input_ids=torch.tensor([prompts[0][:shared]], dtype=torch.long, device=self.device),
                              use_cache=True, logits_to_keep=1).cache
        if self._static_cache is None or dynamic:
            return self._dynamic(n, shared, head, ids, rest)
        cache = self._static_cache(config=self.model.config, max_cache_len=width + room)
        mask = torch.zeros((n, width + room), dtype=torch.long, device=self.device)
        mask[:, :shared] = 1
        mask[:, shared:width] = rest
        if head is not None:
            for layer, part in zip(cache.layers, head.layers):
                keys, values = part.keys.expand(n, -1, -1, -1), part.values.expand(n, -1, -1, -1)
                layer.lazy_initialization(keys, values)
                layer.keys[:, :, :shared] = keys
                layer.values[:, :, :shared] = values
                layer.cumulative_length.fill_(shared)
        return _Decoding(self.model, cache, ids, mask, shared + (rest.cumsum(-1) - 1).clamp(min=0), width)

    def _dynamic(self, n: int, shared: int, head, ids: torch.Tensor, rest: torch.Tensor) -> _Decoding:
        """`_start` with a dynamic cache: the shared prefix's cache (`head`, if any) repeated per row."""
        mask = torch.cat([torch.ones((n, shared), dtype=torch.long, device=self.device), rest], 1)
        if head is not None:
            head.batch_repeat_interleave(n)
        return _Decoding(self.model, head, ids, mask, shared + (rest.cumsum(-1) - 1).clamp(min=0), None)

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
        """Greedy rows through `generate` (its batched decoding is the fast path). On the CPU with a static
        KV cache: the default dynamic one is concatenated anew at every token, which at batch 64 took three
        quarters of a tiny model's generate (torch profiler; the same tokens on the benchmark's prompts).
        Not on accelerators, where generate would compile the model for a static cache, anew for each
        batch shape (measured on the CPU only)."""
        ids, mask = self._padded(prompts)
        cache = {"cache_implementation": "static", "disable_compile": True} if str(self.device).startswith("cpu") else {}
        out = self.model.generate(
            input_ids=ids, attention_mask=mask, do_sample=False, max_new_tokens=max(r.sampling.max_tokens for r in requests),
            eos_token_id=sorted(self.stop_ids), pad_token_id=self.tokenizer.pad_token_id, **cache,
        )
        new = out[:, ids.shape[1]:].tolist()
        return [self._finish(toks, r, len(p)) for toks, r, p in zip(new, requests, prompts)]

    @torch.no_grad()
    def _generate_sampled(self, prompts: list[list[int]], requests: list[Request]) -> list[Response]:
        """Our own decoding loop: each row samples from its own generator, seeded by its request."""
        n, pad = len(prompts), self.tokenizer.pad_token_id
        steps = max(r.sampling.max_tokens for r in requests)
        decoding = self._start(prompts, steps)
        gens = [_generator(r.seed) for r in requests]
        produced: list[list[int]] = [[] for _ in range(n)]
        finished = [False] * n
        for _ in range(steps):
            logits = decoding.logits()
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
            decoding.feed(next_tokens)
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

    def _answer_tokens(self, answers: Sequence[str], space: str) -> list[list[int]]:
        """Each answer's tokens after `space`, memoised: a batch's menus repeat the same few answers."""
        if not answers:
            raise BackendError("a request with allowed answers needs at least one")
        if len(self._answer_memo) > ANSWER_MEMO:
            self._answer_memo.clear()
        out = []
        for a in answers:
            ids = self._answer_memo.get((space, a))
            if ids is None:
                ids = self._answer_memo[(space, a)] = (self.tokenizer(space + a, add_special_tokens=False)["input_ids"]
                                                       or [self.tokenizer.eos_token_id])
            out.append(list(ids))
        return out

    def _answer_sampling(self, r: Request):
        """The sampling an allowed answer is drawn with: the request's under `allowed_decoding: sample`,
        else None (greedy)."""
        return r.sampling if self.allowed_decoding == "sample" and not r.sampling.greedy else None

    def _tree_step(self, options: list[list[int]], alive: list[int], depth: int, logits, sampling=None,
                   gen: torch.Generator | None = None) -> tuple[int, list[int]]:
        """One step through the prefix tree of the answers still `alive`: among the next tokens that
        continue one of them (an answer that ends here competes through the end token), the best (ties go
        to the earlier answer), or one drawn with `sampling` from `gen`; and the answers that agree with it."""
        eos = self.tokenizer.eos_token_id
        nxt: dict[int, list[int]] = {}
        for j in alive:
            nxt.setdefault(options[j][depth] if depth < len(options[j]) else eos, []).append(j)
        if sampling is None or len(nxt) == 1:
            best = max(nxt, key=lambda t: (float(logits[t]), -min(nxt[t])))
        else:
            tokens = sorted(nxt, key=lambda t: min(nxt[t]))  # in the answers' order, not the vocabulary's
            restricted = logits[torch.tensor(tokens, device=logits.device)].float()
            best = tokens[self._pick(restricted, sampling.temperature, sampling.top_p, gen)]
        return best, nxt[best]

    @torch.no_grad()
    def _choose_in_tree(self, prompts: list[list[int]], requests: list[Request],
                        spaces: list[str]) -> list[tuple[str, int]]:
        """Decoding restricted to the prefix tree of each request's allowed answers: greedy, or drawn step
        by step from the request's own seeded generator (`allowed_decoding: sample`)."""
        allowed = [r.allowed for r in requests]
        results: list[tuple[str, int] | None] = [None] * len(prompts)
        order = sorted(range(len(prompts)), key=lambda q: len(prompts[q]))
        for lo in range(0, len(order), self.batch_size):
            chunk = order[lo: lo + self.batch_size]
            samplings = [self._answer_sampling(requests[q]) for q in chunk]
            gens = [_generator(requests[q].seed) if s is not None else None for q, s in zip(chunk, samplings)]
            options = [self._answer_tokens(allowed[q], spaces[q]) for q in chunk]
            alive = [list(range(len(o))) for o in options]  # answers still consistent with what was decoded
            depth = 0
            decoding = self._start([prompts[q] for q in chunk], max(len(t) for o in options for t in o) + 1)
            # A request is decided when one answer is left, or when every answer left has ended: those are
            # the same answer given twice, and decoding on would feed end tokens until the cache overflowed.
            def open_(r: int) -> bool:
                return len(alive[r]) > 1 and any(depth < len(options[r][j]) for j in alive[r])

            while True:
                pending = [r for r in range(len(chunk)) if open_(r)]
                if not pending:
                    break
                logits = decoding.logits()
                next_tokens = []
                for r in range(len(chunk)):
                    if open_(r):
                        best, alive[r] = self._tree_step(options[r], alive[r], depth, logits[r], samplings[r], gens[r])
                        next_tokens.append(best)
                    else:
                        next_tokens.append(self.tokenizer.pad_token_id)
                depth += 1
                decoding.feed(next_tokens)
            for r, q in enumerate(chunk):
                j = min(alive[r])
                results[q] = (allowed[q][j], len(options[r][j]))
        return results

    @torch.no_grad()
    def _choose(self, prompts: list[list[int]], allowed: list[Sequence[str]],
                spaces: list[str]) -> list[tuple[str, int]]:
        """For each prompt, the allowed answer with the highest log-likelihood after it (ties: the first),
        with its token count. A group's prompts run once, into a dynamic KV cache (`_start`: the shared prefix
        once too); then the prefix tree of each prompt's answers runs in one sequence after it, each token
        seeing the prompt and its own answer's earlier tokens only (`_score_after`). The prompt is the longer
        part: a law planner choosing among ~43 thought-and-action answers after a ~620-token prompt ran it
        43 times whole."""
        out: list[tuple[str, int] | None] = [None] * len(prompts)
        order = sorted(range(len(prompts)), key=lambda q: len(prompts[q]))
        options = {q: self._answer_tokens(allowed[q], spaces[q]) for q in order}
        trees = {q: _AnswerTree(options[q]) for q in order}
        for group in self._score_groups(order, prompts, {q: len(t.tokens) for q, t in trees.items()}):
            group_options = [options[q] for q in group]
            decoding = self._start([prompts[q] for q in group], room=0, dynamic=True)
            first = torch.log_softmax(decoding.logits(), -1)  # each prompt's next token: an answer's first
            if _copyable(decoding.cache) and _takes_float_masks(self.model):
                scores = self._score_after(decoding, first, group_options, [trees[q] for q in group])
            else:
                scores = self._score_whole([prompts[q] for q in group], group_options)
            for r, q in enumerate(group):
                best = max(range(len(options[q])), key=lambda j: (scores[r][j], -j))
                out[q] = (allowed[q][best], len(options[q][best]))
        return out

    def _score_groups(self, order: list[int], prompts: list[list[int]], fed: dict[int, int]):
        """`order` (by prompt length) cut into groups of at most `batch_size` prompts whose attention over
        the prompts and the `fed` tokens of their answers (`_score_after`) stays within
        SCORE_ATTENTION_CELLS."""
        group: list[int] = []
        for q in order:
            new = max([fed[q]] + [fed[g] for g in group])
            cells = (len(group) + 1) * new * (len(prompts[q]) + new)
            if group and (len(group) >= self.batch_size or cells > SCORE_ATTENTION_CELLS):
                yield group
                group = []
            group.append(q)
        if group:
            yield group

    def _score_after(self, decoding: _Decoding, first: torch.Tensor, options: list[list[list[int]]],
                     trees: list["_AnswerTree"]) -> list[list[float]]:
        """Each answer's summed log-likelihood after its row of `decoding`, whose prompts have been run
        (`first`: their next-token log-probabilities). A row's answers form a prefix tree of tokens: an
        answer's first token is scored from `first`, every later one from the tree node of the tokens before
        it. The nodes with children are fed once, in one sequence after the prompt, with a mask by which
        each node sees the prompt and its ancestors, at the position its depth gives: a law planner's
        answers repeat each thought before every action, and the menu's answers share their first words.
        The cache is used once: the fed tokens are appended to it."""
        n, width = decoding.mask.shape
        scores = [[float(first[r, o[0]]) for o in row] for r, row in enumerate(options)]
        length = max(len(t.tokens) for t in trees)
        if length == 0:
            return scores
        ids = torch.full((n, length), self.tokenizer.pad_token_id, dtype=torch.long)
        depth = torch.zeros((n, length), dtype=torch.long)
        sees = torch.zeros((n, length, width + length), dtype=torch.bool)
        sees[:, :, :width] = decoding.mask.bool().cpu()[:, None, :]
        sees[:, torch.arange(length), width + torch.arange(length)] = True  # itself (pads included)
        for r, tree in enumerate(trees):
            m = len(tree.tokens)
            if not m:
                continue
            ids[r, :m] = torch.tensor(tree.tokens, dtype=torch.long)
            depth[r, :m] = torch.tensor(tree.depths, dtype=torch.long)
            parent, node = torch.tensor(tree.parents, dtype=torch.long), torch.arange(m)
            up = parent.clone()
            while bool((up >= 0).any()):  # each node's ancestors, a generation at a time
                has = up >= 0
                sees[r, node[has], width + up[has]] = True
                up[has] = parent[up[has]]
        dtype = next(self.model.parameters()).dtype
        mask = torch.zeros(sees.shape, dtype=dtype).masked_fill_(~sees, torch.finfo(dtype).min)[:, None]
        position = decoding.position[:, -1:].cpu() + 1 + depth
        logits = self.model(input_ids=ids.to(self.device), attention_mask=mask.to(self.device),
                            position_ids=position.to(self.device), cache=decoding.cache, use_cache=True).logits
        logp = torch.log_softmax(logits.float(), -1).cpu()
        rows, places, targets, owners = [], [], [], []
        for r, tree in enumerate(trees):
            for j, (path, toks) in enumerate(zip(tree.paths, options[r])):
                rows.extend([r] * len(path)), places.extend(path), targets.extend(toks[1:])
                owners.extend([(r, j)] * len(path))
        if rows:
            picked = logp[torch.tensor(rows), torch.tensor(places), torch.tensor(targets)].tolist()
            for (r, j), v in zip(owners, picked):
                scores[r][j] += v
        return scores

    def _score_whole(self, prompts: list[list[int]], options: list[list[list[int]]]) -> list[list[float]]:
        """`_score_after` for models whose cache is not plain (`_copyable`: sliding windows) or whose
        attention takes no 4-D float mask (`_takes_float_masks`): every (prompt, answer) pair run whole,
        right padded, `batch_size` pairs at a time."""
        pairs = [(r, j) for r in range(len(options)) for j in range(len(options[r]))]
        scores = [[0.0] * len(o) for o in options]
        for lo in range(0, len(pairs), self.batch_size):
            part = pairs[lo: lo + self.batch_size]
            seqs = [prompts[r] + options[r][j] for r, j in part]
            width = max(len(s) for s in seqs)
            ids = torch.full((len(seqs), width), self.tokenizer.pad_token_id, dtype=torch.long)
            mask = torch.zeros_like(ids)
            for row, s in enumerate(seqs):  # right padding: positions of the prompt stay aligned
                ids[row, : len(s)] = torch.tensor(s)
                mask[row, : len(s)] = 1
            logp = torch.log_softmax(self.model(input_ids=ids.to(self.device), attention_mask=mask.to(self.device))
                                     .logits.float(), -1).cpu()
            for row, (r, j) in enumerate(part):
                p, a = prompts[r], options[r][j]
                positions = torch.arange(len(p) - 1, len(p) - 1 + len(a))
                scores[r][j] = float(logp[row, positions, torch.tensor(a)].sum())
        return scores
