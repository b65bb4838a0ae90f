"""`agents serve` over real HTTP on loopback: the official `openai` client for streaming, `n`, seeds, 404s
and 400s; raw `http.client` for malformed bodies, bad lengths and a body that never arrives."""

import http.client
import json
import socket
import threading
import time

import openai
import pytest

from agents.llm.base import Response
from agents.llm.hf import HFBackend
from agents.serve import MAX_BODY, make_server

BODY_TIMEOUT_S = 1.0
HI = [{"role": "system", "content": "You are a robot."}, {"role": "user", "content": "Where is the apple?"}]


def start(backend, **kw):
    srv = make_server(backend, port=0, model_name="tiny", batch_size=8, batch_wait_ms=30,
                      body_timeout_s=BODY_TIMEOUT_S, **kw)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    return srv


def stop(srv):
    srv.shutdown()
    srv.server_close()


@pytest.fixture(scope="module")
def hf(tiny_model):
    return HFBackend(tiny_model, batch_size=8)


@pytest.fixture(scope="module")
def server(hf):
    srv = start(hf)
    yield srv
    stop(srv)


@pytest.fixture(scope="module")
def client(server):
    with openai.OpenAI(base_url=f"http://127.0.0.1:{server.server_address[1]}/v1", api_key="EMPTY",
                       max_retries=0, timeout=30) as c:
        yield c


def connect(server, timeout=5.0):
    return http.client.HTTPConnection("127.0.0.1", server.server_address[1], timeout=timeout)


def read(resp):
    body = json.loads(resp.read())
    return resp.status, body


def assert_error_shape(body):
    assert set(body) == {"error"} and set(body["error"]) == {"message", "type", "param", "code"}
    assert isinstance(body["error"]["message"], str) and body["error"]["message"]


def test_streaming_chat_and_completions_with_the_official_client(client):
    """stream=True: server-sent events the client parses; the streamed texts are the plain answers."""
    kw = dict(model="tiny", messages=HI, temperature=1.0, max_tokens=12, seed=7, n=2)
    plain = client.chat.completions.create(**kw)
    texts, reasons, usage = {0: "", 1: ""}, {}, None
    for chunk in client.chat.completions.create(stream=True, stream_options={"include_usage": True}, **kw):
        assert chunk.object == "chat.completion.chunk" and chunk.model == "tiny"
        usage = chunk.usage or usage
        for c in chunk.choices:
            texts[c.index] += c.delta.content or ""
            if c.finish_reason:
                reasons[c.index] = c.finish_reason
    assert texts[0] and [texts[0], texts[1]] == [c.message.content for c in plain.choices]
    assert reasons == {c.index: c.finish_reason for c in plain.choices}
    assert usage.completion_tokens == plain.usage.completion_tokens > 0
    streamed = "".join(c.choices[0].text for c in client.completions.create(
        model="tiny", prompt="goal: transport", max_tokens=8, temperature=0, stream=True) if c.choices)
    assert streamed == client.completions.create(model="tiny", prompt="goal: transport", max_tokens=8,
                                                 temperature=0).choices[0].text


def test_n_seeds_and_unseeded_sampling(client):
    """n choices; a seeded call repeats exactly and its choice 0 is the n=1 answer; unseeded calls differ."""
    kw = dict(model="tiny", messages=HI, temperature=1.0, max_tokens=24)
    three = client.chat.completions.create(n=3, seed=11, **kw)
    assert [c.index for c in three.choices] == [0, 1, 2]
    texts = [c.message.content for c in three.choices]
    assert len(set(texts)) == 3  # each choice samples on its own
    assert texts == [c.message.content for c in client.chat.completions.create(n=3, seed=11, **kw).choices]
    assert texts[0] == client.chat.completions.create(seed=11, **kw).choices[0].message.content
    unseeded = [client.chat.completions.create(**kw).choices[0].message.content for _ in range(2)]
    assert unseeded[0] != unseeded[1]  # 24 tokens from an untrained model: a collision is negligible
    greedy = client.chat.completions.create(model="tiny", messages=HI, temperature=0, max_tokens=8, n=2)
    assert greedy.choices[0].message.content == greedy.choices[1].message.content
    assert greedy.usage.completion_tokens == 2 * client.chat.completions.create(
        model="tiny", messages=HI, temperature=0, max_tokens=8).usage.completion_tokens


