"""A response cache in SQLite, keyed by a hash of model, messages and params.

Greedy requests are always cacheable; sampled ones only when they carry a seed (otherwise two calls
are meant to differ).
"""

from __future__ import annotations

import json
import os
import sqlite3
import threading
from typing import Sequence

from agents.llm.base import Request, Response


def cacheable(request: Request) -> bool:
    return request.sampling.greedy or request.seed is not None


class CachedBackend:
    def __init__(self, backend, path: str):
        self.backend, self.path = backend, path
        self.name = backend.name
        self._lock = threading.Lock()
        folder = os.path.dirname(os.path.abspath(path))
        try:
            os.makedirs(folder, exist_ok=True)
            self._db = sqlite3.connect(path, check_same_thread=False)
        except (OSError, sqlite3.Error) as e:
            raise ValueError(f"cache {path!r}: cannot open it ({e})") from None
        self._db.execute("CREATE TABLE IF NOT EXISTS responses (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
        self._db.commit()
        self.hits = self.misses = 0

    def _get(self, key: str) -> Response | None:
        with self._lock:
            row = self._db.execute("SELECT value FROM responses WHERE key = ?", (key,)).fetchone()
        if row is None:
            return None
        d = json.loads(row[0])
        return Response(d["text"], d["prompt_tokens"], d["completion_tokens"], d["finish_reason"], cached=True)

    def _put(self, items: list[tuple[str, Response]]) -> None:
        rows = [(k, json.dumps({"text": r.text, "prompt_tokens": r.prompt_tokens,
                                "completion_tokens": r.completion_tokens, "finish_reason": r.finish_reason}))
                for k, r in items]
        with self._lock:
            self._db.executemany("INSERT OR REPLACE INTO responses VALUES (?, ?)", rows)
            self._db.commit()

    def generate(self, requests: Sequence[Request]) -> list[Response]:
        out: list[Response | None] = [None] * len(requests)
        keys = [r.cache_key(self.name) if cacheable(r) else None for r in requests]
        todo = []
        for i, k in enumerate(keys):
            hit = self._get(k) if k else None
            if hit is None:
                todo.append(i)
            else:
                out[i] = hit
        self.hits += len(requests) - len(todo)
        self.misses += len(todo)
        if todo:
            fresh = self.backend.generate([requests[i] for i in todo])
            for i, r in zip(todo, fresh):
                out[i] = r
            self._put([(keys[i], out[i]) for i in todo if keys[i]])
        return out

    def close(self) -> None:
        self._db.close()
