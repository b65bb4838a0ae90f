"""`agents serve`: a local `hf` model behind an OpenAI-compatible HTTP API (loopback by default).

    agents serve --model runs/tiny-model --port 8000 --name tiny
    # then: backends: {local: {type: openai, model: tiny, base_urls: [http://127.0.0.1:8000/v1]}}

Endpoints: GET /health, GET /v1/models, GET /v1/models/<name>, POST /v1/chat/completions and
POST /v1/completions. The request fields clients send are read and checked: `model` (the served name, by
default `--name` or the backend's name such as `hf:tiny-model+adapter`; another name is a 404; left out, the
served model), `messages` / `prompt` (a string or a list of strings: one group of `n` choices per prompt),
`temperature`, `top_p`, `max_tokens` (or `max_completion_tokens`; 64 when left out), `n`, `seed`, `stop`,
`stream` (server-sent events) with `stream_options.include_usage`; allowed answers through
`structured_outputs: {choice: [...]}`, `guided_choice` or `allowed_answers` (with `answer_after`: think, then
answer). Fields that would change the answer but are not implemented (penalties, logprobs, tools, json
outputs, regexes without `allowed_answers`, ...) and unknown fields are refused, never ignored.

- Each request is checked alone before it joins a batch: a bad one gets a 400 in OpenAI's error shape
  (`{"error": {"message", "type", "param", "code"}}`, `param` naming the field) and cannot fail the
  requests it would have shared a batch with; when a batch fails in the backend, its requests are retried
  one by one so that only the failing one gets the 500.
- Unseeded sampled requests get a fresh random seed each (so calls differ, as with OpenAI); a seeded
  request repeats exactly. Choice `j > 0` of a seeded request with `n > 1` samples with a seed derived
  from (`seed`, `j`); choice 0 is what the same request with `n = 1` gives. Deterministic requests
  (temperature 0, or allowed answers scored without a thought) are generated once for all `n` choices.
- Streaming sends the role first and each answer as one delta when its generation is done (the backend
  generates a batch at once, not token by token), then the finish reasons, the usage when asked, `[DONE]`.
- Bounds: the body (`Content-Length` required, at most `MAX_BODY` bytes, received within `body_timeout_s`
  or answered 408), `max_tokens` (`MAX_TOKENS`), `n` (`MAX_N`), choices per request (`MAX_CHOICES`),
  prompts, messages, stop strings and allowed answers; an idle connection is closed after `idle_timeout_s`.

Concurrent requests are gathered into batches (up to `--batch-size`, waiting at most `--batch-wait-ms`)
and generated together. For GPUs and real models, serve with vLLM instead (see README); the harness
talks to both the same way.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import queue
import re
import secrets
import sys
import threading
import time
import uuid
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import unquote, urlsplit

from agents.llm.base import MAX_TEMPERATURE, MAX_TOKENS, Request, Response, Sampling

MAX_BODY = 8 * 1024 * 1024  # bytes
DEFAULT_MAX_TOKENS = 64
MAX_N = 16
MAX_PROMPTS = 64  # a list `prompt` of /v1/completions
MAX_CHOICES = 128  # prompts x n
MAX_MESSAGES = 4096
MAX_STOP = 16
MAX_ALLOWED = 1024
SEED_RANGE = (-(2**63), 2**63 - 1)  # int64, as vLLM
ROLES = {"system": "system", "developer": "system", "user": "user", "assistant": "assistant"}

_COMMON = {"model", "temperature", "top_p", "max_tokens", "n", "seed", "stop", "stream", "stream_options",
           "structured_outputs", "guided_choice", "guided_regex", "allowed_answers", "answer_after"}
_FIELDS = {True: _COMMON | {"messages", "max_completion_tokens"}, False: _COMMON | {"prompt"}}
_NO_EFFECT = {"user", "metadata", "store", "service_tier", "parallel_tool_calls"}  # accepted, change nothing
# Accepted only at their default (null is a default too): any other value would change the answer.
_DEFAULT_ONLY = {
    True: {"presence_penalty": (0,), "frequency_penalty": (0,), "logit_bias": ({},), "logprobs": (False,),
           "top_logprobs": (0,), "tools": ([],), "tool_choice": ("none", "auto"), "functions": ([],),
           "function_call": ("none", "auto"), "response_format": ({"type": "text"},), "modalities": (["text"],)},
    False: {"presence_penalty": (0,), "frequency_penalty": (0,), "logit_bias": ({},), "logprobs": (0,),
            "echo": (False,), "best_of": (1,), "suffix": ("",)},
}


class ApiError(Exception):
    """An error answered in OpenAI's shape. `close`: the body was not read, so the connection ends."""

    def __init__(self, status: int, message: str, param: str | None = None, code: str | None = None,
                 kind: str | None = None, close: bool = False):
        super().__init__(message)
        self.status, self.message, self.param, self.code, self.close = status, message, param, code, close
        self.kind = kind or ("server_error" if status >= 500 else "invalid_request_error")

    def payload(self) -> dict:
        return {"error": {"message": self.message, "type": self.kind, "param": self.param, "code": self.code}}