def test_completions_with_prompt_lists_and_allowed_answers(client):
    two = client.completions.create(model="tiny", prompt=["goal: a", "goal: b"], n=2, seed=3, temperature=1.0,
                                    max_tokens=6)
    assert [c.index for c in two.choices] == [0, 1, 2, 3]
    alone = client.completions.create(model="tiny", prompt="goal: b", n=2, seed=3, temperature=1.0, max_tokens=6)
    assert [c.text for c in two.choices[2:]] == [c.text for c in alone.choices]
    picked = client.chat.completions.create(model="tiny", messages=HI, max_tokens=4,
                                            extra_body={"structured_outputs": {"choice": ["A", "B"]}})
    assert picked.choices[0].message.content in ("A", "B")


def test_unknown_model_routes_and_health(client, server):
    with pytest.raises(openai.NotFoundError) as e:
        client.chat.completions.create(model="gpt-4o", messages=HI)
    assert e.value.code == "model_not_found" and e.value.param == "model" and "tiny" in e.value.message
    with pytest.raises(openai.NotFoundError):
        client.completions.create(model="tiny-but-not", prompt="x")
    assert [m.id for m in client.models.list()] == ["tiny"] and client.models.retrieve("tiny").id == "tiny"
    with pytest.raises(openai.NotFoundError):
        client.models.retrieve("other")
    conn = connect(server)
    conn.request("GET", "/health")
    assert read(conn.getresponse()) == (200, {"status": "ok"})
    conn.request("GET", "/v1/chat/completions")
    status, body = read(conn.getresponse())
    assert status == 405 and body["error"]["code"] == "method_not_allowed"
    conn.request("POST", "/v1/nothing", body=b"{}")
    status, body = read(conn.getresponse())
    assert status == 404
    assert_error_shape(body)


@pytest.mark.parametrize("field,value", [
    ("seed", "abc"), ("seed", True), ("n", 0), ("n", 17), ("max_tokens", 0), ("max_tokens", 10**6),
    ("temperature", -1), ("temperature", "hot"), ("top_p", 0), ("stop", [""]), ("stop", ["x"] * 17),
    ("stream", "yes"), ("logprobs", True), ("presence_penalty", 0.5), ("tools", [{"type": "function"}]),
    ("answer_after", "Action:"), ("guided_regex", "A|B"), ("guided_choice", []), ("allowed_answers", "A"),
    ("response_format", {"type": "json_object"}), ("bogus", 1), ("messages", "hi"),
    ("messages", [{"role": "robot", "content": "x"}]), ("messages", [{"role": "user"}]),
    ("messages", [{"role": "user", "content": [{"type": "image_url", "image_url": {"url": "x"}}]}]),
])
def test_a_bad_field_is_a_400_naming_it(client, field, value):
    body = {"messages": HI, "max_tokens": 4, field: value}
    with pytest.raises(openai.BadRequestError) as e:
        client.chat.completions.create(model="tiny", **{k: v for k, v in body.items() if k == "messages"},
                                       extra_body={k: v for k, v in body.items() if k != "messages"})
    assert e.value.param.split(".")[0].split("[")[0] == field
    assert e.value.type == "invalid_request_error" and field in e.value.message


