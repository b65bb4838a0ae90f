"""Backends: hf (tiny model built here), cache, openai over real HTTP against `agents serve`."""

import dataclasses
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


def test_unseeded_sampling_differs_from_call_to_call(hf):
    """Regression: a request without a seed was always sampled with seed 0 (one text for every call)."""
    s = Sampling(temperature=1.0, top_p=1.0, max_tokens=24)
    texts = {hf.generate([chat("goal: Transport 3 apples", s)])[0].text for _ in range(3)}
    assert len(texts) > 1


def test_allowed_answers_are_scored_not_parsed(hf):
    r = hf.generate([chat("Answer with a letter.", allowed=("A", "B", "C"))])[0]
    assert r.text in ("A", "B", "C") and r.finish_reason == "choice"


def test_allowed_answers_scored_match_an_exhaustive_search(hf):
    """Scoring several requests in shared batches gives each request the answer it gets alone, and that
    answer has the highest summed log-likelihood (checked by hand here)."""
    import torch

    options = ("go to <Kitchen> (2000)", "explore current room <Office> (1000)", "transport objects to the bed")
    reqs = [chat(f"state {i}: what now?", allowed=options[: 2 + i % 2]) for i in range(5)]
    together = [r.text for r in hf.generate(reqs)]
    assert together == [hf.generate([r])[0].text for r in reqs]
    prompt = hf._encode(hf.prompt_text(reqs[1]))
    best = []
    for a in reqs[1].allowed:
        ans = hf.tokenizer(a, add_special_tokens=False)["input_ids"]
        with torch.no_grad():
            logp = torch.log_softmax(hf.model(input_ids=torch.tensor([prompt + ans])).logits[0], -1)
        best.append(sum(float(logp[len(prompt) - 1 + k, t]) for k, t in enumerate(ans)))
    assert together[1] == reqs[1].allowed[max(range(len(best)), key=lambda j: (best[j], -j))]


@pytest.mark.parametrize("share", [True, False])
def test_answers_scored_over_the_prompts_cache_equal_whole_sequences(tiny_model, share):
    """Scoring runs each prompt once and then the prefix tree of its answers' tokens after it: the scores
    equal those of every (prompt, answer) run whole, for answers of one token and of many, answers that
    share a thought or are a prefix of another, prompts of different lengths, with the shared prefix of a
    law planner's batch run once or not."""
    import torch

    from agents.llm import hf as hf_module

    backend = HFBackend(tiny_model, batch_size=3, share_prefix=share)
    head = backend._encode("<|im_start|>system\nYou control one of two household robots working as a team.")
    prompts = [head + backend._encode(f"frame {i * 40}/3000 room" + " <Kitchen>" * i) for i in range(4)]
    answers = ("A", "Prioritize Containers | holding 1 target\nAction: go grasp container <box> (4)",
               "explore current room <Office> (1000)", "Remember Explored Rooms | here part\nAction: go to <Bedroom> (3)",
               "Prioritize Containers | holding 1 target\nAction: explore current room <Office> (1000)",
               "Remember Explored Rooms | here part\nAction: go to <Bedroom>")
    menus = [answers if i == 3 else answers[: 2 + i % 3] for i in range(4)]
    options = [backend._answer_tokens(m, " ") for m in menus]
    assert min(len(o) for opts in options for o in opts) == 1 < max(len(o) for opts in options for o in opts)
    with torch.no_grad():
        decoding = backend._start(prompts, room=0, dynamic=True)
        first = torch.log_softmax(decoding.logits(), -1)
        after = backend._score_after(decoding, first, options, [hf_module._AnswerTree(o) for o in options])
        whole = backend._score_whole(prompts, options)
    for a, w in zip(after, whole):
        torch.testing.assert_close(torch.tensor(a), torch.tensor(w), atol=1e-3, rtol=1e-4)
    tree = hf_module._AnswerTree(options[3])
    assert len(tree.tokens) < sum(len(o) - 1 for o in options[3])  # shared thoughts are fed once
    chosen = backend._choose(prompts, menus, [" "] * 4)
    assert [c for c, _ in chosen] == [answers[max(range(len(w)), key=lambda j: (w[j], -j))] for w in whole]
    assert [n for _, n in chosen] == [len(backend._answer_tokens([c], " ")[0]) for c, _ in chosen]


