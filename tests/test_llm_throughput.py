"""benchmarks/llm_throughput.py runs its tiny shape on the CPU: decisions/s, tokens/s, the projection."""

import importlib.util
import json
import pathlib

SCRIPT = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "llm_throughput.py"


def test_llm_throughput_tiny_shape_writes_its_table_and_json(tmp_path, capsys):
    spec = importlib.util.spec_from_file_location("llm_throughput", SCRIPT)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    out = tmp_path / "r.json"
    result = bench.main(["--shape", "tiny", "--batches", "1,4", "--max-tokens", "4", "--repeats", "1",
                         "--vllm", "off", "--decisions-per-episode", "100", "--json", str(out)])
    saved = json.loads(out.read_text())
    assert saved == json.loads(json.dumps(result))
    assert [(r["backend"], r["batch"]) for r in saved["rows"]] == [("hf", 1), ("hf", 4)]
    assert all(r["decisions_per_s"] > 0 and 0 < r["new_tokens"] <= 4 and r["prompt_tokens"] > 100 for r in saved["rows"])
    best = max(r["decisions_per_s"] for r in saved["rows"])
    assert abs(saved["projected_1000_episodes_s"] - 1000 * 100 / best) < 1e-6
    assert "| hf | 4 |" in capsys.readouterr().out


def test_law_planner_throughput_writes_its_table_and_json(tmp_path, capsys):
    script = SCRIPT.parent / "law_planner_throughput.py"
    spec = importlib.util.spec_from_file_location("law_planner_throughput", script)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    out = tmp_path / "law.json"
    assert bench.main(["--batches", "2,4", "--max-tokens", "4", "--repeats", "1", "--json", str(out)]) == 0
    saved = json.loads(out.read_text())
    assert [r["batch"] for r in saved["rows"]] == [2, 4]
    # A law prompt: five laws and a compact observation; the action is scored on the menu after the thought.
    assert all(r["decisions_per_s"] > 0 and r["prompt_tokens"] > 200 for r in saved["rows"])
    # Side by side: the system prompt and laws run once and shared, and the whole prompts.
    assert all(r["shared_tokens"] > 100 and r["whole_decisions_per_s"] > 0 for r in saved["rows"])
    assert all(r["dynamic_decisions_per_s"] > 0 and r["static_ratio"] > 0 for r in saved["rows"])  # and a dynamic cache
    assert saved["goal"] == {"batch": 64, "decisions_per_s": 50}
    assert "| 4 |" in capsys.readouterr().out


def test_law_planner_benchmark_sends_the_study_requests():
    """Each request is the study's: a thought, then the action decoded among the menu's options and the
    planner's fixed messages (without them an open message made every request free text, and the
    benchmark timed another decoding path than the study's)."""
    script = SCRIPT.parent / "law_planner_throughput.py"
    spec = importlib.util.spec_from_file_location("law_planner_throughput", script)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    requests = bench.law_requests(6, max_tokens=24)
    messages = bench.study_planner_options()["messages"]
    assert messages
    for r in requests:
        assert r.answer_after == "Action:" and r.allowed and r.sampling.max_tokens == 24
        assert all(any(a.endswith(m) for a in r.allowed) for m in messages)
