"""A render worker: a second process writes part of a round's texts while this one builds the menus.

Rendering is pure Python, so one process uses one core. With a :class:`RenderPool`, `render_round` (and
the harness) send the arrays of the episodes a worker process is to write (raw bytes over a socket, no
pickling of arrays), build every menu and the other bodies meanwhile, and then join each body the worker
wrote with its menu's lines (`render.with_lines`): the same texts, byte for byte, as rendering in this
process.

The worker is a fresh interpreter (`python -P -m jaxworld.text.pool`), not a fork: forking a process that
runs JAX is unsafe, and multiprocessing's spawn would import the caller's `__main__` again. It imports the
text package from this process's sys.path (checked when it starts: a worker that found another copy of
`jaxworld` is refused) and keeps its own per-episode caches, so that it pays for an episode's static text
once, as this process does.

    with RenderPool() as pool:
        host, prompts = render_round(state, params, "full", pool=pool)

A worker that fails raises RuntimeError in the caller, with the worker's traceback or exit code.
"""

from __future__ import annotations

import numbers
import os
import pickle
import socket
import subprocess
import sys
import time
import traceback
import weakref
from multiprocessing.connection import Connection

import numpy as np

import jaxworld
from jaxworld import types as T
from jaxworld.text.render import STYLES

# The job of one round; arrays follow as raw buffers, one per (name, dtype, shape) of the header.
_JOB, _STOP, _HELLO = "job", "stop", "hello"
_MAX_REPLY = 1 << 31  # bytes: a round's texts are far below (1024 prompts ~ 1.6 MB)


