"""A render worker: a second process writes the texts of a round while this one builds the menus.

Rendering is pure Python, so one process uses one core. With a :class:`RenderPool`, `render_round` sends
the round's host arrays to a worker process (raw bytes over a socket, no pickling of arrays), builds the
menus itself meanwhile, and then joins each body the worker wrote with its menu's lines
(`render.with_menu`): the same texts, byte for byte, as rendering in this process.

The worker is a fresh interpreter (`python -m jaxworld.text.pool`), not a fork: forking a process that
runs JAX is unsafe, and multiprocessing's spawn would import the caller's `__main__` again. It keeps its
own per-episode caches, so that it pays for an episode's static text once, as this process does.

    with RenderPool() as pool:
        host, prompts = render_round(state, params, "full", pool=pool)

A worker that fails raises RuntimeError in the caller, with the worker's traceback or exit code.
"""

from __future__ import annotations

import os
import pickle
import socket
import subprocess
import sys
import traceback
import weakref
from multiprocessing.connection import Connection

import numpy as np

from jaxworld import types as T

# The job of one round; arrays follow as raw buffers, one per (name, dtype, shape) of the header.
_JOB, _STOP = "job", "stop"
_MAX_REPLY = 1 << 31  # bytes: a round's texts are far below (1024 prompts ~ 1.6 MB)


class RenderPool:
    """One worker process that writes prompt bodies (see render.render_body) for render_round.

    Start it once and reuse it across rounds (starting takes about a second: the worker imports the text
    package); close it, or use it as a context manager. One round at a time.
    """

    def __init__(self, share: float = 0.6) -> None:
        if not 0.0 <= share <= 1.0:
            raise ValueError(f"share must lie in [0, 1] (the fraction of a round's texts the worker writes), got {share!r}")
        self.share = share
        ours, theirs = socket.socketpair()
        # The worker imports what this process imports (a checkout on sys.path, not installed, included), and
        # never runs JAX: keep it off accelerators.
        env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=os.pathsep.join(p or os.getcwd() for p in sys.path))
        self._proc = subprocess.Popen([sys.executable, "-m", "jaxworld.text.pool", str(theirs.fileno())],
                                      pass_fds=(theirs.fileno(),), env=env)
        theirs.close()
        self._conn = Connection(ours.detach())
        self._params: T.Params | None = None
        self._pending = False
        self._finalizer = weakref.finalize(self, _shutdown, self._proc, self._conn)

    def __enter__(self) -> RenderPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Stop the worker (idempotent)."""
        self._finalizer()

    @property
    def closed(self) -> bool:
        return not self._finalizer.alive

    def submit(self, arrays: dict[str, np.ndarray], params: T.Params, pairs: list[tuple[int, int]], style: str) -> None:
        """Send one round: the worker starts writing the bodies of `pairs` ((episode row, agent)) at once."""
        if self.closed:
            raise RuntimeError("the render pool is closed")
        if self._pending:
            raise RuntimeError("the render pool already has a round in flight; collect() it first")
        from jaxworld.text.render import STYLES

        if style not in STYLES:
            raise ValueError(f"unknown text style {style!r}; allowed: {', '.join(STYLES)}")
        arrays = {k: np.ascontiguousarray(v) for k, v in arrays.items()}
        if not arrays.get("msg_count", np.zeros(1)).any():
            # No episode has a message: the worker never reads the message bytes (the largest field).
            arrays["msg_bytes"] = arrays["msg_bytes"][:, :0]
        header = [(k, v.dtype.str, v.shape) for k, v in arrays.items()]
        buffers = [v.reshape(-1).view(np.uint8) for v in arrays.values()]
        job = (_JOB, header, params if params != self._params else None,
               np.asarray(pairs, np.int64).reshape(-1, 2), style)
        try:
            self._conn.send(job)
            for b in buffers:
                self._conn.send_bytes(b)
        except OSError as e:
            raise self._died(e) from e
        except BaseException:  # e.g. KeyboardInterrupt half-way: the worker would read the rest as a new job
            self.close()
            raise
        self._params = params
        self._pending = True

    def collect(self) -> list[str]:
        """The bodies of the round submitted last, in the order of its pairs."""
        if not self._pending:
            raise RuntimeError("no round in flight; submit() one first")
        self._pending = False
        try:
            status, payload = pickle.loads(self._conn.recv_bytes(_MAX_REPLY))
        except (EOFError, OSError) as e:
            raise self._died(e) from e
        except BaseException:  # interrupted half-way through the reply: the stream is out of step
            self.close()
            raise
        if status != "ok":
            raise RuntimeError(f"the render worker failed:\n{payload}")
        return payload

    def discard(self) -> None:
        """Drop the round in flight, if any: for a caller that failed between submit() and collect()."""
        if self._pending and not self.closed:
            try:
                self.collect()
            except RuntimeError:
                pass

    def _died(self, cause: BaseException) -> RuntimeError:
        code = self._proc.poll()
        self.close()
        return RuntimeError(f"the render worker is gone (exit code {code}): {cause!r}")


def _shutdown(proc: subprocess.Popen, conn: Connection) -> None:
    try:
        conn.send((_STOP,))
    except OSError:
        pass
    conn.close()
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _serve(conn: Connection) -> None:
    """The worker's loop: read a job, write its bodies, answer; until told to stop or the socket closes."""
    from jaxworld.text.host import HostBatch, no_gc_pauses
    from jaxworld.text.render import render_body

    params = None
    while True:
        try:
            job = conn.recv()
        except EOFError:
            return
        if job[0] == _STOP:
            return
        _, header, new_params, pairs, style = job
        params = new_params if new_params is not None else params
        arrays = {}
        for name, dtype, shape in header:
            arrays[name] = np.frombuffer(conn.recv_bytes(), dtype=dtype).reshape(shape)
        try:
            with no_gc_pauses():
                host = HostBatch.from_arrays(arrays, params)
                rows = sorted({int(e) for e in pairs[:, 0]})
                host.prefetch(rows)
                bodies = [render_body(host.episode(e), a, params, style) for e, a in pairs.tolist()]
            reply = ("ok", bodies)
        except Exception:  # the caller raises it, with this traceback
            reply = ("error", traceback.format_exc())
        conn.send_bytes(pickle.dumps(reply, protocol=pickle.HIGHEST_PROTOCOL))
        host = bodies = reply = None  # freed now, while the caller joins the texts, not in the next round


if __name__ == "__main__":
    _serve(Connection(int(sys.argv[1])))
