import json
import os

import pytest

from jaxworld import cli

CPU_DEMO = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs", "llawco", "cpu_demo.yaml")


def test_eval_prints_the_table_and_writes_json(tmp_path, capsys):
    out = tmp_path / "r.json"
    # The same shapes as tests/test_agents_jax.py, so the compiled rollout is reused.
    assert cli.main(["eval", "--split", "tdw24-test", "--batch-size", "24", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "| heuristic | Total | 24 |" in text and "| heuristic | Food | 12 |" in text and "Comp." in text
    data = json.loads(out.read_text())
    assert len(data["episodes"]) == 24 and data["summary"]["Total"]["transport_rate"]["n"] == 24


def test_bad_input_is_a_clear_error(capsys):
    assert cli.main(["eval", "--agents", "greedy"]) == 2
    assert "unknown JAX agent 'greedy'" in capsys.readouterr().err
    assert cli.main(["eval", "view_radius=-3"]) == 2
    assert "view_radius must be an integer in [0, 64]" in capsys.readouterr().err
    assert cli.main(["eval", "view_radus=3"]) == 2
    assert "world.view_radus: unknown world parameter; allowed: num_agents" in capsys.readouterr().err
    assert cli.main(["eval", "move_frames=abc"]) == 2
    assert "world.move_frames: must be an integer (got 'abc')" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        cli.main(["eval", "--batch-size", "-3"])
    assert e.value.code == 2 and "--batch-size: must be an integer >= 1, got -3" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        cli.main(["eval", "--episodes", "0"])
    assert e.value.code == 2


def test_every_cli_has_version_and_debug(capsys):
    from agents.cli import main as agents_main
    from llawco.cli import main as llawco_main

    for main in (cli.main, agents_main, llawco_main):
        with pytest.raises(SystemExit) as e:
            main(["--version"])
        assert e.value.code == 0 and "0.1.0" in capsys.readouterr().out
    assert agents_main(["eval", "--config", "no/such.yaml"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == "error: no/such.yaml: no such config file"  # one line, no traceback
    with pytest.raises(ValueError, match="no such config file"):
        agents_main(["eval", "--config", "no/such.yaml", "--debug"])


def test_config_files_fail_in_one_line(tmp_path, capsys):
    from agents.cli import main as agents_main

    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    assert agents_main(["eval", "--config", str(bad)]) == 2
    assert "bad.yaml: not valid YAML (line 2" in capsys.readouterr().err
    bad.write_text("- a list\n")
    assert agents_main(["eval", "--config", str(bad)]) == 2
    assert "a config must be a mapping" in capsys.readouterr().err
    bad.write_text("batch_size: 0\n")
    assert agents_main(["eval", "--config", str(bad)]) == 2
    assert "bad.yaml: batch_size: Input should be greater than or equal to 1 (got 0)" in capsys.readouterr().err
    good = tmp_path / "good.yaml"
    good.write_text("agents: [{planner: heuristic}]\n")
    assert agents_main(["eval", "--config", str(good), "episodes=abc"]) == 2
    assert "episodes: Input should be a valid integer" in capsys.readouterr().err
    assert agents_main(["eval", "--config", str(good), "episods=3"]) == 2
    assert "episods: unknown key" in capsys.readouterr().err


def test_show_and_ids(capsys):
    assert cli.main(["ids", "tdw24-test", "--count", "2"]) == 0
    ids = capsys.readouterr().out.split()
    assert len(ids) == 2
    assert cli.main(["show", ids[0]]) == 0
    text = capsys.readouterr().out
    assert "<Bedroom>" in text and "=" in text


def test_llawco_cli_takes_overrides_after_the_config(capsys):
    """Regression: `llawco laws --config X k=3` was refused by argparse (overrides after an option)."""
    from llawco.cli import main

    assert main(["laws", "--config", CPU_DEMO, "k=0"]) == 2
    assert "cpu_demo.yaml: k: Input should be greater than 0 (got 0)" in capsys.readouterr().err
    assert main(["ablate", "--config", CPU_DEMO, "ablate.variants=[w/o all]"]) == 2
    assert "ablate.variants.0: Input should be 'population', 'base', 'full', 'no_sft'" in capsys.readouterr().err


def test_the_compilation_cache_is_on_by_default_and_can_be_moved_or_turned_off(tmp_path, monkeypatch):
    import subprocess
    import sys

    from jaxworld import compile_cache

    monkeypatch.setenv("JAXWORLD_COMPILE_CACHE", "off")
    assert compile_cache.cache_dir() is None
    monkeypatch.setenv("JAXWORLD_COMPILE_CACHE", str(tmp_path / "c"))
    assert compile_cache.cache_dir() == str(tmp_path / "c")
    monkeypatch.delenv("JAXWORLD_COMPILE_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert compile_cache.cache_dir() == str(tmp_path / "xdg" / "jaxworld" / "jax")
    # A command line run fills the cache (in a fresh process: the suite's own has it off).
    env = {**os.environ, "JAXWORLD_COMPILE_CACHE": str(tmp_path / "run")}
    out = subprocess.run([sys.executable, "-m", "jaxworld.cli", "show", episode_ids(1)[0]], env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert any((tmp_path / "run").iterdir())


def episode_ids(n):
    from jaxworld import episodes

    return episodes.split_ids("tdw24-test", n)


def test_llawco_exits_3_when_evaluation_episodes_are_unscored(monkeypatch, capsys):
    """As `agents eval`: a run whose evaluation left episodes unscored (backend errors) does not exit 0."""
    import llawco.pipeline
    from llawco.cli import main

    monkeypatch.setattr(llawco.pipeline, "run", lambda cfg, stages=None: {"eval": "table", "unscored": 2})
    assert main(["eval", "--config", CPU_DEMO]) == 3
    assert "2 evaluation episodes are unscored (exit 3" in capsys.readouterr().err
    assert main(["eval", "--config", CPU_DEMO, "--allow-partial"]) == 0
    monkeypatch.setattr(llawco.pipeline, "run", lambda cfg, stages=None: {"eval": "table", "unscored": 0})
    assert main(["eval", "--config", CPU_DEMO]) == 0


def test_ablate_check_passes_on_any_committed_cpus_table_and_diffs_against_this_cpus(
        tmp_path, monkeypatch, capsys):
    """Training is deterministic on one kind of CPU only: CI moved to another CPU and the one committed quick
    table failed there. `--check` takes a table per kind of CPU; a failure diffs against this CPU's."""
    import agents.results
    import llawco.ablate
    import llawco.pipeline
    from llawco.ablate import report_markdown
    from llawco.cli import main, made_on

    here = {"arch": "x86_64", "cpus": 2, "cpu": "CPU A", "vector": "avx2 avx512f"}
    there = {"arch": "x86_64", "cpus": 2, "cpu": "CPU B", "vector": "avx2"}
    monkeypatch.setattr(agents.results, "machine", lambda: here)
    row = "| Variant | n |\n|---|---|\n| Full | {} |"
    a, b, old = tmp_path / "a.md", tmp_path / "b.md", tmp_path / "old.md"
    a.write_text(report_markdown("q", row.format(1), {}, "rev", "hash", here))
    b.write_text(report_markdown("q", row.format(2), {}, "rev", "hash", there))
    old.write_text(report_markdown("q", row.format(3), {}, "rev", "hash"))
    assert made_on(a.read_text()) == "CPU A (x86_64; avx2 avx512f), 2 CPUs"
    assert made_on(old.read_text()) is None
    monkeypatch.setattr(llawco.pipeline, "run", lambda cfg, stages=None: {})
    checks = ["--check", str(b), "--check", str(a), "--check", str(old)]
    for n, path, cpu in ((1, a, "CPU A"), (2, b, "CPU B"), (3, old, "an unrecorded CPU")):
        monkeypatch.setattr(llawco.ablate, "run", lambda cfg, n=n: {"table": row.format(n)})
        assert main(["ablate", "--config", CPU_DEMO, *checks]) == 0
        assert f"equals {path} (made on {cpu}" in capsys.readouterr().out
    monkeypatch.setattr(llawco.ablate, "run", lambda cfg: {"table": row.format(4)})
    assert main(["ablate", "--config", CPU_DEMO, *checks]) == 1
    err = capsys.readouterr().err
    assert f"the table differs from {a}" in err  # this CPU's table, though b came first
    assert "-| Full | 1 |" in err and "+| Full | 4 |" in err
    assert "this run was made on CPU A (x86_64; avx2 avx512f), 2 CPUs" in err and f"{old}: an unrecorded CPU" in err
    ran = []
    monkeypatch.setattr(llawco.pipeline, "run", lambda cfg, stages=None: ran.append(1) or {})
    assert main(["ablate", "--config", CPU_DEMO, "--check", str(tmp_path / "gone.md")]) == 2
    assert capsys.readouterr().err.strip() == f"error: --check: {tmp_path / 'gone.md'} is not a file (give a committed ablations.md)"
    assert not ran  # refused before any work
