"""A run's progress as people read it: a bar on a terminal, plain periodic lines in logs and batch jobs."""

from __future__ import annotations

import sys
import time


def rate(x: float) -> str:
    """A rate as people read it: three significant digits, never rounded down to 0 (0.0123, 4.56, 789.0)."""
    return f"{x:.1f}" if x >= 100 else f"{x:.3g}"


class Progress:
    """A run's progress: a tqdm bar on a terminal; elsewhere (a log file, a batch job) one plain line every
    `every` seconds and a last one at the end. Rates are over the whole run so far."""

    def __init__(self, total: int, enabled: bool, stream=None, every: float = 30.0, clock=time.perf_counter):
        from tqdm import tqdm

        self.stream = stream if stream is not None else sys.stderr
        self.total, self.every, self.clock = total, every, clock
        tty = enabled and hasattr(self.stream, "isatty") and self.stream.isatty()
        self.plain = enabled and not tty
        self.bar = tqdm(total=total, desc="episodes", disable=not tty, unit="ep", mininterval=2.0, file=self.stream)
        self.t0 = self.last = clock()
        self.done = self.decisions = self.tokens = 0

    def episode_done(self) -> None:
        self.done += 1
        self.bar.update(1)

    def line(self) -> str:
        elapsed = max(self.clock() - self.t0, 1e-9)
        eta = f", about {elapsed / self.done * (self.total - self.done):.0f} s left" if 0 < self.done < self.total else ""
        return (f"episodes {self.done}/{self.total}, {rate(self.decisions / elapsed)} decisions/s, "
                f"{rate(self.tokens / elapsed)} tokens/s, {elapsed:.0f} s{eta}")

    def update(self, decisions: int, tokens: int) -> None:
        self.decisions, self.tokens = decisions, tokens
        if self.plain:
            if self.clock() - self.last >= self.every:
                self.last = self.clock()
                print(self.line(), file=self.stream, flush=True)
        elif not self.bar.disable:
            elapsed = max(self.clock() - self.t0, 1e-9)
            self.bar.set_postfix(decisions_s=rate(decisions / elapsed), tokens_s=rate(tokens / elapsed), refresh=False)

    def close(self) -> None:
        if self.plain:
            print(self.line(), file=self.stream, flush=True)
        self.bar.close()
