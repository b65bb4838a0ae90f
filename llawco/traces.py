"""Reading harness traces for the law pipeline: records, the success split, and action histories as text.

Everything comes from the traces themselves (schema 2, :mod:`jaxworld.trace`): the option each agent chose
in the menu's words, the outcome of each skill, the world params of the run. Nothing re-runs the world.
"""

from __future__ import annotations

from jaxworld.trace import DecisionRecord, EpisodeRecord, load_records
from jaxworld import types as T

__all__ = ["action_history", "episode_text", "load_records", "rho", "split"]


def rho(rec: EpisodeRecord) -> float:
    """Transport rate of an episode record."""
    return float(rec.metrics["transport_rate"])


def split(records: list[EpisodeRecord], tau: float) -> tuple[list[EpisodeRecord], list[EpisodeRecord]]:
    """(failed, successful): rho < tau fails."""
    return [r for r in records if rho(r) < tau], [r for r in records if rho(r) >= tau]


def history_line(d: DecisionRecord) -> str:
    """`frame F: <action> (result)` of one decision."""
    return f"frame {d.frame}: {d.choice.text} ({d.result or 'running'})"


def action_history(rec: EpisodeRecord, agent: int) -> list[str]:
    """One line per decision of `agent`: `frame F: <action> (result)`."""
    return [history_line(d) for d in rec.of(agent)]


MAX_STEPS_SHOWN = 80  # per agent, in the analyst's prompts
MAX_THOUGHT_CHARS = 160


def episode_text(rec: EpisodeRecord) -> str:
    """The whole trace as the failure and alignment prompts show it: per agent, the messages it received,
    its thoughts, its actions and their outcomes (each bounded), then the episode's outcome."""
    lines = [f"Episode {rec.episode_id}: delivered {rec.metrics['delivered']} of {T.NUM_TARGETS} "
             f"in {rec.metrics['frames']} frames ({rec.status})."]
    for a in rec.agents():
        lines.append(f"{T.AGENT_NAMES[a]}:")
        for d in rec.of(a)[:MAX_STEPS_SHOWN]:
            for m in d.received:
                lines.append(f"  frame {m.frame}: heard {T.AGENT_NAMES[m.sender]}: {m.text[:MAX_THOUGHT_CHARS]}")
            if d.thought.strip():
                lines.append(f"  frame {d.frame}: thought: {' '.join(d.thought.split())[:MAX_THOUGHT_CHARS]}")
            lines.append("  " + history_line(d))
    return "\n".join(lines)
