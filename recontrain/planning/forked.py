"""A plan's seeds solved on every core it is given: helper processes forked once from the planners' process
(so they hold its networks without pickling them), each told every plan's observation and random state, so
that it builds the same problem and seeds and solves its share of them ahead of their turn. Forked once
rather than once a plan: a fork a plan cost 0.1-0.3 s of copied pages in the parent
(docs/experiments.md, "A plan's seeds on both cores")."""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import pickle
import select
import signal
import struct
import sys
import time
from collections.abc import Callable, Iterator
from typing import Any, Protocol, TypeVar

T = TypeVar("T")


class Failed:
    """What a share gives in place of a result its process could not make (it raised, or died)."""


FAILED = Failed()

_PARENT_ENDS: set[int] = set()
"""The pipe ends this process holds to its helpers: a helper forked later closes its copies, else a helper
would not see its pipe close while a younger one lived."""


class Share(Protocol[T]):
    def next(self) -> T | Failed:
        """The next result of this share, waiting for it."""

    def stop(self) -> None:
        """No more of its results are wanted."""


def in_order(work: Callable[[int], T], n: int, shares: list[Share[T]]) -> Iterator[T]:
    """work(i) for i in range(n), yielded in order, with `shares` computing ahead: of P = len(shares) + 1
    processes, this one computes every i with i % P == 0 and shares[k - 1] every i with i % P == k. Each
    share must give what work(i) would; one that fails has the rest of its part computed here. Closing the
    iterator stops the shares (use it in `contextlib.closing`)."""
    live: dict[int, Share[T]] = dict(enumerate(shares, start=1))
    processes = len(shares) + 1
    try:
        for i in range(n):
            share = live.get(i % processes)
            if share is not None:
                got = share.next()
                if not isinstance(got, Failed):
                    yield got
                    continue
                live.pop(i % processes).stop()
            yield work(i)
    finally:
        for share in live.values():
            share.stop()


class Cancelled(Exception):
    """A helper's job was stopped: the plan it helped with is made."""


Serve = Callable[[Any, Callable[[], None]], Iterator[Any]]
"""A helper's work: (a job, a check that raises `Cancelled` once it is stopped) -> its results in turn."""


WAIT_SECONDS = 120.0
"""The longest a helper may take over one message before it is taken for stuck (a fork copies a lock that
another thread held, say the one of stderr) and killed: its work is then done in this process, to the same
result. A seed's solve and rehearsals take seconds."""


def _send(fd: int, message: Any) -> None:
    data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    view = memoryview(struct.pack("<Q", len(data)) + data)  # its length first: the reader waits for it all
    while view:
        view = view[os.write(fd, view) :]


def _receive(fd: int, seconds: float | None = None) -> Any:
    """The next message on the pipe; EOFError once it is closed, TimeoutError after `seconds` (None: none)."""
    deadline = None if seconds is None else time.monotonic() + seconds

    def exactly(n: int) -> bytes:
        chunks: list[bytes] = []
        while n:
            if deadline is not None:
                wait = deadline - time.monotonic()
                if wait <= 0 or not select.select([fd], [], [], wait)[0]:
                    raise TimeoutError
            chunk = os.read(fd, n)
            if not chunk:
                raise EOFError
            chunks.append(chunk)
            n -= len(chunk)
        return b"".join(chunks)

    (size,) = struct.unpack("<Q", exactly(8))
    return pickle.loads(exactly(size))


class Helper:
    """A forked copy of this process that runs `serve(job, check)` for each job it is sent, sending back each
    result as it has it. One job at a time: `start` waits for the job before to end (a stopped one ends at
    the next `check`)."""

    def __init__(self, serve: Serve):
        self._current = multiprocessing.RawValue("q", 0)  # the job wanted now; shared memory across the fork
        self._jobs, self._sent, self.alive, self.timed_out = 0, False, True, False
        for stream in (sys.stdout, sys.stderr):  # else the child's exit would print their buffers again
            stream.flush()
        child_reads, parent_writes = os.pipe()  # (read end, write end)
        parent_reads, child_writes = os.pipe()
        pid = os.fork()
        if pid == 0:  # the helper: never returns
            for fd in (parent_writes, parent_reads, *_PARENT_ENDS):
                os.close(fd)
            torch = sys.modules.get("torch")
            if torch is not None:  # libgomp's threads are not forked: a parallel region would wait for them
                torch.set_num_threads(1)
            code = 1
            with contextlib.suppress(BaseException):
                self._loop(serve, child_reads, child_writes)
                code = 0
            os._exit(code)  # no atexit handlers, no buffers of the parent's files flushed twice
        os.close(child_reads)
        os.close(child_writes)
        _PARENT_ENDS.update((parent_writes, parent_reads))
        self.pid: int | None = pid
        self._out, self._in = parent_writes, parent_reads

    def _loop(self, serve: Serve, jobs: int, out: int) -> None:
        """The helper's life: each job to its end or until stopped, then 'done'; ends when the parent does."""
        while True:
            try:
                number, job = _receive(jobs)
            except EOFError:  # the parent closed the pipe, or died
                return

            def check(number: int = number) -> None:
                if self._current.value != number:
                    raise Cancelled

            try:
                for result in serve(job, check):
                    check()
                    _send(out, ("result", result))
            except Cancelled:
                pass
            except Exception:  # the parent does this share itself
                _send(out, ("failed", None))
            _send(out, ("done", None))

    def _read(self) -> tuple[str, Any]:
        """Its next message; ('dead', None) once it died, broke the pipe or took too long (then it is reaped
        or killed, and its pipes closed)."""
        try:
            return _receive(self._in, WAIT_SECONDS)
        except TimeoutError:
            self.timed_out = True
        except (EOFError, pickle.UnpicklingError, OSError):
            pass
        self.close()
        return "dead", None

    def start(self, job: Any) -> Share[Any]:
        """Send it a job, once the one before has ended; its results come through the returned share."""
        self.stop()
        while self._sent and self.alive:  # what is left of the job before, up to its 'done'
            kind, _ = self._read()
            self._sent = kind not in ("done", "dead")
        self._jobs += 1
        self._current.value = self._jobs
        if self.alive:
            try:
                _send(self._out, (self._jobs, job))
            except OSError:  # it died: its shares fail, and their work is done here
                self.close()
        self._sent = self.alive
        return _HelperShare(self)

    def next_result(self) -> Any:
        """The next result of its job, waiting for it; FAILED once the job ended without one, or it died."""
        if not self.alive:
            return FAILED
        kind, value = self._read()
        if kind == "result":
            return value
        self._sent = kind not in ("done", "dead")  # a 'failed' is still followed by its 'done'
        return FAILED

    def stop(self) -> None:
        """Stop the job it is on (it ends at its next check)."""
        self._current.value = 0

    def close(self) -> None:
        """End it, whatever it is doing."""
        if self.pid is None:
            return
        with contextlib.suppress(ProcessLookupError):
            os.kill(self.pid, signal.SIGKILL)
        with contextlib.suppress(ChildProcessError):
            os.waitpid(self.pid, 0)
        for fd in (self._out, self._in):
            _PARENT_ENDS.discard(fd)
            os.close(fd)
        self.pid, self.alive = None, False


class _HelperShare:
    """The results of the job a helper was last sent (`Helper.start`)."""

    def __init__(self, helper: Helper):
        self.helper = helper

    def next(self) -> Any:
        return self.helper.next_result()

    def stop(self) -> None:
        self.helper.stop()
