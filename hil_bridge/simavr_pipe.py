"""A libsimavr runner (tools/avr/simavr_board.c, simavr_esc.c) as a child process on pipes:
commands of a tag byte and their arguments in, replies of the same tag and their data out.

A child process, not ctypes: a simavr abort ends the runner, which the next read or write
says in one error with what the runner printed, not a crash of kaylion. It runs in a session
of its own, so a terminal's Ctrl-C reaches kaylion, which ends the run and then the runner,
not the runner mid-window.
"""

from __future__ import annotations

import contextlib
import signal
import subprocess
import threading
from collections.abc import Iterator
from pathlib import Path

__all__ = ["RunnerPipe"]


class RunnerPipe:
    """`runner` started with `args`; `name` says which runner in errors, each an `error`."""

    def __init__(self, runner: Path, args: list[str], error: type[Exception],
                 name: str) -> None:
        self.error = error
        self.name = name
        try:
            self._proc = subprocess.Popen([str(runner), *args], stdin=subprocess.PIPE,
                                          stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                          start_new_session=True)
        except OSError as err:
            raise error(f"cannot start the {name} {runner}: {err}") from err
        assert self._proc.stdin is not None and self._proc.stdout is not None
        self._in = self._proc.stdin
        self._out = self._proc.stdout

    def send(self, data: bytes) -> None:
        try:
            self._in.write(data)
        except (BrokenPipeError, OSError) as err:
            raise self.error(self._died("write")) from err

    def flush(self) -> None:
        """Hand what was sent to the runner now, so it runs while the caller goes on."""
        try:
            self._in.flush()
        except (BrokenPipeError, OSError) as err:
            raise self.error(self._died("write")) from err

    def read(self, n: int) -> bytes:
        """Exactly `n` bytes of reply, after whatever was sent before."""
        self.flush()
        data = self._out.read(n)
        if len(data) != n:
            raise self.error(self._died("read"))
        return data

    @contextlib.contextmanager
    def round_trip(self) -> Iterator[None]:
        """A command and its whole reply, with Ctrl-C held to the end, then raised as
        KeyboardInterrupt: a reply left half read would put the pipe out of step for the
        close, and for a caller that goes on. Python runs a signal's handler between bytecodes
        with whichever handler is set then, so one that only notes the signal, set for the
        round trip, defers it (the main thread only: others get no signals)."""
        held: list[int] = []
        before = (signal.getsignal(signal.SIGINT)
                  if threading.current_thread() is threading.main_thread() else None)
        if before is not None:
            signal.signal(signal.SIGINT, lambda signum, _frame: held.append(signum))
        try:
            yield
        finally:
            if before is not None:
                signal.signal(signal.SIGINT, before)
        if held:
            raise KeyboardInterrupt

    def expect(self, tag: bytes) -> None:
        got = self.read(1)
        if got != tag:
            raise self.error(f"the {self.name} answered {got!r} for {tag!r}")

    def _died(self, what: str) -> str:
        self._proc.kill()
        stderr = self._proc.stderr
        err = stderr.read().decode(errors="replace").strip() if stderr is not None else ""
        return f"the {self.name} stopped ({what}): {err or 'no message'}"

    def close(self) -> None:
        """Ask the runner to quit ("Q"), kill it if it does not within 5 s, close the pipes."""
        if self._proc.poll() is None:
            try:
                self._in.write(b"Q")
                self._in.close()
            except OSError:
                pass
            try:
                self._proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        for stream in (self._out, self._proc.stderr):
            if stream is not None:
                stream.close()
