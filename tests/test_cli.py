import json

from jaxworld import cli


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
    assert cli.main(["eval", "--set", "view_radius=-3"]) == 2
    assert "view_radius must be an integer in [0, 64]" in capsys.readouterr().err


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

    assert main(["laws", "--config", "configs/llawco/cpu_demo.yaml", "k=0"]) == 2
    assert "k must be a positive integer, got 0" in capsys.readouterr().err
    assert main(["ablate", "--config", "configs/llawco/cpu_demo.yaml", "ablate.variants=[w/o all]"]) == 2
    assert "ablate.variants: unknown ['w/o all']" in capsys.readouterr().err
