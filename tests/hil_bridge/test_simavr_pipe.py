"""The pipe to a simavr runner (hil_bridge/simavr_pipe.py): Ctrl-C inside a round trip waits for
the reply, so the pipe stays in step. /bin/cat stands in for a runner: it echoes each command."""

import signal
from pathlib import Path

import pytest

from hil_bridge.simavr_pipe import RunnerPipe


class CatError(Exception):
    pass


@pytest.fixture
def cat():
    pipe = RunnerPipe(Path("/bin/cat"), [], CatError, "echo runner")
    yield pipe
    pipe.close()


def test_ctrl_c_in_a_round_trip_is_raised_after_the_reply(cat):
    got = []
    with pytest.raises(KeyboardInterrupt):
        with cat.round_trip():
            cat.send(b"U1234")
            signal.raise_signal(signal.SIGINT)  # Ctrl-C after the command, before the reply
            got.append(cat.read(5))
    assert got == [b"U1234"]  # the whole reply was read before the KeyboardInterrupt
    with cat.round_trip():  # and the pipe is in step for the next command
        cat.send(b"V")
        cat.expect(b"V")
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # handler restored


def test_a_round_trip_without_ctrl_c_raises_nothing_and_errors_pass(cat):
    with cat.round_trip():
        cat.send(b"ab")
        assert cat.read(2) == b"ab"
    with pytest.raises(CatError, match="answered"):
        with cat.round_trip():
            cat.send(b"x")
            cat.expect(b"y")
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