def test_scoring_takes_the_whole_sequences_where_the_tree_cannot_be_fed(tiny_model, monkeypatch):
    """Eager attention takes the tree's mask as SDPA does; for an attention that takes no 4-D float mask
    (flash kernels) every (prompt, answer) pair runs whole, with the same answers."""
    import types

    from agents.llm import hf as hf_module

    backend = HFBackend(tiny_model, batch_size=4)
    options = ("go to <Kitchen> (2000)", "go to <Office> (1000)", "explore current room <Office> (1000)", "A")
    reqs = [chat(f"state {i}: what now?", allowed=options[: 2 + i % 3]) for i in range(5)]
    sdpa = [r.text for r in backend.generate(reqs)]
    was = backend.model.config._attn_implementation
    backend.model.config._attn_implementation = "eager"
    try:
        assert [r.text for r in backend.generate(reqs)] == sdpa
    finally:
        backend.model.config._attn_implementation = was
    assert not hf_module._takes_float_masks(types.SimpleNamespace(config=types.SimpleNamespace(
        _attn_implementation="flash_attention_2")))
    whole_calls = []
    original = HFBackend._score_whole
    monkeypatch.setattr(hf_module, "_takes_float_masks", lambda model: False)
    monkeypatch.setattr(HFBackend, "_score_whole", lambda self, *a: whole_calls.append(1) or original(self, *a))
    assert [r.text for r in backend.generate(reqs)] == sdpa and whole_calls


def test_greedy_choice_decodes_through_the_answers_prefix_tree(tiny_model):
    import torch

    greedy = HFBackend(tiny_model, batch_size=3, allowed_decoding="greedy")
    options = ("go to <Kitchen> (2000)", "go to <Office> (1000)", "go grasp target object <apple> (7)", "transport")
    reqs = [chat(f"state {i}", allowed=options) for i in range(4)]
    out = greedy.generate(reqs)
    assert all(r.text in options and r.finish_reason == "choice" for r in out)
    assert [r.text for r in out] == [greedy.generate([r])[0].text for r in reqs]
    # By hand for one request: follow the argmax among the tokens that continue some answer.
    prompt = greedy._encode(greedy.prompt_text(reqs[0]))
    toks = {a: greedy.tokenizer(a, add_special_tokens=False)["input_ids"] for a in options}
    alive, done = list(options), []
    while len(alive) > 1:
        with torch.no_grad():
            logits = greedy.model(input_ids=torch.tensor([prompt + done])).logits[0, -1]
        nxt = {toks[a][len(done)] if len(done) < len(toks[a]) else greedy.tokenizer.eos_token_id for a in alive}
        pick = max(nxt, key=lambda t: float(logits[t]))
        alive = [a for a in alive if (toks[a][len(done)] if len(done) < len(toks[a]) else greedy.tokenizer.eos_token_id) == pick]
        done.append(pick)
    assert out[0].text == alive[0]
    # Regression: an answer allowed twice kept both alive past their end, and decoding fed end tokens
    # until the static cache overflowed (BackendError). Now the first of the two is chosen, as ties go.
    for decoding in ("greedy", "sample"):
        twice = HFBackend(tiny_model, batch_size=3, allowed_decoding=decoding)
        doubled = [chat(f"state {i}", allowed=options + (out[i].text,)) for i in range(4)]
        assert [r.text for r in twice.generate(doubled)] == [r.text for r in twice.generate(reqs)]
        assert [r.text for r in twice.generate([chat("x", allowed=("transport", "transport"))])] == ["transport"]
    with pytest.raises(ValueError, match="allowed_decoding must be one of score, greedy, sample, got 'beam'"):
        HFBackend(tiny_model, allowed_decoding="beam")


def _tree_probabilities(backend, prompt, options):
    """By hand: each answer's probability when every step is drawn from the softmax restricted to the
    tokens that continue an answer still alive (what `allowed_decoding: sample` draws at temperature 1)."""
    import torch

    eos = backend.tokenizer.eos_token_id
    toks = {a: backend.tokenizer(a, add_special_tokens=False)["input_ids"] for a in options}
    at = lambda a, k: toks[a][k] if k < len(toks[a]) else eos  # noqa: E731
    probs = {}
    for a in options:
        p, alive, done = 1.0, list(options), []
        while len(alive) > 1:
            with torch.no_grad():
                logits = backend.model(input_ids=torch.tensor([prompt + done])).logits[0, -1]
            nxt = sorted({at(b, len(done)) for b in alive})
            restricted = torch.softmax(logits[torch.tensor(nxt)].double(), -1)
            p *= float(restricted[nxt.index(at(a, len(done)))])
            alive = [b for b in alive if at(b, len(done)) == at(a, len(done))]
            done.append(at(a, len(done)))
        probs[a] = p
    return probs