def _bad(param: str, message: str, code: str = "invalid_value") -> ApiError:
    return ApiError(400, f"{param}: {message}", param, code)


def _json_type(value) -> str:
    return {dict: "an object", list: "an array", str: "a string", bool: "a boolean", type(None): "null",
            int: "a number", float: "a number"}.get(type(value), type(value).__name__)


# -- request fields


def _number(body: dict, key: str, default: float, lo: float, hi: float, lo_open: bool = False) -> float:
    v = body.get(key)
    if v is None:
        return default
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _bad(key, f"must be a number, got {_json_type(v)}", "invalid_type")
    v = float(v)
    if not math.isfinite(v) or v > hi or (v <= lo if lo_open else v < lo):
        raise _bad(key, f"must be in {'(' if lo_open else '['}{lo:g}, {hi:g}], got {v:g}")
    return v


def _integer(body: dict, key: str, default: int | None, lo: int, hi: int) -> int | None:
    v = body.get(key)
    if v is None:
        return default
    if isinstance(v, float) and v.is_integer():
        v = int(v)
    if isinstance(v, bool) or not isinstance(v, int):
        raise _bad(key, f"must be an integer, got {_json_type(v)}", "invalid_type")
    if not lo <= v <= hi:
        raise _bad(key, f"must be in [{lo}, {hi}], got {v}")
    return v


def _strings(value, key: str, most: int, allow_empty: bool = True) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(s, str) for s in value):
        raise _bad(key, f"must be an array of strings, got {_json_type(value)}", "invalid_type")
    if not value:
        raise _bad(key, "must not be empty")
    if len(value) > most:
        raise _bad(key, f"at most {most} entries, got {len(value)}")
    if not allow_empty and not all(value):
        raise _bad(key, "must not contain empty strings")
    return tuple(value)


def _stop(body: dict) -> tuple[str, ...]:
    v = body.get("stop")
    if v is None:
        return ()
    return _strings([v] if isinstance(v, str) else v, "stop", MAX_STOP, allow_empty=False)


def _allowed(body: dict) -> tuple[tuple[str, ...] | None, str | None]:
    so = body.get("structured_outputs")
    if so is not None and not isinstance(so, dict):
        raise _bad("structured_outputs", f"must be an object, got {_json_type(so)}", "invalid_type")
    so = so or {}
    for k, v in so.items():
        if k not in ("choice", "regex") and v is not None:
            raise _bad(f"structured_outputs.{k}", "not supported by agents serve (choice is)", "unsupported_parameter")
    sources = [("allowed_answers", body.get("allowed_answers")), ("structured_outputs.choice", so.get("choice")),
               ("guided_choice", body.get("guided_choice"))]
    allowed = None
    for key, v in sources:  # the first one given wins; each given one must be well formed
        if v is not None:
            checked = _strings(v, key, MAX_ALLOWED)
            allowed = checked if allowed is None else allowed
    for key, v in (("structured_outputs.regex", so.get("regex")), ("guided_regex", body.get("guided_regex"))):
        if v is not None:
            if not isinstance(v, str):
                raise _bad(key, f"must be a string, got {_json_type(v)}", "invalid_type")
            if body.get("allowed_answers") is None:
                raise _bad(key, "regexes are not enforced by agents serve; send the answers they allow as "
                                "allowed_answers (with answer_after for a thought first)", "unsupported_parameter")
    after = body.get("answer_after")
    if after is not None:
        if not isinstance(after, str) or not after:
            raise _bad("answer_after", f"must be a non-empty string, got {_json_type(after)}", "invalid_type")
        if allowed is None:
            raise _bad("answer_after", "needs allowed answers (allowed_answers, structured_outputs.choice or "
                                       "guided_choice)")
    return allowed, after