def test_one_bad_request_fails_alone(client):
    """Six concurrent requests, one with a bad seed: it gets its 400, the five others their answers."""
    results = [None] * 6

    def ask(i):
        try:
            seed = "abc" if i == 3 else i
            out = client.chat.completions.create(model="tiny", messages=HI, max_tokens=6, temperature=1.0,
                                                 extra_body={"seed": seed})
            results[i] = out.choices[0].message.content
        except openai.APIStatusError as e:
            results[i] = e

    threads = [threading.Thread(target=ask, args=(i,)) for i in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert isinstance(results[3], openai.BadRequestError) and results[3].param == "seed"
    assert all(isinstance(r, str) for i, r in enumerate(results) if i != 3)


def test_a_backend_failure_of_one_request_spares_its_batch():
    """When the backend fails a batch, its requests are retried alone: only the failing one gets a 500."""

    class Fussy:
        name = "fussy"

        def generate(self, requests):
            if any("boom" in r.messages[-1][1] for r in requests):
                raise RuntimeError("cannot say boom")
            return [Response("ok", 1, 1) for _ in requests]

    srv = start(Fussy())
    results = {}
    try:
        with openai.OpenAI(base_url=f"http://127.0.0.1:{srv.server_address[1]}/v1", api_key="x",
                           max_retries=0, timeout=10) as c:
            def ask(word):
                try:
                    results[word] = c.chat.completions.create(
                        model="tiny", messages=[{"role": "user", "content": word}]).choices[0].message.content
                except openai.APIStatusError as e:
                    results[word] = e

            threads = [threading.Thread(target=ask, args=(w,)) for w in ("a", "b", "boom", "c")]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            with pytest.raises(openai.APIError, match="cannot say boom"):  # streamed: an error event
                list(c.chat.completions.create(model="tiny", messages=[{"role": "user", "content": "boom"}],
                                               stream=True))
    finally:
        stop(srv)
    assert isinstance(results["boom"], openai.InternalServerError) and "cannot say boom" in results["boom"].message
    assert [results[w] for w in "abc"] == ["ok"] * 3


@pytest.mark.parametrize("raw", [b"[1, 2]", b'"a string"', b"42", b"null", b"{not json", b"\xff\xfe\x00garbage",
                                 b'{"model": "tiny", "temperature": NaN}', b"[" * 100_000, b""])
def test_malformed_bodies_are_400_without_a_traceback(server, capfd, raw):
    """And the connection goes on: the next request on it is answered."""
    conn = connect(server)
    conn.request("POST", "/v1/chat/completions", body=raw, headers={"Content-Type": "application/json"})
    status, body = read(conn.getresponse())
    assert status == 400
    assert_error_shape(body)
    conn.request("POST", "/v1/completions", body=json.dumps({"model": "tiny", "prompt": "hi", "max_tokens": 2}))
    status, body = read(conn.getresponse())
    assert status == 200 and body["object"] == "text_completion"
    assert "Traceback" not in capfd.readouterr().err


@pytest.mark.parametrize("length,status", [("-1", 400), ("abc", 400), ("1_0", 400), (None, 411),
                                           (str(MAX_BODY + 1), 413)])
def test_bad_content_lengths_are_refused_at_once(server, length, status):
    conn = connect(server, timeout=BODY_TIMEOUT_S * 3)
    conn.putrequest("POST", "/v1/chat/completions")
    if length is not None:
        conn.putheader("Content-Length", length)
    conn.endheaders()
    t0 = time.monotonic()
    resp = conn.getresponse()
    got, body = read(resp)
    assert got == status and time.monotonic() - t0 < BODY_TIMEOUT_S  # no wait on a body
    assert resp.will_close
    assert_error_shape(body)


def test_a_body_that_never_arrives_is_a_408_and_the_server_goes_on(server, client):
    conn = connect(server)
    conn.putrequest("POST", "/v1/chat/completions")
    conn.putheader("Content-Length", "100")
    conn.endheaders(b'{"model": "ti')
    t0 = time.monotonic()
    resp = conn.getresponse()
    status, body = read(resp)
    assert status == 408 and body["error"]["code"] == "request_timeout" and resp.will_close
    assert BODY_TIMEOUT_S * 0.9 < time.monotonic() - t0 < BODY_TIMEOUT_S + 3
    again = client.chat.completions.create(model="tiny", messages=HI, max_tokens=2)
    assert again.choices[0].finish_reason in ("stop", "length")


def test_raw_server_sent_events_over_http_1_0(server):
    """Without chunked encoding (HTTP/1.0) the stream is plain events, ended by closing the connection."""
    body = json.dumps({"model": "tiny", "prompt": "go", "max_tokens": 3, "temperature": 0, "stream": True}).encode()
    with socket.create_connection(("127.0.0.1", server.server_address[1]), timeout=10) as s:
        s.sendall(b"POST /v1/completions HTTP/1.0\r\nContent-Length: %d\r\n\r\n%s" % (len(body), body))
        raw = b"".join(iter(lambda: s.recv(65536), b""))
    head, _, events = raw.partition(b"\r\n\r\n")
    assert head.startswith(b"HTTP/1.1 200") and b"text/event-stream" in head
    datas = [e.removeprefix(b"data: ") for e in events.split(b"\n\n") if e]
    assert datas[-1] == b"[DONE]" and all(json.loads(d)["object"] == "text_completion" for d in datas[:-1])
