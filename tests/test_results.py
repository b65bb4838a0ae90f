"""Results that never lie: unscored episodes stay out of the summary and fail the command; results, law and
ablation files are written atomically; output paths are checked before the run starts."""

import json
import socket

import pytest
import yaml

from agents import cli as agents_cli
from agents.harness import Harness
from agents.llm.base import BackendError
from agents.llm.scripted import ScriptedBackend, first_option
from llawco.laws import Law, load_laws, save_laws

WORLD = {"max_frames": 600, "move_frames": 6}  # the harness tests' world: one compile shared


def _config(tmp_path, episodes=2, **extra):
    cfg = {"name": "partial", "split": "tdw24-test", "episodes": episodes, "batch_size": 2, "style": "compact",
           "agents": [{"planner": "react", "backend": "m"}, {"planner": "heuristic"}], "world": WORLD,
           "output": str(tmp_path / "out"), "sampling": {"temperature": 0.0, "max_tokens": 4}}
    cfg.update(extra)
    return cfg


class FailsOnce:
    """Scripted answers, but call `at` raises a backend error (after the client's retries): with one
    episode per batch, exactly the episode in flight then ends as `backend_error`."""

    name = "fails-once"

    def __init__(self, at: int):
        self.inner, self.at, self.calls = ScriptedBackend(first_option), at, 0

    def generate(self, requests):
        self.calls += 1
        if self.calls == self.at:
            raise BackendError("server gone")
        return self.inner.generate(requests)


def test_backend_errors_are_not_scored_and_the_table_says_scored_of_asked(tmp_path):
    cfg = _config(tmp_path, episodes=4, batch_size=1)
    results = Harness(cfg, {"m": FailsOnce(at=3)}).run(progress=False)
    assert results["asked"] == 4 and results["scored"] == 3 and len(results["unscored"]) == 1
    failed = results["unscored"][0]
    assert results["statuses"]["backend_error"] == 1
    assert results["summary"]["Total"]["transport_rate"]["n"] == 3  # the failed episode is not a zero
    assert "scored 3 of 4 episodes (1 unscored: 1 backend_error" in results["table"]
    md = (tmp_path / "out" / "results.md").read_text()
    assert "| Total | 3 |" in md and "scored 3 of 4" in md
    on_disk = json.loads((tmp_path / "out" / "results.json").read_text())
    assert {e["episode_id"]: e["scored"] for e in on_disk["episodes"]}[failed] is False
    # Finishing the run scores everything.
    again = Harness(cfg, {"m": ScriptedBackend(first_option)}).run(progress=False)
    assert again["scored"] == again["asked"] == 4 and again["unscored"] == []
    assert again["table"].endswith("scored 4 of 4 episodes")


def _dead_url() -> str:
    with socket.socket() as s:  # a port nobody listens on: connections are refused at once
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    return f"http://127.0.0.1:{port}/v1"


def test_agents_eval_exits_3_when_the_server_is_down_unless_allow_partial(tmp_path, capsys):
    cfg = _config(tmp_path, backends={"m": {"type": "openai", "model": "x", "base_urls": [_dead_url()],
                                            "timeout": 2, "max_retries": 0}})
    path = tmp_path / "eval.yaml"
    path.write_text(yaml.safe_dump(cfg))
    assert agents_cli.main(["eval", "--config", str(path), "--quiet"]) == agents_cli.EXIT_PARTIAL == 3
    out = capsys.readouterr()
    assert "scored 0 of 2 episodes (2 unscored: 2 backend_error" in out.out
    assert "Comp." not in out.out  # no score is printed for a run that scored nothing
    assert "2 of 2 episodes are unscored" in out.err and "--allow-partial" in out.err
    results = json.loads((tmp_path / "out" / "results.json").read_text())
    assert results["summary"] == {} and results["scored"] == 0
    assert agents_cli.main(["eval", "--config", str(path), "--quiet", "--allow-partial"]) == 0