class RenderPool:
    """One worker process that writes prompt bodies (see render.render_body) for render_round.

    `share`: the fraction of a round's prompts the worker writes (0.6 on two cores: in a rough sweep,
    shares above ~0.7 made the worker the slower one; BENCHMARKS.md). `min_pairs`: a round that would give
    the worker fewer prompts is written here (sending them would cost more). `timeout`: seconds to wait
    for a round's bodies, and `start_timeout` for the worker to start (counted from construction), before
    giving up on the worker (killed, the pool closed).

    Start it once and reuse it across rounds (starting takes about a second: the worker imports the text
    package); close it, or use it as a context manager. One round at a time, from one thread.
    """

    def __init__(self, share: float = 0.6, min_pairs: int = 16, timeout: float = 600.0,
                 start_timeout: float = 120.0) -> None:
        self.share = share
        if isinstance(min_pairs, bool) or not isinstance(min_pairs, numbers.Integral) or min_pairs < 0:
            raise ValueError(f"min_pairs must be an int >= 0, got {min_pairs!r}")
        for name, value in (("timeout", timeout), ("start_timeout", start_timeout)):
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not value > 0:
                raise ValueError(f"{name} must be a number of seconds > 0, got {value!r}")
        self.min_pairs, self.timeout = int(min_pairs), float(timeout)
        self._start_deadline = time.monotonic() + float(start_timeout)
        ours, theirs = socket.socketpair()
        # -P and this process's sys.path: the worker imports the modules this process imports (a checkout
        # that is not installed included), not whatever the current directory holds. It never runs JAX. Its
        # own session: a Ctrl-C in the terminal interrupts this process, not the worker (which stops with it).
        env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=os.pathsep.join(p or os.getcwd() for p in sys.path))
        self._proc = subprocess.Popen([sys.executable, "-P", "-m", "jaxworld.text.pool", str(theirs.fileno())],
                                      pass_fds=(theirs.fileno(),), env=env, start_new_session=True)
        theirs.close()
        self._conn = Connection(ours.detach())
        self._params: T.Params | None = None
        self._job = 0  # id of the last job sent; each reply names its job
        self._expected = 0  # how many bodies that job asked for
        self._pending = False
        self._started = False
        self._finalizer = weakref.finalize(self, _shutdown, self._proc, self._conn)

    @property
    def share(self) -> float:
        return self._share

    @share.setter
    def share(self, value: float) -> None:
        if isinstance(value, bool) or not isinstance(value, numbers.Real) or not 0.0 <= float(value) <= 1.0:
            raise ValueError(f"share must be a number in [0, 1] (the fraction of a round's texts the worker "
                             f"writes), got {value!r}")
        self._share = float(value)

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

    def split(self, n_pairs: int) -> int:
        """How many of a round's `n_pairs` prompts to give the worker: the first `split` (0: none)."""
        k = round(n_pairs * self._share)
        return k if k >= max(self.min_pairs, 1) else 0

    def submit(self, arrays: dict[str, np.ndarray], params: T.Params, pairs: list[tuple[int, int]], style: str) -> None:
        """Send one round: the worker starts writing the bodies of `pairs` ((episode row, agent)) at once.
        `arrays`: the FIELDS of the batch (HostBatch.arrays); only the rows that `pairs` name are sent."""
        if self.closed:
            raise RuntimeError("the render pool is closed")
        if self._pending:
            raise RuntimeError("the render pool already has a round in flight; collect() or discard() it first")
        if style not in STYLES:
            raise ValueError(f"unknown text style {style!r}; allowed: {', '.join(STYLES)}")
        pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
        rows, local = np.unique(pairs[:, 0], return_inverse=True)
        arrays = {k: np.ascontiguousarray(v[rows]) for k, v in arrays.items()}
        if not arrays["msg_count"].any():
            # No episode here has a message: the worker never reads the message bytes (the largest field).
            arrays["msg_bytes"] = arrays["msg_bytes"][:, :0]
        header = [(k, v.dtype.str, v.shape) for k, v in arrays.items()]
        buffers = [v.reshape(-1).view(np.uint8) for v in arrays.values()]
        self._ensure_started()
        job = (_JOB, self._job + 1, header, params if params != self._params else None,
               np.stack([local.reshape(-1), pairs[:, 1]], 1), style)
        # Set before sending: a send that fails closes the pool, so nothing is left half-done.
        self._job, self._expected, self._params, self._pending = self._job + 1, len(pairs), params, True
        try:
            self._conn.send(job)
            for b in buffers:
                self._conn.send_bytes(b)
        except OSError as e:
            raise self._died(e) from e
        except BaseException:  # e.g. KeyboardInterrupt half-way: the worker would read the rest as a new job
            self.close()
            raise

    def collect(self) -> list[str]:
        """The bodies of the round submitted last, in the order of its pairs."""
        if not self._pending:
            raise RuntimeError("no round in flight; submit() one first")
        deadline = time.monotonic() + self.timeout
        while True:
            job, status, payload = self._receive("a round's bodies", deadline)
            if job == self._job:
                break
            # The answer to a round whose caller was interrupted while waiting for it: not this round's.
        self._pending = False
        if status != "ok":
            raise RuntimeError(f"the render worker failed:\n{payload}")
        if len(payload) != self._expected:
            self.close()
            raise RuntimeError(f"the render worker wrote {len(payload)} bodies for {self._expected} prompts")
        return payload

    def discard(self) -> None:
        """Drop the round in flight, if any: for a caller that failed between submit() and collect()."""
        if self._pending and not self.closed:
            try:
                self.collect()
            except RuntimeError:
                pass

    def _ensure_started(self) -> None:
        if self._started:
            return
        self._started = True  # whatever happens below either succeeds or closes the pool
        job, status, path = self._receive("the worker to start", self._start_deadline)
        ours = os.path.realpath(jaxworld.__file__)
        if (job, status) != (0, _HELLO) or os.path.realpath(path) != ours:
            self.close()
            raise RuntimeError(f"the render worker imported jaxworld from {path!r}, this process from {ours!r}")

    def _receive(self, what: str, deadline: float):
        """One (job, status, payload) message from the worker, waiting until `deadline` (time.monotonic)
        and noticing if the worker dies."""
        try:
            ready = self._wait(deadline)
            message = pickle.loads(self._conn.recv_bytes(_MAX_REPLY)) if ready else None
        except (EOFError, OSError) as e:
            raise self._died(e) from e
        except BaseException:  # interrupted, maybe half-way through the reply: the stream is out of step
            self.close()
            raise
        if not ready:
            self._proc.kill()  # a hung worker would not read the stop message
            self.close()
            raise RuntimeError(f"the render worker did not answer in time, waiting for {what}")
        return message

    def _wait(self, deadline: float) -> bool:
        """True once a message is there, False at the deadline; EOFError if the worker has exited."""
        while not self._conn.poll(min(0.5, max(deadline - time.monotonic(), 0.0))):
            if self._proc.poll() is not None:
                raise EOFError("the worker exited")
            if time.monotonic() >= deadline:
                return False
        return True

    def _died(self, cause: BaseException) -> RuntimeError:
        try:
            code = self._proc.wait(timeout=1)
        except subprocess.TimeoutExpired:
            code = None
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


def _reply(conn: Connection, message) -> bool:
    """Send one message to the caller; False when it has gone (closed the pool)."""
    try:
        conn.send_bytes(pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL))
        return True
    except OSError:
        return False


def _serve(conn: Connection) -> None:
    """The worker's loop: read a job, write its bodies, answer; until told to stop or the socket closes."""
    from jaxworld.text.host import HostBatch, no_gc_pauses
    from jaxworld.text.render import render_body

    if not _reply(conn, (0, _HELLO, os.path.realpath(jaxworld.__file__))):
        return
    params = None
    while True:
        try:
            job = conn.recv()
            if job[0] == _STOP:
                return
            _, job_id, header, new_params, pairs, style = job
            arrays = {name: np.frombuffer(conn.recv_bytes(), dtype=dtype).reshape(shape) for name, dtype, shape in header}
        except (EOFError, OSError):
            return
        params = new_params if new_params is not None else params
        try:
            with no_gc_pauses():
                host = HostBatch.from_arrays(arrays, params)
                host.prefetch(pairs[:, 0])
                reply = (job_id, "ok", [render_body(host.episode(e), a, params, style) for e, a in pairs.tolist()])
        except Exception:  # the caller raises it, with this traceback
            reply = (job_id, "error", traceback.format_exc())
        if not _reply(conn, reply):
            return
        host = reply = None  # freed now, while the caller joins the texts, not in the next round


if __name__ == "__main__":
    _serve(Connection(int(sys.argv[1])))