def _content(value, key: str) -> str:
    if isinstance(value, str):
        return value
    if isinstance(value, list):  # content parts: text only
        texts = []
        for k, part in enumerate(value):
            if not isinstance(part, dict) or part.get("type") != "text" or not isinstance(part.get("text"), str):
                raise _bad(f"{key}[{k}]", "only text content parts ({type: text, text: ...}) are supported")
            texts.append(part["text"])
        return "".join(texts)
    raise _bad(key, f"must be a string or an array of text parts, got {_json_type(value)}", "invalid_type")


def _messages(body: dict) -> list[dict]:
    msgs = body.get("messages")
    if msgs is None:
        raise _bad("messages", "is required", "missing_required_parameter")
    if not isinstance(msgs, list):
        raise _bad("messages", f"must be an array of {{role, content}}, got {_json_type(msgs)}", "invalid_type")
    if not 1 <= len(msgs) <= MAX_MESSAGES:
        raise _bad("messages", f"needs 1 to {MAX_MESSAGES} messages, got {len(msgs)}")
    out = []
    for i, m in enumerate(msgs):
        key = f"messages[{i}]"
        if not isinstance(m, dict):
            raise _bad(key, f"must be an object {{role, content}}, got {_json_type(m)}", "invalid_type")
        extra = sorted(set(m) - {"role", "content", "name"})
        if extra:
            raise _bad(f"{key}.{extra[0]}", "not supported (messages have role, content and name)",
                       "unsupported_parameter")
        role = m.get("role")
        if role not in ROLES:
            raise _bad(f"{key}.role", f"must be one of {', '.join(ROLES)}, got {role!r}")
        if m.get("content") is None:
            raise _bad(f"{key}.content", "is required", "missing_required_parameter")
        out.append({"role": ROLES[role], "content": _content(m["content"], f"{key}.content")})
    return out


def _prompts(body: dict) -> list[str]:
    p = body.get("prompt")
    if p is None:
        raise _bad("prompt", "is required", "missing_required_parameter")
    if isinstance(p, str):
        return [p]
    if isinstance(p, list) and p and all(isinstance(x, int) and not isinstance(x, bool) for x in p):
        raise _bad("prompt", "token-id prompts are not supported; send text", "unsupported_value")
    return list(_strings(p, "prompt", MAX_PROMPTS))


@dataclasses.dataclass
class Job:
    """A checked request: the backend requests to generate and, per choice, which one answers it."""

    chat: bool
    stream: bool
    include_usage: bool
    requests: list[Request]
    choice_request: list[int]  # choice index -> index into requests
    choice_prompt: list[int]  # choice index -> prompt index (usage counts each prompt once)


def _is_default(value, default) -> bool:
    if isinstance(value, bool) or isinstance(default, bool):  # true is not 1 here
        return isinstance(value, bool) and isinstance(default, bool) and value == default
    return value == default


def _choice_seed(seed: int, j: int) -> int:
    if j == 0:
        return seed
    return int.from_bytes(hashlib.sha256(f"{seed}/{j}".encode()).digest()[:8], "big") >> 1


