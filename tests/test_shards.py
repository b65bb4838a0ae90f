"""Shards: `agents eval --shard I/N` splits a run's episodes deterministically, `agents merge` joins the
shards' folders into the results of one run."""

import json

import pytest
import yaml

from agents import cli
from agents.harness import Harness
from agents.shards import merge, parse_shard, shard_folder
from agents.llm.scripted import ScriptedBackend
from jaxworld.trace import read_records
from test_harness import config, smart


def results_without_where(folder):
    """results.json less what says where and when it was written (the output folder, the revision)."""
    r = json.loads((folder / "results.json").read_text())
    r["config"].pop("output")
    r.pop("git_revision")
    return r


def test_shards_partition_the_episodes_in_order(tmp_path):
    cfg = config(tmp_path, "react", episodes=10)
    whole = Harness(cfg, {"m": ScriptedBackend(smart)}).episode_ids()
    parts = [Harness(cfg, {"m": ScriptedBackend(smart)}, shard=(i, 3)).episode_ids() for i in range(3)]
    assert sorted(sum(parts, [])) == sorted(whole) and sum(map(len, parts)) == len(whole)
    assert [len(p) for p in parts] == [4, 3, 3]
    assert parts[1] == whole[1::3]  # the same config always gives the same shards
    assert parse_shard("2/4") == (2, 4)
    for bad in ("4/4", "-1/4", "1/0", "a/b", "1", "1/2/3"):
        with pytest.raises(ValueError, match=r"shard|--shard"):
            parse_shard(bad)
    with pytest.raises(ValueError, match=r"index i in \[0, n - 1\]"):
        Harness(cfg, {"m": ScriptedBackend(smart)}, shard=(3, 3))


def test_three_shards_merged_equal_a_single_run(tmp_path, capsys):
    single = config(tmp_path / "single", "coela", episodes=5)
    Harness(single, {"m": ScriptedBackend(smart)}).run(progress=False)
    run = tmp_path / "sharded"
    folders = []
    for i in range(3):
        cfg = config(tmp_path, "coela", episodes=5, output=shard_folder(str(run), (i, 3)))
        Harness(cfg, {"m": ScriptedBackend(smart)}, shard=(i, 3)).run(progress=False)
        folders.append(cfg["output"])
    assert cli.main(["merge", *folders, "-o", str(run)]) == 0
    assert "merged 3 folders" in capsys.readouterr().out
    one, merged = tmp_path / "single" / "coela", run
    assert results_without_where(merged) == results_without_where(one)
    a, b = read_records(str(one)), read_records(str(merged))
    assert sorted(a) == sorted(b) and all(a[k].to_json() == b[k].to_json() for k in a)
    # Merging again adds nothing; a partial merge reports the missing episodes as not run.
    merge(folders, str(run))
    assert len(list(run.glob("traces-*.jsonl"))) == 1
    partial = merge(folders[:2], str(tmp_path / "partial"))
    assert partial["asked"] == 5 and partial["scored"] == 4 and len(partial["unscored"]) == 1
    assert cli.main(["merge", *folders[:2], "-o", str(tmp_path / "partial")]) == cli.EXIT_PARTIAL
    assert "1 of 5 episodes are unscored" in capsys.readouterr().err
    assert cli.main(["merge", *folders[:2], "-o", str(tmp_path / "partial"), "--allow-partial"]) == 0


def test_merge_refuses_folders_of_other_configs_and_missing_results(tmp_path, capsys):
    a = config(tmp_path / "a", "react", episodes=1)
    b = config(tmp_path / "b", "react", episodes=1, seed=7)
    for cfg in (a, b):
        Harness(cfg, {"m": ScriptedBackend(smart)}).run(progress=False)
    assert cli.main(["merge", a["output"], b["output"], "-o", str(tmp_path / "out")]) == 2
    assert "different configs" in capsys.readouterr().err
    assert cli.main(["merge", str(tmp_path / "nowhere"), "-o", str(tmp_path / "out")]) == 2
    assert "results.json is missing" in capsys.readouterr().err
    assert cli.main(["merge", a["output"], "-o", a["output"]]) == 2
    assert "is one of the folders" in capsys.readouterr().err


def test_eval_shard_flag_writes_the_shard_into_its_own_folder(tmp_path, capsys):
    path = tmp_path / "heuristic.yaml"
    path.write_text(yaml.safe_dump({"name": "h", "split": "tdw24-test", "episodes": 5, "batch_size": 2,
                                    "agents": [{"planner": "heuristic"}], "world": {"max_frames": 600, "move_frames": 6},
                                    "output": str(tmp_path / "run")}))
    assert cli.main(["eval", "--config", str(path), "--shard", "1/2", "--quiet"]) == 0
    folder = tmp_path / "run" / "shard-1-of-2"
    got = json.loads((folder / "results.json").read_text())
    assert got["asked"] == 2 and got["scored"] == 2
    with pytest.raises(SystemExit):
        cli.main(["eval", "--config", str(path), "--shard", "2/2"])
    assert "--shard" in capsys.readouterr().err


# -- a run's progress (agents/harness.py: Progress)

def test_progress_prints_plain_lines_with_true_rates_when_not_on_a_terminal():
    import io

    from agents.progress import Progress, rate

    now = [0.0]
    out = io.StringIO()
    p = Progress(4, True, stream=out, every=30.0, clock=lambda: now[0])
    assert p.plain and p.bar.disable
    now[0] = 10.0
    p.update(1, 5)
    assert out.getvalue() == ""  # not before `every` seconds
    now[0] = 40.0
    p.episode_done()
    p.update(1, 50)
    assert out.getvalue() == "episodes 1/4, 0.025 decisions/s, 1.25 tokens/s, 40 s, about 120 s left\n"
    now[0] = 80.0
    p.close()
    assert out.getvalue().splitlines()[-1].startswith("episodes 1/4, 0.0125 decisions/s")
    assert "\r" not in out.getvalue()
    assert [rate(x) for x in (0.0004, 0.25, 4.567, 45.67, 456.7)] == ["0.0004", "0.25", "4.57", "45.7", "456.7"]
    quiet = io.StringIO()
    q = Progress(2, False, stream=quiet, clock=lambda: now[0])
    q.update(3, 3)
    q.close()
    assert quiet.getvalue() == ""


def test_a_run_logs_progress_lines_to_a_file(tmp_path, capsys):
    Harness(config(tmp_path, "react", episodes=2), {"m": ScriptedBackend(smart)}).run(progress=True)
    err = capsys.readouterr().err
    assert err.strip().splitlines()[-1].startswith("episodes 2/2, ") and "\r" not in err
