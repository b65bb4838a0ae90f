"""The backend protocol: a batch of requests in, a batch of responses out.

A backend error is an error (an exception after retries), never text handed to the world as an answer.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import Protocol, Sequence


# Bounds of a request's sampling parameters (checked by Sampling and, before batching, by agents serve).
MAX_TEMPERATURE = 5.0
MAX_TOKENS = 8192


@dataclasses.dataclass(frozen=True)
class Sampling:
    """Sampling parameters (CoELA's TDW-MAT defaults: temperature 0.7, top_p 1.0, 64 new tokens)."""

    temperature: float = 0.7
    top_p: float = 1.0
    max_tokens: int = 64
    stop: tuple[str, ...] = ()

    def __post_init__(self):
        if not 0.0 <= self.temperature <= MAX_TEMPERATURE:
            raise ValueError(f"sampling.temperature must be in [0, {MAX_TEMPERATURE:g}], got {self.temperature}")
        if not 0.0 < self.top_p <= 1.0:
            raise ValueError(f"sampling.top_p must be in (0, 1], got {self.top_p}")
        if not 1 <= self.max_tokens <= MAX_TOKENS:
            raise ValueError(f"sampling.max_tokens must be in [1, {MAX_TOKENS}], got {self.max_tokens}")

    @property
    def greedy(self) -> bool:
        return self.temperature == 0.0


@dataclasses.dataclass(frozen=True)
class Request:
    """Chat messages (list of {'role', 'content'}) or a plain prompt; optional allowed answers."""

    messages: tuple[tuple[str, str], ...] = ()  # (role, content) pairs
    prompt: str | None = None
    sampling: Sampling = Sampling()
    seed: int | None = None
    allowed: tuple[str, ...] | None = None  # the answer must be one of these
    # With `allowed`: think first. The model writes freely up to this marker (e.g. "Action:"), then the
    # answer after it is one of `allowed` (a law-citing thought, then a constrained action).
    answer_after: str | None = None

    def __post_init__(self):
        if self.answer_after is not None and not self.allowed:
            raise ValueError("Request.answer_after needs allowed answers")

    @staticmethod
    def chat(messages: Sequence[dict], sampling: Sampling = Sampling(), seed: int | None = None,
             allowed: Sequence[str] | None = None, answer_after: str | None = None) -> "Request":
        return Request(tuple((m["role"], m["content"]) for m in messages), None, sampling, seed,
                       tuple(allowed) if allowed is not None else None, answer_after)

    def message_dicts(self) -> list[dict]:
        return [{"role": r, "content": c} for r, c in self.messages]

    def cache_key(self, model: str) -> str:
        payload = {
            "model": model, "messages": self.messages, "prompt": self.prompt,
            "sampling": dataclasses.asdict(self.sampling), "seed": self.seed, "allowed": self.allowed,
        }
        if self.answer_after is not None:  # keys of older caches stay valid
            payload["answer_after"] = self.answer_after
        return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


@dataclasses.dataclass(frozen=True)
class Response:
    text: str
    prompt_tokens: int = 0
    completion_tokens: int = 0
    finish_reason: str = "stop"  # stop, length, choice (an allowed answer was scored), cached
    cached: bool = False


class BackendError(RuntimeError):
    """The backend could not answer (after its retries)."""


class Backend(Protocol):
    name: str

    def generate(self, requests: Sequence[Request]) -> list[Response]:
        """One response per request, in order. Raises BackendError when it cannot answer."""
        ...
