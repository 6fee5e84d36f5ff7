"""Pure-Python parts of the conformance harness (no toolchain needed, so not marked avr)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tools.avr_calibrate import CalibrationError, rewrite_cost_table
from tools.avr_conformance import (
    KERNELS,
    MixVector,
    VectorFileError,
    all_vectors,
    flight_vectors,
    mix_in_domain,
    vn_float_in_domain,
)

TABLE = """# comment kept
[ops.a]
cycles = 3
source = "old a"
kind = "estimate"
note = "kept"

[ops.b]
cycles = 9
source = "old b"
kind = "manual"
"""


def test_rewrite_touches_only_the_named_op() -> None:
    out = rewrite_cost_table(TABLE, {"a": (7, "new a")})
    assert out == TABLE.replace("cycles = 3", "cycles = 7").replace(
        'source = "old a"', 'source = "new a"').replace(
        'kind = "estimate"', 'kind = "measured"', 1)
    assert 'source = "old b"' in out and 'kind = "manual"' in out


def test_rewrite_refuses_a_table_missing_a_line() -> None:
    with pytest.raises(CalibrationError, match="'c'"):
        rewrite_cost_table(TABLE, {"c": (1, "x")})


def test_flight_vector_file(tmp_path: Path) -> None:
    path = tmp_path / "flight.jsonl"
    rows = [
        {"kernel": "mixer", "vbat_mv": 3700, "throttle_mv": 1800, "roll_mv": 10,
         "pitch_mv": -5, "yaw_mv": 0},
        {"kernel": "ppm", "event": "capture", "icr1": 70000},
        {"kernel": "ppm", "event": "poll", "now_ticks": 5000},
        {"kernel": "not_yet_covered", "x": 1},
    ]
    path.write_text("\n".join(json.dumps(r) for r in rows) + "\n\n")
    got = flight_vectors(path)
    assert got["mixer"] == [MixVector(3700, 1800, 10, -5, 0, True)]
    assert [e.value for e in got["ppm"]] == [70000 & 0xFFFF, 5000]
    assert set(got) == {"mixer", "ppm"}


def test_bad_flight_vector_names_the_line(tmp_path: Path) -> None:
    path = tmp_path / "flight.jsonl"
    path.write_text('{"kernel": "pid", "kp_q16": 1}\n')
    with pytest.raises(VectorFileError, match=r"flight\.jsonl:1"):
        flight_vectors(path)


def test_absent_flight_file_gives_no_vectors(tmp_path: Path) -> None:
    assert flight_vectors(tmp_path / "none.jsonl") == {}


def test_mixer_domain_bounds() -> None:
    assert mix_in_domain(MixVector(3700, 0, 9000, 4000, 3000))
    assert not mix_in_domain(MixVector(3700, 0, 9000, 9000, 1000))  # 2 S - vbat > 32768
    assert not mix_in_domain(MixVector(1000, 0, 32767, 0, 0))


def test_vn_domain() -> None:
    assert vn_float_in_domain(0x3F80_0000, 100)  # 1.0
    assert not vn_float_in_domain(0x7FC0_0000, 100)  # NaN
    assert not vn_float_in_domain(0x4F00_0000, 1)  # 2^31
    assert vn_float_in_domain(0x4EFF_FFFF, 1)  # just below 2^31


@pytest.mark.parametrize("name", sorted(KERNELS))
def test_generators_are_deterministic(name: str) -> None:
    k = KERNELS[name]
    a = [k.encode(v) for v in k.generate(np.random.default_rng(5), 200)]
    b = [k.encode(v) for v in k.generate(np.random.default_rng(5), 200)]
    assert a == b and len(a) == 200


def test_recorded_flight_vectors_join_the_generated_ones(tmp_path: Path) -> None:
    path = tmp_path / "flight.jsonl"
    path.write_text(json.dumps({"kernel": "vn100", "hex": "fa0128"}) + "\n")
    k = KERNELS["vn100"]
    got = all_vectors(k, 50, 1, flight_path=path)
    assert len(got) == 51 and got[-1].data == bytes.fromhex("fa0128")
    assert all_vectors(k, 50, 1, flight_path=tmp_path / "absent.jsonl") == got[:50]