def parse_request(body, chat: bool, names: tuple[str, ...], render=None) -> Job:
    """Check one request body (a decoded JSON value) and build its backend requests; raises ApiError.
    `render(request)`: the backend's prompt rendering (e.g. the chat template), tried here so that a
    request it cannot render fails alone."""
    if not isinstance(body, dict):
        raise ApiError(400, f"the request body must be a JSON object, got {_json_type(body)}", None, "invalid_type")
    endpoint = "/v1/chat/completions" if chat else "/v1/completions"
    unknown = sorted(set(body) - _FIELDS[chat] - _NO_EFFECT - set(_DEFAULT_ONLY[chat]))
    if unknown:
        raise _bad(unknown[0], f"unrecognized request argument for {endpoint}", "unknown_parameter")
    for key, defaults in _DEFAULT_ONLY[chat].items():
        v = body.get(key)
        if v is not None and not any(_is_default(v, d) for d in defaults):
            raise _bad(key, f"not supported by agents serve (only {json.dumps(defaults[0])} or null)",
                       "unsupported_parameter")
    model = body.get("model")
    if model is not None and not isinstance(model, str):
        raise _bad("model", f"must be a string, got {_json_type(model)}", "invalid_type")
    if model is not None and model not in names:
        raise ApiError(404, f"The model `{model}` does not exist: this server serves "
                            f"{', '.join(f'`{n}`' for n in names)} (GET /v1/models)", "model", "model_not_found")
    stream = body.get("stream")
    if stream is not None and not isinstance(stream, bool):
        raise _bad("stream", f"must be a boolean, got {_json_type(stream)}", "invalid_type")
    options = body.get("stream_options")
    include_usage = False
    if options is not None:
        if not stream:
            raise _bad("stream_options", "only allowed when stream is true")
        if not isinstance(options, dict):
            raise _bad("stream_options", f"must be an object, got {_json_type(options)}", "invalid_type")
        for k in options:
            if k != "include_usage":
                raise _bad(f"stream_options.{k}", "not supported (include_usage is)", "unsupported_parameter")
        include_usage = options.get("include_usage")
        if include_usage is not None and not isinstance(include_usage, bool):
            raise _bad("stream_options.include_usage", f"must be a boolean, got {_json_type(include_usage)}",
                       "invalid_type")
    temperature = _number(body, "temperature", 0.7, 0.0, MAX_TEMPERATURE)
    top_p = _number(body, "top_p", 1.0, 0.0, 1.0, lo_open=True)
    tokens_key = "max_completion_tokens" if chat and body.get("max_completion_tokens") is not None else "max_tokens"
    max_tokens = _integer(body, tokens_key, DEFAULT_MAX_TOKENS, 1, MAX_TOKENS)
    n = _integer(body, "n", 1, 1, MAX_N)
    seed = _integer(body, "seed", None, *SEED_RANGE)
    stop = _stop(body)
    allowed, after = _allowed(body)
    prompts = [_messages(body)] if chat else _prompts(body)
    if len(prompts) * n > MAX_CHOICES:
        raise _bad("n", f"{len(prompts)} prompts x n = {n} is over {MAX_CHOICES} choices")
    sampling = Sampling(temperature=temperature, top_p=top_p, max_tokens=max_tokens, stop=stop)
    deterministic = sampling.greedy or (allowed is not None and after is None)
    job = Job(chat, bool(stream), bool(include_usage), [], [], [])
    for p, prompt in enumerate(prompts):
        for j in range(1 if deterministic else n):
            s = seed if deterministic else (_choice_seed(seed, j) if seed is not None else secrets.randbits(63))
            if chat:
                req = Request.chat(prompt, sampling, s, allowed, after)
            else:
                req = Request(prompt=prompt, sampling=sampling, seed=s, allowed=allowed, answer_after=after)
            job.requests.append(req)
        if render is not None:
            try:
                render(job.requests[-1])
            except Exception as e:  # noqa: BLE001 - a template's own error, reported to this request only
                raise _bad("messages" if chat else "prompt", f"the model cannot render it: {e}") from None
        first = len(job.requests) - (1 if deterministic else n)
        for j in range(n):
            job.choice_request.append(first + (0 if deterministic else j))
            job.choice_prompt.append(p)
    return job


