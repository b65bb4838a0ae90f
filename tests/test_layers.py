"""The layers point one way (llawco -> agents -> jaxworld), checked by import-linter's contract in
pyproject.toml; planners of upper layers are found through the registry, not by import."""

import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_import_contracts_hold():
    exe = os.path.join(os.path.dirname(sys.executable), "lint-imports")
    if not os.path.exists(exe):
        pytest.skip("import-linter is not installed (pip install -e '.[dev]')")
    out = subprocess.run([exe], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "1 kept, 0 broken" in out.stdout


def test_the_law_planner_is_found_through_the_registry():
    """agents never imports llawco: `llawco` is declared as an entry point and registers itself."""
    code = ("import sys; from agents.planners import make_planner, planner_names; "
            "assert 'llawco' in planner_names(), planner_names(); assert 'llawco' not in sys.modules; "
            "from llawco.laws import Law; p = make_planner('llawco', law_set=[Law('Keep Moving', 'Go.')]); "
            "print(type(p).__module__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "llawco.inference"


def test_register_planner_refuses_what_is_not_a_planner():
    from agents.planners import register_planner

    with pytest.raises(TypeError, match="must be an LLMPlanner subclass"):
        register_planner("x", dict)
    with pytest.raises(ValueError, match="unknown planner 'nope'; allowed: react"):
        from agents.planners import make_planner

        make_planner("nope")
