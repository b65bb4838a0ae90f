import jax
import numpy as np
from PIL import Image

from conftest import PARAMS, one_spec
from jaxworld import cli, dynamics, play, viewer
from jaxworld import types as T

EID = "tw1-f04-p4024377-l0-enough-food"


def test_render_writes_gif_and_pngs(tmp_path, capsys):
    gif, pngs = tmp_path / "ep.gif", tmp_path / "frames"
    assert cli.main(["render", EID, "-o", str(gif), "--png", str(pngs), "--every", "300"]) == 0
    im = Image.open(gif)
    assert im.n_frames >= 10 and im.size[0] > 300
    assert len(list(pngs.glob("frame_*.png"))) == im.n_frames


def test_picture_shows_agents_and_message_bubbles(world):
    s = world["reset"](one_spec(EID))
    s = world["step_until_decision"](s, dynamics.make_action(PARAMS, T.Skill.SEND_MESSAGE, text="hello Bob"))
    img = np.asarray(viewer.draw_state(jax.tree.map(np.asarray, s), PARAMS))
    colours = {tuple(c) for c in img.reshape(-1, 3)[::7]}
    assert viewer.AGENT_COLOURS[0] in colours and viewer.AGENT_COLOURS[1] in colours
    assert viewer._recent_messages(jax.tree.map(np.asarray, s)) == {0: "hello Bob", 1: "hello Bob"}


def test_play_from_the_terminal_with_a_heuristic_partner():
    answers = iter(["nonsense", "send a message: I explore here", "B", "quit"])
    shown = []
    metrics = play.play(EID, seat=0, partner="heuristic", read=lambda prompt: next(answers), write=shown.append)
    text = "\n".join(shown)
    assert "Available actions:" in text and "(no_option:" in text and "stopped at frame" in text
    assert metrics["messages"] == 1
    assert f"delivered {metrics['delivered']}/10" in shown[-1] and "decisions" in shown[-1]


def test_play_help_and_a_clean_end_on_ctrl_d_and_ctrl_c():
    def reader(*events):
        it = iter(events)

        def read(prompt):
            e = next(it)
            if isinstance(e, BaseException):
                raise e
            return e
        return read

    shown = []
    metrics = play.play(EID, read=reader("help", EOFError()), write=shown.append)
    text = "\n".join(shown)
    assert "Type 'help'" in shown[0] and "quit" in text and "send a message:" in text
    assert "stopped at frame 0" in shown[-1] and metrics["frames"] == 0
    shown.clear()
    play.play(EID, read=reader("B", KeyboardInterrupt()), write=shown.append)
    assert shown[-1].startswith("stopped at frame")


def test_play_cli_ends_cleanly_at_the_end_of_input(monkeypatch, capsys):
    import io

    monkeypatch.setattr("sys.stdin", io.StringIO("A\n"))
    assert cli.main(["play", EID]) == 0
    out = capsys.readouterr()
    assert "stopped at frame" in out.out and "Traceback" not in out.err


def test_every_subcommand_and_flag_of_the_three_command_lines_has_help():
    import argparse

    from agents import cli as agents_cli
    from llawco import cli as llawco_cli

    missing = []

    def walk(parser, path):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                helps = {c.dest: c.help for c in action._choices_actions}
                for name, sub in action.choices.items():
                    if not helps.get(name):
                        missing.append(f"{path} {name}")
                    walk(sub, f"{path} {name}")
            elif not action.help and not isinstance(action, argparse._HelpAction):
                missing.append(f"{path} {'/'.join(action.option_strings) or action.dest}")

    for module, name in ((cli, "jaxworld"), (agents_cli, "agents"), (llawco_cli, "llawco")):
        walk(module.build_parser(), name)
    assert missing == []