def decode_body(raw: bytes):
    def constant(name):
        raise ValueError(f"{name} is not valid JSON")

    try:
        return json.loads(raw, parse_constant=constant)
    except RecursionError:
        raise ApiError(400, "the request body is nested too deeply", None, "invalid_json") from None
    except ValueError as e:  # JSONDecodeError, UnicodeDecodeError, digit limits, NaN
        raise ApiError(400, f"the request body is not valid JSON: {e}", None, "invalid_json") from None


# -- batching


class _Item:
    __slots__ = ("request", "done", "response", "error")

    def __init__(self, request: Request):
        self.request, self.done, self.response, self.error = request, threading.Event(), None, None


class _Batcher:
    """One thread that gathers queued requests into batches and runs them through the backend."""

    def __init__(self, backend, batch_size: int, wait_s: float):
        self.backend, self.batch_size, self.wait_s = backend, batch_size, wait_s
        self.q: queue.Queue = queue.Queue()
        self.lock = threading.Lock()
        self.closed = False
        self.thread = threading.Thread(target=self._loop, name="agents-serve-batcher", daemon=True)
        self.thread.start()

    def submit(self, requests: list[Request]) -> list[Response]:
        items = [_Item(r) for r in requests]
        with self.lock:
            if self.closed:
                raise ApiError(503, "the server is shutting down", code="unavailable")
            for item in items:
                self.q.put(item)
        for item in items:
            item.done.wait()
        for item in items:
            if item.error is not None:
                raise item.error
        return [item.response for item in items]

    def close(self):
        with self.lock:
            if not self.closed:
                self.closed = True
                self.q.put(None)

    def _loop(self):
        while True:
            first = self.q.get()
            if first is None:
                return
            items, last = [first], False
            deadline = time.monotonic() + self.wait_s
            while len(items) < self.batch_size:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                try:
                    item = self.q.get(timeout=left)
                except queue.Empty:
                    break
                if item is None:
                    last = True
                    break
                items.append(item)
            self._run(items)
            for item in items:
                item.done.set()
            if last:
                return

    def _run(self, items: list[_Item]):
        try:
            responses = self.backend.generate([item.request for item in items])
            if len(responses) != len(items):
                raise RuntimeError(f"the backend gave {len(responses)} responses to {len(items)} requests")
            for item, resp in zip(items, responses):
                item.response = resp
        except Exception as e:  # noqa: BLE001 - reported to the request that caused it
            if len(items) == 1:
                items[0].error = e
            else:  # one by one: only the failing request gets the error
                for item in items:
                    self._run([item])


# -- responses


def _reason(resp: Response) -> str:
    return "length" if resp.finish_reason == "length" else "stop"


def _usage(job: Job, responses: list[Response]) -> dict:
    prompt = {}
    for c, r in enumerate(job.choice_request):
        prompt.setdefault(job.choice_prompt[c], responses[r].prompt_tokens)
    completion = sum(responses[r].completion_tokens for r in job.choice_request)
    return {"prompt_tokens": sum(prompt.values()), "completion_tokens": completion,
            "total_tokens": sum(prompt.values()) + completion}


def _completion(job: Job, responses: list[Response], rid: str, created: int, model: str) -> dict:
    choices = []
    for c, r in enumerate(job.choice_request):
        resp = responses[r]
        if job.chat:
            choices.append({"index": c, "message": {"role": "assistant", "content": resp.text}, "logprobs": None,
                            "finish_reason": _reason(resp)})
        else:
            choices.append({"index": c, "text": resp.text, "logprobs": None, "finish_reason": _reason(resp)})
    return {"id": rid, "object": "chat.completion" if job.chat else "text_completion", "created": created,
            "model": model, "choices": choices, "usage": _usage(job, responses)}


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    block_on_close = False  # a handler waiting on a slow client must not hold up server_close

    batcher = None

    def server_close(self):
        super().server_close()
        if self.batcher is not None:
            self.batcher.close()

    def handle_error(self, request, client_address):
        if isinstance(sys.exc_info()[1], (ConnectionError, TimeoutError)):
            return  # the client went away or stalled: nothing to answer
        super().handle_error(request, client_address)