def test_sampled_choice_draws_from_the_models_distribution_over_the_answers(tiny_model):
    """`allowed_decoding: sample`: answers drawn through the prefix tree follow the model's restricted
    distribution (by hand, above), a seed gives the same answer in any batch, and temperature 0 is greedy."""
    sample = HFBackend(tiny_model, batch_size=64, allowed_decoding="sample")
    greedy = HFBackend(tiny_model, batch_size=64, allowed_decoding="greedy")
    options = ("go to <Kitchen> (2000)", "go to <Office> (1000)", "explore current room <Bedroom> (3000)", "transport")
    warm = Sampling(temperature=1.0, max_tokens=8)
    reqs = [chat("state 0", warm, seed, options) for seed in range(400)]
    out = [r.text for r in sample.generate(reqs)]
    assert set(out) <= set(options) and len(set(out)) > 1
    expected = _tree_probabilities(sample, sample._encode(sample.prompt_text(reqs[0])), options)
    assert abs(sum(expected.values()) - 1) < 1e-9
    for a in options:  # 400 draws: a share's standard error is at most 0.025
        assert abs(out.count(a) / len(out) - expected[a]) < 0.1, (a, out.count(a), expected[a])
    assert [sample.generate([r])[0].text for r in reqs[:5]] == out[:5]
    cold = [chat(f"state {i}", GREEDY, i, options) for i in range(4)]
    assert [r.text for r in sample.generate(cold)] == [r.text for r in greedy.generate(cold)]
    # A thought before the answer: the answer is drawn from the same request's generator.
    think = [Request.chat([{"role": "user", "content": "think, then act"}], warm, seed, options, "Action:")
             for seed in range(8)]
    together = [r.text for r in sample.generate(think)]
    assert together == [sample.generate([r])[0].text for r in think]
    assert all(t.rpartition("Action: ")[2] in options for t in together)


def test_think_then_answer_among_allowed(hf):
    """`answer_after`: a free thought up to the marker, then an allowed answer after it."""
    s = Sampling(temperature=0.0, max_tokens=12)
    r = Request.chat([{"role": "user", "content": "Thought then action."}], s, 0, ("A", "B"), "Action:")
    out = hf.generate([r])[0]
    thought, _, answer = out.text.rpartition("Action: ")
    assert answer in ("A", "B") and out.finish_reason == "choice" and "Action:" not in thought
    with pytest.raises(ValueError, match="answer_after needs allowed answers"):
        Request(answer_after="Action:")


def test_think_then_choose_in_one_decoding_loop(tiny_model):
    """With greedy allowed decoding the thought and the answer share one KV cache; the answer is always
    allowed, a thought that runs out of tokens gets the marker fed, and batching changes nothing."""
    greedy = HFBackend(tiny_model, batch_size=3, allowed_decoding="greedy")
    options = ("go to <Kitchen> (2000)", "go to <Office> (1000)", "explore current room <Bedroom> (3000)")
    reqs = [Request.chat([{"role": "user", "content": f"state {i}: think, then act"}],
                         Sampling(temperature=0.0 if i % 2 else 0.9, max_tokens=2 + i), i, options, "Action:")
            for i in range(5)]
    out = greedy.generate(reqs)
    assert [r.text for r in out] == [greedy.generate([r])[0].text for r in reqs]
    for r, req in zip(out, reqs):
        thought, _, answer = r.text.rpartition("Action: ")
        assert answer in options and r.finish_reason == "choice" and "Action:" not in thought
        assert r.completion_tokens <= req.sampling.max_tokens + 20


