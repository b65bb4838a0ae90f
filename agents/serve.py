"""`agents serve`: a local `hf` model behind an OpenAI-compatible HTTP API (loopback by default).

    agents serve --model runs/tiny-model --port 8000
    # then: backends: {local: {type: openai, model: tiny, base_urls: [http://127.0.0.1:8000/v1]}}

Concurrent requests are gathered into batches (up to `--batch-size`, waiting at most `--batch-wait-ms`)
and generated together. Endpoints: GET /v1/models, POST /v1/chat/completions, POST /v1/completions; the
`structured_outputs: {choice: [...]}` (or `guided_choice`) field selects among allowed answers.
For GPUs and real models, serve with vLLM instead (see README); the harness talks to both the same way.
"""

from __future__ import annotations

import json
import queue
import threading
import time
import uuid
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

from agents.llm.base import Request, Sampling

MAX_BODY = 8 * 1024 * 1024


class _Batcher:
    def __init__(self, backend, batch_size: int, wait_s: float):
        self.backend, self.batch_size, self.wait_s = backend, batch_size, wait_s
        self.q: queue.Queue = queue.Queue()
        self.thread = threading.Thread(target=self._loop, daemon=True)
        self.thread.start()

    def submit(self, request: Request):
        box = {"event": threading.Event()}
        self.q.put((request, box))
        box["event"].wait()
        if "error" in box:
            raise box["error"]
        return box["response"]

    def _loop(self):
        while True:
            items = [self.q.get()]
            deadline = time.monotonic() + self.wait_s
            while len(items) < self.batch_size:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                try:
                    items.append(self.q.get(timeout=left))
                except queue.Empty:
                    break
            try:
                responses = self.backend.generate([r for r, _ in items])
                for (_, box), resp in zip(items, responses):
                    box["response"] = resp
            except Exception as e:  # noqa: BLE001 - reported to every waiting request
                for _, box in items:
                    box["error"] = e
            for _, box in items:
                box["event"].set()


def _request_from_body(body: dict, chat: bool) -> Request:
    sampling = Sampling(temperature=float(body.get("temperature", 0.7)), top_p=float(body.get("top_p", 1.0)),
                        max_tokens=int(body.get("max_tokens") or 64),
                        stop=tuple([body["stop"]] if isinstance(body.get("stop"), str) else body.get("stop") or ()))
    choice = (body.get("allowed_answers") or (body.get("structured_outputs") or {}).get("choice")
              or body.get("guided_choice"))
    allowed = tuple(str(c) for c in choice) if choice else None
    answer_after = str(body["answer_after"]) if allowed and body.get("answer_after") else None
    seed = body.get("seed")
    if chat:
        msgs = body.get("messages")
        if not isinstance(msgs, list) or not all(isinstance(m, dict) and "content" in m for m in msgs):
            raise ValueError("messages must be a list of {role, content}")
        return Request.chat([{"role": str(m.get("role", "user")), "content": str(m["content"])} for m in msgs],
                            sampling, seed, allowed, answer_after)
    prompt = body.get("prompt")
    if isinstance(prompt, list):
        prompt = prompt[0] if prompt else ""
    if not isinstance(prompt, str):
        raise ValueError("prompt must be a string")
    return Request(prompt=prompt, sampling=sampling, seed=seed, allowed=allowed, answer_after=answer_after)


def make_server(backend, host: str = "127.0.0.1", port: int = 8000, model_name: str = "local",
                batch_size: int = 16, batch_wait_ms: float = 5.0) -> ThreadingHTTPServer:
    batcher = _Batcher(backend, batch_size, batch_wait_ms / 1000)

    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"

        def log_message(self, *args):  # quiet
            pass

        def _send(self, code: int, payload: dict):
            data = json.dumps(payload).encode()
            self.send_response(code)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data)

        def do_GET(self):
            if self.path.rstrip("/") == "/v1/models":
                self._send(200, {"object": "list", "data": [{"id": model_name, "object": "model"}]})
            else:
                self._send(404, {"error": {"message": f"no route {self.path}"}})

        def do_POST(self):
            path = self.path.rstrip("/")
            if path not in ("/v1/chat/completions", "/v1/completions"):
                self._send(404, {"error": {"message": f"no route {self.path}"}})
                return
            try:
                length = int(self.headers.get("Content-Length", 0))
                if length > MAX_BODY:
                    raise ValueError(f"request body over {MAX_BODY} bytes")
                body = json.loads(self.rfile.read(length) or b"{}")
                chat = path.endswith("chat/completions")
                request = _request_from_body(body, chat)
            except (ValueError, TypeError, json.JSONDecodeError) as e:
                self._send(400, {"error": {"message": str(e), "type": "invalid_request_error"}})
                return
            try:
                resp = batcher.submit(request)
            except Exception as e:  # noqa: BLE001
                self._send(500, {"error": {"message": str(e), "type": "server_error"}})
                return
            usage = {"prompt_tokens": resp.prompt_tokens, "completion_tokens": resp.completion_tokens,
                     "total_tokens": resp.prompt_tokens + resp.completion_tokens}
            reason = "stop" if resp.finish_reason in ("stop", "choice") else resp.finish_reason
            rid = uuid.uuid4().hex[:12]
            if chat:
                choice = {"index": 0, "message": {"role": "assistant", "content": resp.text}, "finish_reason": reason}
                obj = "chat.completion"
            else:
                choice = {"index": 0, "text": resp.text, "finish_reason": reason}
                obj = "text_completion"
            self._send(200, {"id": f"cmpl-{rid}", "object": obj, "created": int(time.time()), "model": model_name,
                             "choices": [choice], "usage": usage})

    return ThreadingHTTPServer((host, port), Handler)


def serve(model: str, adapter: str | None = None, host: str = "127.0.0.1", port: int = 8000,
          batch_size: int = 16, name: str | None = None) -> None:
    from agents.llm.hf import HFBackend

    backend = HFBackend(model, adapter=adapter, batch_size=batch_size)
    server = make_server(backend, host, port, name or backend.name, batch_size)
    print(f"serving {backend.name} on http://{host}:{server.server_address[1]}/v1")
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