def make_server(backend, host: str = "127.0.0.1", port: int = 8000, model_name: str = "local",
                batch_size: int = 16, batch_wait_ms: float = 5.0, body_timeout_s: float = 10.0,
                idle_timeout_s: float = 60.0) -> ThreadingHTTPServer:
    """The server (not started: call `serve_forever`). `body_timeout_s`: the longest wait for a request's
    body once its headers arrived (then 408); `idle_timeout_s`: how long a connection may stay silent."""
    if not body_timeout_s > 0 or not idle_timeout_s > 0:
        raise ValueError("serve: body_timeout_s and idle_timeout_s must be positive")
    if batch_size < 1:
        raise ValueError(f"serve: batch_size must be at least 1, got {batch_size}")
    names = (model_name,)
    render = getattr(backend, "prompt_text", None)
    routes = {"/v1/chat/completions": True, "/v1/completions": False}

    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"
        timeout = idle_timeout_s  # socket time-out while waiting for a request line or headers

        def log_message(self, *args):  # quiet
            pass

        def _send(self, code: int, payload: dict, close: bool = False, headers: dict | None = None):
            data = json.dumps(payload).encode()
            self.send_response(code)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(data)))
            for k, v in (headers or {}).items():
                self.send_header(k, v)
            if close:
                self.send_header("Connection", "close")
                self.close_connection = True
            self.end_headers()
            self.wfile.write(data)

        def _error(self, e: ApiError, headers: dict | None = None):
            self._send(e.status, e.payload(), e.close, headers)

        def send_error(self, code, message=None, explain=None):
            """http.server's own errors (bad request line, headers too long, unknown method) in JSON."""
            text = message or HTTPStatus(code).phrase
            self._error(ApiError(code, f"{text}{': ' + explain if explain else ''}", close=True))

        def _path(self) -> str:
            return unquote(urlsplit(self.path).path).rstrip("/") or "/"

        def do_GET(self):
            path = self._path()
            if path == "/health":
                self._send(200, {"status": "ok"})
            elif path == "/v1/models":
                self._send(200, {"object": "list", "data": [self._model(n) for n in names]})
            elif path.startswith("/v1/models/"):
                name = path[len("/v1/models/"):]
                if name in names:
                    self._send(200, self._model(name))
                else:
                    self._error(ApiError(404, f"The model `{name}` does not exist", "model", "model_not_found"))
            elif path in routes:
                self._error(ApiError(405, f"{path} takes POST", code="method_not_allowed"), {"Allow": "POST"})
            else:
                self._error(ApiError(404, f"no route GET {path}", code="not_found"))

        def _model(self, name: str) -> dict:
            return {"id": name, "object": "model", "created": 0, "owned_by": "agents-serve"}

        def _refuse_method(self):
            self._error(ApiError(405, f"{self.command} is not served", code="method_not_allowed", close=True))

        do_PUT = do_DELETE = do_PATCH = _refuse_method

        def _read_body(self) -> bytes:
            if "chunked" in self.headers.get("Transfer-Encoding", "").lower():
                raise ApiError(411, "chunked request bodies are not supported: send Content-Length",
                               code="length_required", close=True)
            values = self.headers.get_all("Content-Length") or []
            if not values:
                raise ApiError(411, "a POST needs a Content-Length header", code="length_required", close=True)
            if len(set(v.strip() for v in values)) > 1 or not re.fullmatch(r"[0-9]{1,20}", values[0].strip()):
                raise ApiError(400, f"invalid Content-Length: {', '.join(values)!r}", code="invalid_header",
                               close=True)
            length = int(values[0])
            if length > MAX_BODY:
                raise ApiError(413, f"the request body is {length} bytes, over the {MAX_BODY} allowed",
                               code="request_too_large", close=True)
            if not length:
                raise ApiError(400, "the request body is empty: send a JSON object", code="invalid_json")
            deadline = time.monotonic() + body_timeout_s
            chunks, got = [], 0
            try:
                while got < length:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        raise TimeoutError
                    self.connection.settimeout(left)
                    data = self.rfile.read1(min(length - got, 1 << 16))
                    if not data:
                        raise ApiError(400, f"the request body ended after {got} of {length} bytes",
                                       code="incomplete_body", close=True)
                    chunks.append(data)
                    got += len(data)
            except TimeoutError:
                raise ApiError(408, f"the request body did not arrive within {body_timeout_s:g} s "
                                    f"({got} of {length} bytes)", code="request_timeout", close=True) from None
            finally:
                self.connection.settimeout(idle_timeout_s)
            return b"".join(chunks)

        def do_POST(self):
            path = self._path()
            if path not in routes:
                self._error(ApiError(404, f"no route POST {path}", code="not_found", close=True))
                return
            chat = routes[path]
            try:
                job = parse_request(decode_body(self._read_body()), chat, names, render if chat else None)
            except ApiError as e:
                self._error(e)
                return
            rid, created = f"{'chatcmpl' if chat else 'cmpl'}-{uuid.uuid4().hex[:24]}", int(time.time())
            if job.stream:
                self._stream(job, rid, created)
                return
            try:
                responses = self._generate(job)
            except ApiError as e:
                self._error(e)
                return
            self._send(200, _completion(job, responses, rid, created, names[0]))

        def _generate(self, job: Job) -> list[Response]:
            try:
                return batcher.submit(job.requests)
            except ApiError:
                raise
            except Exception as e:  # noqa: BLE001 - the backend's error, for this request only
                raise ApiError(500, f"the backend failed: {type(e).__name__}: {e}") from None

        # -- server-sent events
        def _event(self, payload):
            data = b"data: " + (payload if isinstance(payload, bytes) else json.dumps(payload).encode()) + b"\n\n"
            self.wfile.write(b"%x\r\n%s\r\n" % (len(data), data) if self._chunked else data)

        def _stream(self, job: Job, rid: str, created: int):
            self._chunked = self.request_version != "HTTP/1.0"  # else the stream ends with the connection
            self.send_response(200)
            self.send_header("Content-Type", "text/event-stream; charset=utf-8")
            self.send_header("Cache-Control", "no-cache")
            if self._chunked:
                self.send_header("Transfer-Encoding", "chunked")
            else:
                self.send_header("Connection", "close")
                self.close_connection = True
            self.end_headers()
            head = {"id": rid, "object": "chat.completion.chunk" if job.chat else "text_completion",
                    "created": created, "model": names[0]}
            extra = {"usage": None} if job.include_usage else {}

            def chunk(index, reason, **part):
                if job.chat:
                    choice = {"index": index, "delta": part, "logprobs": None, "finish_reason": reason}
                else:
                    choice = {"index": index, "text": part.get("content", ""), "logprobs": None,
                              "finish_reason": reason}
                return {**head, "choices": [choice], **extra}

            if job.chat:
                for c in range(len(job.choice_request)):
                    self._event(chunk(c, None, role="assistant", content=""))
            try:
                responses = self._generate(job)
            except ApiError as e:
                self._event(e.payload())
            else:
                for c, r in enumerate(job.choice_request):
                    self._event(chunk(c, None, content=responses[r].text))
                for c, r in enumerate(job.choice_request):
                    self._event(chunk(c, _reason(responses[r])))
                if job.include_usage:
                    self._event({**head, "choices": [], "usage": _usage(job, responses)})
            self._event(b"[DONE]")
            if self._chunked:
                self.wfile.write(b"0\r\n\r\n")

    server = _Server((host, port), Handler)  # binds first: a port in use leaves no batcher thread behind
    server.batcher = batcher = _Batcher(backend, batch_size, batch_wait_ms / 1000)
    return server


def serve(model: str, adapter: str | None = None, host: str = "127.0.0.1", port: int = 8000,
          batch_size: int = 16, name: str | None = None) -> None:
    from agents.llm.hf import HFBackend

    backend = HFBackend(model, adapter=adapter, batch_size=batch_size)
    server = make_server(backend, host, port, name or backend.name, batch_size)
    print(f"serving {name or backend.name} on http://{host}:{server.server_address[1]}/v1")
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