def test_shared_prefix_runs_once_and_changes_no_answer(tiny_model):
    """A batch whose prompts share the system prompt and the laws runs that prefix once and repeats its
    cache: thoughts, sampled or greedy, and the answers are those of the whole prompts run apart."""
    from agents.llm import hf as hf_module
    from llawco.analysts import RULE_LAWS
    from llawco.inference import LLawCoPlanner
    from llawco.laws import Law
    from agents.planners import Decision

    greedy = HFBackend(tiny_model, batch_size=4, allowed_decoding="greedy")
    planner = LLawCoPlanner(law_set=[Law(n, t) for n, t in list(RULE_LAWS.values())[:5]], constrained=True,
                            answers="texts")
    options = ("go to <Kitchen> (2000)", "go to <Office> (1000)", "explore current room <Bedroom> (3000)")
    reqs = []
    for i in range(6):
        r = planner.action_request(Decision("ep", 0, i, f"frame {i * 40}/3000\nroom {'<Kitchen> ' * (i + 1)}", i))
        reqs.append(dataclasses.replace(r, sampling=Sampling(temperature=0.0 if i % 2 else 0.9, max_tokens=3 + i),
                                        seed=i, allowed=options, answer_after="Action:"))
    prompts = [greedy._encode(greedy.prompt_text(r)) for r in reqs]
    assert hf_module._shared_prefix(prompts) >= hf_module.MIN_SHARED_PREFIX  # the shared path is taken
    # The next-token logits after the prefix's repeated cache equal those of each whole prompt.
    import torch

    with torch.no_grad():
        logits = greedy._start(prompts, room=4).logits()
        for row, p in enumerate(prompts):
            alone = greedy.model(input_ids=torch.tensor([p])).logits[0, -1]
            torch.testing.assert_close(logits[row], alone, atol=1e-4, rtol=1e-4)
    shared = [(r.text, r.completion_tokens) for r in greedy.generate(reqs)]
    whole = HFBackend(tiny_model, batch_size=4, allowed_decoding="greedy", share_prefix=False)
    assert shared == [(r.text, r.completion_tokens) for r in whole.generate(reqs)]
    assert shared == [(greedy.generate([r])[0].text, greedy.generate([r])[0].completion_tokens) for r in reqs]


@pytest.mark.parametrize("static", [True, False])
@pytest.mark.parametrize("share", [True, False])
def test_decoding_state_gives_the_logits_of_the_whole_sequence(tiny_model, static, share):
    """Every step of a decoding loop (static or dynamic cache, prefix shared or not) gives each row the
    logits its prompt and fed tokens give when run alone: slots, mask columns and positions line up."""
    import torch
    from agents.llm import hf as hf_module

    backend = HFBackend(tiny_model, batch_size=4, share_prefix=share, kv_cache="static" if static else "dynamic")
    head = backend._encode("<|im_start|>system\nYou control one of two household robots working as a team.")
    prompts = [head + backend._encode(f"frame {i * 40}/3000 room" + " <Kitchen>" * i) for i in range(4)]
    assert hf_module._shared_prefix(prompts) >= hf_module.MIN_SHARED_PREFIX
    decoding = backend._start(prompts, room=3)
    assert (decoding.filled is not None) == static
    fed = [[] for _ in prompts]
    with torch.no_grad():
        for step in range(4):
            logits = decoding.logits()
            for row, p in enumerate(prompts):
                alone = backend.model(input_ids=torch.tensor([p + fed[row]])).logits[0, -1]
                torch.testing.assert_close(logits[row], alone, atol=1e-4, rtol=1e-4)
            if step < 3:
                tokens = [int(t) + row for row, t in enumerate(torch.argmax(logits, -1))]
                tokens = [t % backend.model.config.vocab_size for t in tokens]
                for row, t in enumerate(tokens):
                    fed[row].append(t)
                decoding.feed(tokens)
    if static:  # the room it was given is used up: one more token is refused, not written out of bounds
        with pytest.raises(BackendError, match="static cache"):
            decoding.feed([0] * len(prompts))


def test_static_and_dynamic_caches_give_the_same_answers(tiny_model, monkeypatch):
    from agents.llm import hf as hf_module

    options = ("go to <Kitchen> (2000)", "go to <Office> (1000)", "explore current room <Bedroom> (3000)")
    reqs = [Request.chat([{"role": "system", "content": "You control a household robot. " * 4},
                          {"role": "user", "content": f"state {i}: think, then act"}],
                         Sampling(temperature=0.0 if i % 2 else 0.9, max_tokens=2 + i), i, options, "Action:")
            for i in range(5)]
    free = [Request.chat([{"role": "user", "content": f"say {i}"}], Sampling(temperature=0.8, max_tokens=6), i)
            for i in range(3)]

    def answers(**backend_options):
        greedy = HFBackend(tiny_model, batch_size=8, allowed_decoding="greedy", **backend_options)
        return [(r.text, r.completion_tokens) for r in greedy.generate(reqs + free)]

    static = answers()
    assert answers(kv_cache="dynamic") == static
    # A transformers whose StaticCache does not fill in order gets the dynamic cache, and the same answers.
    monkeypatch.setattr(hf_module, "_static_cache_class", lambda: None)
    assert answers() == static
    with pytest.raises(ValueError, match="kv_cache must be static or dynamic, got 'paged'"):
        HFBackend(tiny_model, kv_cache="paged")


