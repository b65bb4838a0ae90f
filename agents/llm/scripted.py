"""A Python function as the model: for tests and hand-written policies."""

from __future__ import annotations

from typing import Callable, Sequence

from agents.llm.base import Request, Response


class ScriptedBackend:
    """`fn(request) -> str`. Token counts are whitespace word counts."""

    def __init__(self, fn: Callable[[Request], str], name: str = "scripted"):
        self.fn, self.name = fn, name
        self.calls = 0

    def generate(self, requests: Sequence[Request]) -> list[Response]:
        out = []
        for r in requests:
            self.calls += 1
            text = self.fn(r)
            if r.allowed is not None and text not in r.allowed:
                text = r.allowed[0]
            prompt = r.prompt if r.prompt is not None else " ".join(c for _, c in r.messages)
            out.append(Response(text, len(prompt.split()), len(text.split()), "stop"))
        return out


def first_option(request: Request) -> str:
    """Always answer 'A' (a trivial scripted policy)."""
    return "A"
