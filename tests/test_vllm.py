"""A real vLLM as a test component: the openai backend's evaluation with constrained choice, the law
adapter served with `--lora-modules NAME=PATH` and answered by its name, and adapters loaded at run time
(`llawco.pipeline.register_adapter`).

vLLM lives in its own virtualenv (scripts/vllm_venv.sh, which .ci/run calls; `.venv-vllm` by default or
$VLLM_VENV); the tests are skipped, saying so, where it is absent. One server serves every test of the
module (it is up in about a minute on 2 cores)."""

import json
import os
import pathlib
import shutil
import signal
import socket
import subprocess
import time
import urllib.error
import urllib.request

import pytest

from agents.harness import Harness
from agents.llm.base import BackendError, Request, Sampling
from agents.llm.openai_backend import OpenAIBackend

ROOT = pathlib.Path(__file__).resolve().parents[1]
VENV = pathlib.Path(os.environ.get("VLLM_VENV", ROOT / ".venv-vllm"))
PYTHON = VENV / "bin" / "python"
START_TIMEOUT = 600  # seconds; ~60 s on an idle 2-core machine

pytestmark = [
    pytest.mark.vllm,
    pytest.mark.skipif(not PYTHON.exists(), reason=f"no vLLM virtualenv at {VENV}: make it with scripts/vllm_venv.sh"),
]

ROW = {"messages": [{"role": "user", "content": "goal: go"},
                    {"role": "assistant", "content": "Thought: Law X says so.\nAction: A"}]}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _get(url: str, timeout: float = 5.0):
    with urllib.request.urlopen(url, timeout=timeout) as r:
        return r.status, r.read()


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """A vLLM server on loopback: the base is the law adapter's own base (a tiny Llama whose final norm was
    trained beside the LoRA and written into it), the law adapter served as `law`, runtime LoRA updates on.
    Yields {"url", "base", "law", "tuned", "original"}."""
    from agents.tiny_model import make_tiny_model
    from llawco.sft import SFTConfig, served_base, train

    root = tmp_path_factory.mktemp("vllm")
    # Head size 32: vLLM's CPU attention has no kernel for the conftest model's 16.
    original = make_tiny_model(str(root / "model"), episodes=8, rounds=12, vocab_size=1024, hidden=128, layers=2)
    data = root / "sft.jsonl"
    data.write_text("\n".join(json.dumps(ROW) for _ in range(8)) + "\n")
    law = train(SFTConfig(model=original, data=str(data), output=str(root / "law"), max_steps=3, batch_size=4,
                          learning_rate=1e-2, modules_to_save=("norm",)))
    base = served_base(str(root / "law"))
    assert base is not None
    # A second adapter on the same base, loaded only at run time (an SFT cache folder: <cache>/<key>/adapter).
    tuned = str(root / "sft-cache" / "k1")
    train(SFTConfig(model=base, data=str(data), output=tuned, max_steps=2, batch_size=4, learning_rate=1e-2))
    port = _free_port()
    cmd = [str(PYTHON), "-m", "vllm.entrypoints.openai.api_server", "--model", base, "--served-model-name", "tiny",
           "--gpu-memory-utilization", "0.1", "--max-model-len", "2048", "--host", "127.0.0.1", "--port", str(port),
           "--enable-lora", "--max-lora-rank", "8", "--lora-modules", f"law={law}"]
    env = {**os.environ, "VLLM_ALLOW_RUNTIME_LORA_UPDATING": "True", "HF_HUB_OFFLINE": "1"}
    log_path = root / "server.log"
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + START_TIMEOUT
        while True:
            if proc.poll() is not None:
                tail = log_path.read_text(errors="replace")[-3000:]
                pytest.fail(f"vLLM exited with {proc.returncode} before it was up:\n{tail}")
            try:
                if _get(url + "/health")[0] == 200:
                    break
            except (urllib.error.URLError, ConnectionError, OSError):
                pass
            if time.monotonic() > deadline:
                pytest.fail(f"vLLM was not up after {START_TIMEOUT} s; log: {log_path}")
            time.sleep(2)
        yield {"url": url + "/v1", "base": base, "law": law, "tuned": tuned, "original": original}
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)


def _config(tmp_path, **extra):
    cfg = {"name": "vllm", "split": "tdw24-test", "episodes": 2, "batch_size": 2, "style": "compact",
           "agents": [{"planner": "react", "backend": "m", "options": {"constrained": True}}, {"planner": "heuristic"}],
           "world": {"max_frames": 600, "move_frames": 6}, "output": str(tmp_path / "eval"),
           "sampling": {"temperature": 0.0, "max_tokens": 4}}
    cfg.update(extra)
    return cfg


def test_openai_backend_eval_against_vllm_with_constrained_choice(served, tmp_path):
    backend = OpenAIBackend("tiny", served["url"], timeout=60, max_retries=1)
    results = Harness(_config(tmp_path), {"m": backend}).run(progress=False)
    assert results["scored"] == results["asked"] == 2 and results["statuses"]["backend_error"] == 0
    assert results["summary"]["Total"]["llm_calls"]["mean"] > 0
    # vLLM's `choice` kept every answer on the menu: nothing to re-ask, nothing the server ignored.
    assert results["summary"]["Total"]["parse_failures"]["mean"] == 0.0
    assert backend.constraint_violations == 0


def test_law_adapter_is_served_by_its_name(served):
    models = {m["id"]: m for m in json.loads(_get(served["url"] + "/models")[1])["data"]}
    assert models["law"]["parent"] == "tiny" and models["tiny"]["root"] == served["base"]
    law = OpenAIBackend("law", served["url"], timeout=60, max_retries=0)
    ask = Request.chat([{"role": "user", "content": "goal: go"}], Sampling(temperature=0.0, max_tokens=16),
                       allowed=("Action: A", "Action: B"))
    [answer] = law.generate([ask])
    assert answer.text in ("Action: A", "Action: B") and law.constraint_violations == 0
    with pytest.raises(BackendError, match="refused"):  # a name the server does not have: 404, not a retry
        OpenAIBackend("no-such-adapter", served["url"], timeout=60, max_retries=0).generate([ask])


def test_adapters_load_at_run_time_and_a_foreign_one_is_refused(served, tmp_path):
    from llawco.pipeline import adapter_name, register_adapter

    name = register_adapter(served["url"], served["tuned"])
    assert name == adapter_name(served["tuned"]) == "llawco-k1"
    assert register_adapter(served["url"], served["tuned"]) == name  # already loaded: fine
    models = {m["id"]: m for m in json.loads(_get(served["url"] + "/models")[1])["data"]}
    assert models[name]["parent"] == "tiny"
    [answer] = OpenAIBackend(name, served["url"], timeout=60).generate(
        [Request.chat([{"role": "user", "content": "goal: go"}], Sampling(temperature=0.0, max_tokens=3))])
    assert answer.completion_tokens > 0
    # An adapter trained for another base (the model before its norm was trained) is refused, naming both.
    foreign = tmp_path / "k2"
    shutil.copytree(served["tuned"], foreign)
    cfg_path = foreign / "adapter" / "adapter_config.json"
    cfg = json.loads(cfg_path.read_text())
    cfg["base_model_name_or_path"] = served["original"]
    cfg_path.write_text(json.dumps(cfg))
    with pytest.raises(ValueError, match="trained for base model .*model'.*not for .*base'"):
        register_adapter(served["url"], str(foreign))
