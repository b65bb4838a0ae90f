"""Shared fixtures. Two host CPU devices, so that sharding is exercised by every batched test.

XLA's backend optimisations are off in tests: compiling dominates the suite's time, the programs run
long enough either way, and integer dynamics give the same bits at any optimisation level (the golden
trajectory test checks that).
"""

import os

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2 --xla_backend_optimization_level=0")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("JAXWORLD_COMPILE_CACHE", "off")  # tests compile afresh and write nothing to ~/.cache
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")

import functools  # noqa: E402

import jax  # noqa: E402
import pytest  # noqa: E402

from jaxworld import dynamics, episodes  # noqa: E402
from jaxworld import types as T  # noqa: E402

PARAMS = T.Params()


@pytest.fixture(scope="session")
def params():
    return PARAMS


@pytest.fixture(autouse=True, scope="module")
def _free_compiled_programs():
    """Drop the compiled programs after each test file. XLA:CPU maps the code of every executable it
    keeps; over the whole suite in one process they exceeded the kernel's limit of memory maps
    (vm.max_map_count, 65530 by default) and the compiler crashed at a random test."""
    yield
    jax.clear_caches()


@functools.lru_cache(maxsize=None)
def jitted(params: T.Params = PARAMS):
    """Compiled single-episode functions, shared by all tests (compiling is the slow part)."""
    return {
        "reset": jax.jit(lambda spec: dynamics.reset(spec, params)),
        "step_until_decision": jax.jit(lambda s, a: dynamics.step_until_decision(s, a, params)),
        "frame_step": jax.jit(lambda s: dynamics.frame_step(s, params)),
        "apply": jax.jit(lambda s, a, m: dynamics.apply_actions(s, a, m, params)),
    }


@pytest.fixture(scope="session")
def world():
    return jitted()


def one_spec(eid: str):
    return jax.tree.map(lambda x: x[0], episodes.specs([eid]))


@pytest.fixture(scope="session")
def test_ids():
    return episodes.split_ids("test", 24)


@pytest.fixture(scope="session")
def tiny_model(tmp_path_factory):
    """A tiny Llama model and tokenizer trained on world text, saved with save_pretrained."""
    from agents.tiny_model import make_tiny_model

    return make_tiny_model(str(tmp_path_factory.mktemp("tiny-model")), episodes=8, rounds=12, vocab_size=1024,
                           hidden=64, layers=2)


@pytest.fixture(scope="session")
def tiny_tokenizer(tiny_model):
    """The tiny model's tokenizer, loaded once (tests that only tokenize share it)."""
    from transformers import AutoTokenizer

    return AutoTokenizer.from_pretrained(tiny_model)


@pytest.fixture(scope="session")
def explore_status_traces(tmp_path_factory):
    """Two heuristic episodes traced with the explore option's status in every menu: the run's config (the
    traces are in its `output`)."""
    from agents.harness import Harness

    cfg = {"name": "collect", "split": "tdw24-train", "episodes": 2, "batch_size": 2, "style": "compact",
           "agents": [{"planner": "heuristic"}, {"planner": "heuristic"}], "trace_jax_prompts": True,
           "world": {"max_frames": 400, "move_frames": 6},
           "output": str(tmp_path_factory.mktemp("explore-status") / "traces"), "explore_status": True}
    Harness(cfg, {}).run(progress=False)
    return cfg
