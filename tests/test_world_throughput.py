"""The world throughput benchmark's peers mode (JaxMARL Overcooked beside the world)."""

import importlib.util
import pathlib

import pytest

SCRIPT = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "world_throughput.py"


def _bench():
    spec = importlib.util.spec_from_file_location("world_throughput", SCRIPT)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench


def test_peers_without_jaxmarl_names_the_extra_to_install():
    if importlib.util.find_spec("jaxmarl") is not None:
        pytest.skip("jaxmarl is installed here")
    with pytest.raises(SystemExit, match=r"--peers needs jaxmarl \(pip install -e '\.\[bench\]'\)"):
        _bench().overcooked_program(4)


def test_peers_time_overcooked_beside_the_world():
    pytest.importorskip("jaxmarl")
    row = _bench().measure_peers(8, "heuristic", 1)
    assert row["world_frames_per_s"] > 0 and row["overcooked_steps_per_s"] > 0
    assert row["frames_vs_steps"] == pytest.approx(row["world_frames_per_s"] / row["overcooked_steps_per_s"])
    assert row["overcooked_actions_per_s"] == pytest.approx(2 * row["overcooked_steps_per_s"])
