"""The README's law-study tables, generated from the committed study outputs (never typed by hand).

    python -m llawco.report docs/cpu_study README.md      # rewrite the block between the markers

The block between `<!-- cpu_study:begin -->` and `<!-- cpu_study:end -->` is the measured ablation table
(`ablations.md`, and the quick study's `quick/ablations.md`), and the ceiling tables (`ceiling.md`, `ceiling_train.md`) when present, each with the
git revision and config hash that made it. tests/test_readme.py checks that the README's block is what
this module writes from the committed files, so the README cannot drift from them.
"""

from __future__ import annotations

import os
import sys

from jaxworld.files import write_text_atomic

BEGIN, END = "<!-- cpu_study:begin -->", "<!-- cpu_study:end -->"
# (file, heading) in the order the block shows them
PARTS = (("ablations.md", "Measured: every row trained and played on the same test episodes"),
         ("quick/ablations.md", "Measured, the quick study (the smoke run: four rows, 32 test episodes)"),
         ("ceiling.md", "Ceiling on the same test episodes (idealised imitation, nothing trained)"),
         ("ceiling_train.md", "Ceiling on the train episodes the study was tuned on"))


def _body(path: str) -> str:
    """A study file without its title line, up to its first section (law frequency, intervention...: those
    stay in the file)."""
    with open(path, encoding="utf-8") as f:
        lines = f.read().strip().splitlines()
    lines = lines[1:] if lines and lines[0].startswith("# ") else lines
    end = next((i for i, line in enumerate(lines) if line.startswith("## ")), len(lines))
    return "\n".join(lines[:end]).strip()


def block(study_dir: str) -> str:
    """The README block (markers included) from the study files present in `study_dir`."""
    parts = [BEGIN]
    for name, heading in PARTS:
        path = os.path.join(study_dir, name)
        if os.path.exists(path):
            parts += [f"**{heading}** (`{os.path.join(study_dir, name)}`)", "", _body(path), ""]
    parts.append(END)
    return "\n".join(parts)


def current_block(readme: str) -> str | None:
    """The block as the README has it (None without markers)."""
    with open(readme, encoding="utf-8") as f:
        text = f.read()
    if BEGIN not in text or END not in text:
        return None
    return text[text.index(BEGIN): text.index(END) + len(END)]


def update(study_dir: str, readme: str) -> bool:
    """Rewrite the README's block from the study files; True when it changed. ValueError without markers."""
    with open(readme, encoding="utf-8") as f:
        text = f.read()
    old = current_block(readme)
    if old is None:
        raise ValueError(f"{readme}: no {BEGIN} ... {END} block to write the study tables into")
    new = block(study_dir)
    if new == old:
        return False
    write_text_atomic(readme, text.replace(old, new))
    return True


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        print("usage: python -m llawco.report STUDY_DIR README", file=sys.stderr)
        return 2
    changed = update(*args)
    print(f"{args[1]}: {'updated' if changed else 'already up to date'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
