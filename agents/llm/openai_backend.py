"""Any OpenAI-compatible server (vLLM, SGLang, llama.cpp, Ollama, `agents serve`) via the `openai` client.

Requests of a batch go out concurrently (bounded), spread over several base URLs, each with a time-out
and retries with exponential back-off. Allowed answers use vLLM's structured outputs (`choice`; a regex when a free thought comes first), and the
answer is checked against them: a server that ignored the constraint is counted, and the answer is left
for the parser rather than trusted.
"""

from __future__ import annotations

import asyncio
import itertools
import re
from typing import Sequence

from agents.llm.base import BackendError, Request, Response


def _constraint(r: Request) -> dict | None:
    """vLLM structured outputs for allowed answers: `choice`, or with `answer_after` a regex whose thought
    is free and whose answer after the marker is one of the allowed ones. The two plain fields name the
    same constraint for servers without regexes (`agents serve` reads them)."""
    if not r.allowed:
        return None
    if r.answer_after is None:
        return {"structured_outputs": {"choice": list(r.allowed)}, "guided_choice": list(r.allowed)}
    pattern = r"(?s).*" + re.escape(r.answer_after) + " (" + "|".join(re.escape(a) for a in r.allowed) + ")"
    return {"structured_outputs": {"regex": pattern}, "guided_regex": pattern,
            "allowed_answers": list(r.allowed), "answer_after": r.answer_after}


def _answer_part(r: Request, text: str) -> str:
    if r.answer_after is None:
        return text
    return text.rpartition(r.answer_after)[2].strip()


class OpenAIBackend:
    def __init__(self, model: str, base_urls: str | Sequence[str] = "http://127.0.0.1:8000/v1",
                 api_key: str = "EMPTY", concurrency: int = 16, timeout: float = 60.0, max_retries: int = 3,
                 backoff: float = 0.5, chat: bool = True):
        import openai

        urls = [base_urls] if isinstance(base_urls, str) else list(base_urls)
        if not urls:
            raise ValueError("backends.<name>.base_urls must list at least one URL")
        self.model, self.urls, self.api_key = model, urls, api_key
        self.concurrency, self.timeout, self.max_retries, self.backoff = concurrency, timeout, max_retries, backoff
        self.chat = chat
        self.name = f"openai:{model}"
        self.constraint_violations = 0
        self._openai = openai

    def _clients(self):
        return [self._openai.AsyncOpenAI(base_url=u, api_key=self.api_key, timeout=self.timeout, max_retries=0)
                for u in self.urls]

    async def _one(self, client, sem, r: Request) -> Response:
        body = {"model": self.model, "temperature": r.sampling.temperature, "top_p": r.sampling.top_p,
                "max_tokens": r.sampling.max_tokens}
        if r.seed is not None:
            body["seed"] = r.seed
        if r.sampling.stop:
            body["stop"] = list(r.sampling.stop)
        extra = _constraint(r)
        last = None
        for attempt in range(self.max_retries + 1):
            try:
                async with sem:
                    if self.chat and r.prompt is None:
                        out = await client.chat.completions.create(messages=r.message_dicts(), extra_body=extra, **body)
                        text, reason = out.choices[0].message.content or "", out.choices[0].finish_reason
                    else:
                        prompt = r.prompt if r.prompt is not None else "\n".join(c for _, c in r.messages)
                        out = await client.completions.create(prompt=prompt, extra_body=extra, **body)
                        text, reason = out.choices[0].text or "", out.choices[0].finish_reason
                usage = out.usage
                if r.allowed is not None and _answer_part(r, text) not in r.allowed:
                    self.constraint_violations += 1
                return Response(text, getattr(usage, "prompt_tokens", 0) or 0,
                                getattr(usage, "completion_tokens", 0) or 0, reason or "stop")
            except (self._openai.APIConnectionError, self._openai.APITimeoutError, self._openai.RateLimitError,
                    self._openai.InternalServerError) as e:
                last = e
                if attempt < self.max_retries:
                    await asyncio.sleep(self.backoff * 2**attempt)
            except self._openai.APIStatusError as e:  # 4xx: retrying will not help
                raise BackendError(f"{self.name}: server refused the request: {e}") from e
        raise BackendError(f"{self.name}: no answer after {self.max_retries + 1} tries: {last}")

    async def _all(self, requests: Sequence[Request]) -> list[Response]:
        clients = self._clients()
        sem = asyncio.Semaphore(self.concurrency)
        cycle = itertools.cycle(clients)
        try:
            return list(await asyncio.gather(*(self._one(next(cycle), sem, r) for r in requests)))
        finally:
            for c in clients:
                await c.close()

    def generate(self, requests: Sequence[Request]) -> list[Response]:
        if not requests:
            return []
        return asyncio.run(self._all(requests))