def test_agents_eval_checks_its_output_before_running(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    path = tmp_path / "eval.yaml"
    path.write_text(yaml.safe_dump(_config(tmp_path, output=str(tmp_path / "file" / "out"))))
    assert agents_cli.main(["eval", "--config", str(path), "--quiet"]) == 2
    assert "file/out/results.json: cannot create its folder" in capsys.readouterr().err


def test_save_laws_is_atomic(tmp_path):
    path = str(tmp_path / "laws.yaml")
    save_laws(path, [Law("Prioritize Containers", "Fetch a container first.", ("tw1-a",))])
    before = open(path).read()
    with pytest.raises(yaml.YAMLError):  # fails while serialising: the old file must survive whole
        save_laws(path, [Law("Broken", object())])
    assert open(path).read() == before
    assert load_laws(path)[0].provenance == ("tw1-a",)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["laws.yaml"]  # no temporary file left behind


def test_llawco_checks_run_dir_and_ablation_output_before_any_stage(tmp_path):
    from llawco import ablate
    from llawco.pipeline import run, validate_pipeline_config

    (tmp_path / "file").write_text("")
    base = {"traces": str(tmp_path / "traces"), "analyst": {"kind": "rules"},
            "eval": {"config": str(tmp_path / "eval.yaml")}}
    bad_run = validate_pipeline_config({**base, "run_dir": str(tmp_path / "file" / "run")})
    with pytest.raises(ValueError, match=r"file/run/laws\.yaml: cannot create its folder"):
        run(bad_run)  # before collecting: the traces folder does not even exist
    bad_eval = validate_pipeline_config({**base, "run_dir": str(tmp_path / "run"),
                                         "eval_dir": str(tmp_path / "file" / "eval")})
    with pytest.raises(ValueError, match=r"file/eval/results\.json"):
        run(bad_eval)
    bad_ablate = validate_pipeline_config({**base, "run_dir": str(tmp_path / "run"),
                                           "ablate": {"variants": ["full", "no_sft"],
                                                      "output": str(tmp_path / "file" / "abl")}})
    with pytest.raises(ValueError, match=r"file/abl/ablations\.json: cannot create its folder"):
        ablate.run(bad_ablate)
    assert not (tmp_path / "run" / "reasons.jsonl").exists()


def test_ablation_rows_leave_out_unscored_episodes(tmp_path):
    from llawco import ablate

    eps = [{"episode_id": "a", "status": "completed", "transport_rate": 1.0, "success": 1},
           {"episode_id": "b", "status": "backend_error", "transport_rate": 0.0, "success": 0}]
    (tmp_path / "results.json").write_text(json.dumps({"asked": 3, "episodes": eps}))
    rows, asked = ablate._episodes(str(tmp_path))
    assert list(rows) == ["a"] and asked == 3
    summary = ablate.summarize({"full": rows})
    assert summary["full"]["transport_rate"]["mean"] == 1.0
    assert "| Full | 1 of 3 |" in ablate.markdown(summary, {"full": "Full"}, {"full": asked})


def test_atomic_writes_leave_no_temporary_and_the_usual_permissions(tmp_path):
    import os
    import stat

    from jaxworld.files import write_json_atomic, write_text_atomic

    path = tmp_path / "sub" / "page.html"
    write_text_atomic(str(path), "<p>one</p>")
    write_text_atomic(str(path), "<p>two</p>")
    assert path.read_text() == "<p>two</p>" and os.listdir(path.parent) == ["page.html"]
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask  # readable as a plain open() makes it
    write_json_atomic(str(tmp_path / "r.json"), {"a": 0.7})
    assert (tmp_path / "r.json").read_text() == '{\n "a": 0.7\n}'


def test_a_result_made_by_uncommitted_code_says_so(tmp_path):
    """The recorded revision is the commit, with `-dirty` once a tracked file differs from it; untracked
    files (run folders) leave it clean, and outside git there is none."""
    import subprocess

    from agents.results import git_revision

    def git(*args):
        return subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=tmp_path,
                              check=True, capture_output=True, text=True).stdout.strip()

    assert git_revision(str(tmp_path)) is None
    git("init", "-q")
    (tmp_path / "code.py").write_text("x = 1\n")
    git("add", "code.py")
    git("commit", "-q", "-m", "one")
    head = git("rev-parse", "HEAD")
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "out.json").write_text("{}")
    assert git_revision(str(tmp_path)) == head
    (tmp_path / "code.py").write_text("x = 2\n")
    assert git_revision(str(tmp_path)) == head + "-dirty"
