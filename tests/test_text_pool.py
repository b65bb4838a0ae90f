"""The render worker: the same prompts as rendering in this process, and clear errors when it fails."""

import jax
import numpy as np
import pytest

from conftest import PARAMS, one_spec
from jaxworld import dynamics, episodes
from jaxworld import types as T
from jaxworld.text import host as H
from jaxworld.text import render as R
from jaxworld.text.menu import build_menu, build_menu_with_lines, menu_lines
from jaxworld.text.pool import RenderPool
from jaxworld.text.round import render_round
from test_text import _advance


@pytest.fixture(scope="module")
def pool():
    with RenderPool(min_pairs=1) as p:  # these batches are small: the worker takes every round
        yield p


@pytest.fixture(scope="module")
def states(world):
    specs = episodes.specs(episodes.split_ids("test", 8))
    out = [_advance()(specs, n) for n in (0, 5, 40)]
    # A batch where every agent has sent a message, so that the dialogue (and the message bytes) are read.
    act = dynamics.make_action(PARAMS, T.Skill.SEND_MESSAGE, text="I take <Kitchen> (2000); you go")
    acts = jax.tree.map(lambda x: np.broadcast_to(x, (8,) + x.shape), act)
    out.append(jax.vmap(lambda s, a: dynamics.step_until_decision(s, a, PARAMS))(out[1], acts))
    return out


def _same(a, b):
    assert [(p.episode, p.agent) for p in a] == [(p.episode, p.agent) for p in b]
    assert [p.menu for p in a] == [p.menu for p in b]
    assert [p.text for p in a] == [p.text for p in b]


@pytest.mark.parametrize("share", [1.0, 0.5, 0.25])
@pytest.mark.parametrize("style", R.STYLES)
def test_pool_prompts_equal_rendering_here(pool, states, share, style):
    assert H.HostBatch(states[-1], PARAMS).arrays["msg_count"].all()
    pool.share = share
    for s in states:
        for allow, messages in ((True, None), (False, None), (True, {(1, 0): "meet me at the bed"})):
            host, here = render_round(s, PARAMS, style, allow, messages)
            assert here, "a round without deciding agents tests nothing"
            for p in here:  # the round's own path (menu lines from its blocks) says what render says
                ep = host.episode(p.episode)
                menu = build_menu(ep, p.agent, allow, (messages or {}).get((p.episode, p.agent)))
                assert (p.menu, p.text) == (menu, R.render(ep, p.agent, PARAMS, menu, style))
            _same(here, render_round(s, PARAMS, style, allow, messages, pool=pool)[1])
    assert "I take <Kitchen> (2000); you go" in here[0].text


def test_pool_errors_name_what_is_wrong(pool, states):
    arrays = H.HostBatch(states[0], PARAMS).arrays
    with pytest.raises(ValueError, match="allowed: full, compact"):
        pool.submit(arrays, PARAMS, [(0, 0)], "fancy")
    with pytest.raises(RuntimeError, match="no round in flight"):
        pool.collect()
    pool.submit(arrays, PARAMS, [(0, 0)], "full")
    with pytest.raises(RuntimeError, match="already has a round in flight"):
        pool.submit(arrays, PARAMS, [(0, 0)], "full")
    assert pool.collect()[0] == R.render_body(H.HostBatch(states[0], PARAMS).episode(0), 0, PARAMS, "full")
    with pytest.raises(ValueError, match="share must be a number in \\[0, 1\\]"):
        RenderPool(share=1.5)
    for bad in (7, True, "0.5"):
        with pytest.raises(ValueError, match="share must be a number in \\[0, 1\\]"):
            pool.share = bad
    pool.share = np.float32(0.5)
    pool.submit(arrays, PARAMS, [], "full")  # a round without prompts
    assert pool.collect() == []
    # A failure inside the worker comes back with its traceback, and the worker goes on.
    bad = dict(arrays, hist_count=arrays["hist_count"][:, :1])
    pool.submit(bad, PARAMS, [(0, 1)], "full")
    with pytest.raises(RuntimeError, match="render worker failed:\n.*Traceback"):
        pool.collect()
    pool.submit(arrays, PARAMS, [(0, 1)], "compact")
    assert pool.collect()[0].startswith("goal: Transport")


def test_a_dead_worker_is_reported_and_the_pool_closed(states):
    arrays = H.HostBatch(states[0], PARAMS).arrays
    p = RenderPool()
    p._proc.kill()
    p._proc.wait()
    with pytest.raises(RuntimeError, match="render worker is gone"):
        p.submit(arrays, PARAMS, [(0, 0)], "full")
        p.collect()
    assert p.closed
    with pytest.raises(RuntimeError, match="closed"):
        p.submit(arrays, PARAMS, [(0, 0)], "full")
    p.close()  # idempotent


def test_menu_lines_are_the_lines_of_the_menu(states):
    for s in states:
        hb = H.HostBatch(s, PARAMS)
        for e in range(hb.size):
            for a in range(PARAMS.num_agents):
                for allow, message in ((True, None), (False, None), (True, "hi")):
                    menu, lines = build_menu_with_lines(hb.episode(e), a, allow, message)
                    assert menu == build_menu(hb.episode(e), a, allow, message)
                    assert lines == "\n".join(o.line() for o in menu) == menu_lines(menu)
                    body = R.render_body(hb.episode(e), a, PARAMS, "full")
                    assert R.render(hb.episode(e), a, PARAMS, menu, "full") == body + "\n" + lines


