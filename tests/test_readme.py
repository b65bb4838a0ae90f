"""The README's Python examples run as written."""

import pathlib
import re


def test_readme_python_blocks_run():
    text = (pathlib.Path(__file__).parents[1] / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert blocks
    for block in blocks:
        exec(compile(block, "README.md", "exec"), {})


def test_readme_study_tables_are_generated_from_the_committed_study():
    """The README's law-study block is exactly what llawco.report writes from docs/cpu_study."""
    from llawco import report

    root = pathlib.Path(__file__).parents[1]
    readme = root / "README.md"
    current = report.current_block(str(readme))
    assert current is not None, "README.md has no cpu_study block"
    import os

    here = os.getcwd()
    os.chdir(root)  # the block names the study files relative to the checkout
    try:
        assert current == report.block("docs/cpu_study"), "run: python -m llawco.report docs/cpu_study README.md"
    finally:
        os.chdir(here)


def test_report_without_markers_is_a_clear_error(tmp_path):
    import pytest

    from llawco import report

    (tmp_path / "README.md").write_text("# nothing here\n")
    with pytest.raises(ValueError, match="no <!-- cpu_study:begin --> ... <!-- cpu_study:end --> block"):
        report.update(str(tmp_path), str(tmp_path / "README.md"))
