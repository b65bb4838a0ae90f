"""Backends: hf (tiny model built here), cache, openai over real HTTP against `agents serve`."""

import threading

import pytest

from agents.llm.base import BackendError, Request, Sampling
from agents.llm.cache import CachedBackend
from agents.llm.hf import HFBackend
from agents.llm.openai_backend import OpenAIBackend
from agents.llm.scripted import ScriptedBackend
from agents.serve import make_server

GREEDY = Sampling(temperature=0.0, max_tokens=8)


def chat(text, sampling=GREEDY, seed=None, allowed=None):
    return Request.chat([{"role": "system", "content": "You are a robot."}, {"role": "user", "content": text}],
                        sampling, seed, allowed)


@pytest.fixture(scope="session")
def hf(tiny_model):
    return HFBackend(tiny_model, batch_size=4)


def test_tiny_model_loads_offline_and_round_trips_text(hf):
    text = "go grasp target object <apple> (417) in <Kitchen> (2000) — é"
    assert hf.tokenizer.decode(hf.tokenizer(text)["input_ids"]) == text


def test_batched_generation_equals_one_by_one(hf):
    reqs = [chat("goal: Transport 3 apples " * (i + 1)) for i in range(6)]
    batched = [r.text for r in hf.generate(reqs)]
    single = [hf.generate([r])[0].text for r in reqs]
    assert batched == single


def test_seeded_sampling_is_reproducible_and_batch_independent(hf):
    s = Sampling(temperature=1.0, top_p=0.9, max_tokens=8)
    a = hf.generate([chat("hello", s, seed=5), chat("other prompt here", s, seed=9)])
    b = hf.generate([chat("hello", s, seed=5)])
    assert a[0].text == b[0].text
    assert a[0].completion_tokens <= 8 and a[0].finish_reason in ("stop", "length")


def test_allowed_answers_are_scored_not_parsed(hf):
    r = hf.generate([chat("Answer with a letter.", allowed=("A", "B", "C"))])[0]
    assert r.text in ("A", "B", "C") and r.finish_reason == "choice"


def test_cache_hits_and_skips_unseeded_samples(tmp_path):
    calls = []
    inner = ScriptedBackend(lambda r: calls.append(1) or "A")
    cached = CachedBackend(inner, str(tmp_path / "c.sqlite"))
    greedy, sampled = chat("x"), chat("x", Sampling(temperature=0.7))
    cached.generate([greedy, sampled])
    out = cached.generate([greedy, sampled])
    assert out[0].cached and not out[1].cached
    assert len(calls) == 3
    again = CachedBackend(ScriptedBackend(lambda r: "Z"), str(tmp_path / "c.sqlite"))
    assert again.generate([greedy])[0].text == "A"  # persisted on disk


@pytest.fixture()
def server(hf):
    srv = make_server(hf, port=0, model_name="tiny", batch_size=8, batch_wait_ms=5)
    thread = threading.Thread(target=srv.serve_forever, daemon=True)
    thread.start()
    yield srv
    srv.shutdown()
    srv.server_close()


def test_openai_backend_over_http_matches_local(hf, server):
    url = f"http://127.0.0.1:{server.server_address[1]}/v1"
    remote = OpenAIBackend("tiny", [url, url], concurrency=4, timeout=30)
    reqs = [chat(f"obs {i}") for i in range(5)] + [chat("pick", allowed=("A", "B"))]
    got = remote.generate(reqs)
    want = hf.generate(reqs)
    assert [g.text for g in got] == [w.text for w in want]
    assert got[0].prompt_tokens == want[0].prompt_tokens
    assert remote.constraint_violations == 0


def test_openai_backend_gives_up_with_a_backend_error():
    dead = OpenAIBackend("tiny", "http://127.0.0.1:9/v1", timeout=1, max_retries=1, backoff=0.01)
    with pytest.raises(BackendError, match="no answer after 2 tries"):
        dead.generate([chat("hi")])