def test_a_failed_round_leaves_the_pool_ready(pool, states, monkeypatch):
    import jaxworld.text.round as round_module

    def fail(*args, **kwargs):
        raise KeyError("a menu failed")

    pool.share = 0.5
    monkeypatch.setattr(round_module, "build_menu_with_lines", fail)
    with pytest.raises(KeyError, match="a menu failed"):
        render_round(states[0], PARAMS, pool=pool)
    monkeypatch.undo()
    _same(render_round(states[0], PARAMS)[1], render_round(states[0], PARAMS, pool=pool)[1])
    assert not pool.closed


def test_params_can_change_between_rounds(pool, states):
    """The worker keeps the params it was sent last; a round with other params sends them again."""
    pool.share = 1.0
    other = T.Params(max_frames=1234, message_capacity=PARAMS.message_capacity)
    for params in (PARAMS, other, other, PARAMS):
        here = render_round(states[1], params, "full")[1]
        _same(here, render_round(states[1], params, "full", pool=pool)[1])
        assert f"of {params.max_frames} frames have passed" in here[0].text


def test_small_rounds_are_written_here(states):
    with RenderPool(share=0.5, min_pairs=64) as p:
        assert p.split(100) == 0 and p.split(128) == 64
        _same(render_round(states[0], PARAMS)[1], render_round(states[0], PARAMS, pool=p)[1])
        assert not p._started  # nothing was sent


def test_closing_with_a_round_in_flight_returns_at_once(states):
    import time

    arrays = H.HostBatch(states[2], PARAMS).arrays
    p = RenderPool()
    p.submit(arrays, PARAMS, [(e, a) for e in range(8) for a in range(2)], "full")
    t0 = time.monotonic()
    p.close()
    assert p.closed and time.monotonic() - t0 < 5
    assert p._proc.returncode == 0  # it stopped cleanly, not on a broken pipe


def test_a_worker_with_another_jaxworld_is_refused(states, monkeypatch):
    import jaxworld

    monkeypatch.setattr(jaxworld, "__file__", "/elsewhere/jaxworld/__init__.py")
    p = RenderPool()
    with pytest.raises(RuntimeError, match="imported jaxworld from"):
        p.submit(H.HostBatch(states[0], PARAMS).arrays, PARAMS, [(0, 0)], "full")
    assert p.closed


def test_only_the_named_rows_are_sent_in_any_order(pool, states):
    """Unsorted pairs, one episode twice, gaps between rows: each body is the one its pair names."""
    hb = H.HostBatch(states[2], PARAMS)
    pairs = [(6, 1), (2, 0), (6, 0), (0, 1), (2, 0)]
    pool.submit(hb.arrays, PARAMS, pairs, "compact")
    assert pool.collect() == [R.render_body(hb.episode(e), a, PARAMS, "compact") for e, a in pairs]


def test_a_hung_worker_is_given_up_after_the_timeout(states):
    import os
    import signal
    import time

    arrays = H.HostBatch(states[0], PARAMS).arrays
    with RenderPool(timeout=1.0) as p:
        p.submit(arrays, PARAMS, [(0, 0)], "full")
        assert p.collect()  # started and answering
        os.kill(p._proc.pid, signal.SIGSTOP)
        p.submit(arrays, PARAMS, [(0, 0)], "full")
        t0 = time.monotonic()
        with pytest.raises(RuntimeError, match="did not answer in time"):
            p.collect()
        assert time.monotonic() - t0 < 4 and p.closed
    with pytest.raises(ValueError, match="timeout must be a number of seconds > 0"):
        RenderPool(timeout=0)
    with pytest.raises(ValueError, match="min_pairs must be an int"):
        RenderPool(min_pairs=1.5)


def test_an_interrupted_wait_does_not_hand_its_answer_to_the_next_round(pool, states, monkeypatch):
    import time

    pool.share = 1.0
    s = states[1]
    real = time.monotonic
    calls = []

    def interrupt_once():
        if not calls:
            calls.append(1)
            raise KeyboardInterrupt
        return real()

    host = H.HostBatch(states[2], PARAMS)
    pool.submit(host.arrays, PARAMS, [(0, 0), (1, 1)], "full")
    monkeypatch.setattr(time, "monotonic", interrupt_once)
    with pytest.raises(KeyboardInterrupt):
        pool.collect()
    monkeypatch.undo()
    # Still in flight (the caller must drop it), never handed to the next round as its answer.
    with pytest.raises(RuntimeError, match="already has a round in flight"):
        render_round(s, PARAMS, "full", pool=pool)
    pool.discard()
    _same(render_round(s, PARAMS, "full")[1], render_round(s, PARAMS, "full", pool=pool)[1])
    # An answer left in the stream (as a wait cut short between sending and receiving would leave it) is
    # recognised by its job and skipped.
    pool.submit(host.arrays, PARAMS, [(0, 0), (1, 1)], "full")
    pool._pending = False
    pool.submit(host.arrays, PARAMS, [(3, 1)], "compact")
    assert pool.collect() == [R.render_body(host.episode(3), 1, PARAMS, "compact")]


def test_the_worker_ignores_a_jaxworld_in_its_working_directory(tmp_path, monkeypatch, states):
    fake = tmp_path / "jaxworld"
    (fake / "text").mkdir(parents=True)
    (fake / "__init__.py").write_text("raise SystemExit('the wrong jaxworld')\n")
    (fake / "text" / "__init__.py").write_text("")
    monkeypatch.chdir(tmp_path)
    with RenderPool(min_pairs=1) as p:
        _same(render_round(states[1], PARAMS)[1], render_round(states[1], PARAMS, pool=p)[1])