def test_a_sliding_window_model_decodes_with_the_dynamic_cache(tiny_model, tmp_path):
    """A model whose layers slide (Mistral here) gets no static cache (its layers keep their own slots):
    its decoding loop runs on the dynamic cache, with the logits of the whole sequence."""
    import torch
    from transformers import AutoTokenizer, MistralConfig, MistralForCausalLM

    tokenizer = AutoTokenizer.from_pretrained(tiny_model)
    config = MistralConfig(vocab_size=len(tokenizer), hidden_size=32, intermediate_size=64, num_hidden_layers=2,
                           num_attention_heads=2, num_key_value_heads=2, sliding_window=8,
                           pad_token_id=tokenizer.pad_token_id, eos_token_id=tokenizer.eos_token_id)
    torch.manual_seed(0)
    folder = tmp_path / "mistral"
    MistralForCausalLM(config).save_pretrained(folder)
    tokenizer.save_pretrained(folder)
    backend = HFBackend(str(folder), batch_size=4)
    prompts = [backend._encode("frame 0/3000 room" + " <Kitchen>" * i) for i in range(1, 4)]
    decoding = backend._start(prompts, room=2)
    assert decoding.filled is None  # the dynamic cache
    with torch.no_grad():
        logits = decoding.logits()
        for row, p in enumerate(prompts):
            alone = backend.model(input_ids=torch.tensor([p])).logits[0, -1]
            torch.testing.assert_close(logits[row], alone, atol=1e-4, rtol=1e-4)


def test_shared_prefix_leaves_every_prompt_a_token_of_its_own():
    from agents.llm.hf import _shared_prefix

    assert _shared_prefix([[1, 2, 3], [1, 2, 3]]) == 2
    assert _shared_prefix([[1, 2, 3, 4], [1, 2, 5], [1, 2, 3]]) == 2
    assert _shared_prefix([[7], [7, 8]]) == 0
    assert _shared_prefix([[1, 2], [3, 4]]) == 0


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
    think = Request.chat([{"role": "user", "content": "think, then pick"}], Sampling(temperature=0.0, max_tokens=6),
                         0, ("go to <Kitchen> (2000)", "explore"), "Action:")
    reqs = [chat(f"obs {i}") for i in range(5)] + [chat("pick", allowed=("A", "B")), think]
    got = remote.generate(reqs)
    want = hf.generate(reqs)
    assert [g.text for g in got] == [w.text for w in want]
    assert got[0].prompt_tokens == want[0].prompt_tokens
    assert remote.constraint_violations == 0


def test_openai_constraint_for_a_thought_then_an_allowed_answer():
    """vLLM gets a regex: any thought, then the marker and one of the allowed answers, escaped."""
    import re

    from agents.llm.openai_backend import _answer_part, _constraint

    r = Request.chat([{"role": "user", "content": "x"}], GREEDY, 0, ("go to <Office> (1000)", "put a (1) into b (2)"),
                     "Action:")
    pattern = _constraint(r)["structured_outputs"]["regex"]
    assert re.fullmatch(pattern, "Thought: Plan First.\nAction: put a (1) into b (2)")
    assert not re.fullmatch(pattern, "Thought: ...\nAction: go to <Office> (9999)")
    assert _answer_part(r, "Thought: t\nAction: go to <Office> (1000)") == "go to <Office> (1000)"
    assert _constraint(chat("x", allowed=("A",)))["guided_choice"] == ["A"] and _constraint(chat("x")) is None


def test_openai_backend_gives_up_with_a_backend_error():
    dead = OpenAIBackend("tiny", "http://127.0.0.1:9/v1", timeout=1, max_retries=1, backoff=0.01)
    with pytest.raises(BackendError, match="no answer after 2 tries"):
        dead.generate([chat("hi")])


def test_a_cache_in_a_missing_folder_is_created(tmp_path):
    backend = CachedBackend(ScriptedBackend(lambda r: "A"), str(tmp_path / "new" / "folder" / "cache.sqlite"))
    assert backend.generate([chat("x")])[0].text == "A"
    (tmp_path / "file").write_text("")
    with pytest.raises(ValueError, match="cannot open it"):
        CachedBackend(ScriptedBackend(lambda r: "A"), str(tmp_path / "file" / "cache.sqlite"))
