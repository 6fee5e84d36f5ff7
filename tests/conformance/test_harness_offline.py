"""Pure-Python parts of the conformance harness (no toolchain needed, so not marked avr)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from firmware_model.cycles import CostTable
from firmware_model.vn100_rx import FIELD_NORMAL, float32_convert
from tools.avr.calibrate import (
    KERNEL_OPS,
    CalibrationError,
    _decode_counts,
    append_ops,
    probe_table,
    rewrite_cost_table,
)
from tools.avr.conformance import (
    KERNELS,
    MixVector,
    VectorFileError,
    all_vectors,
    flight_vectors,
    mix_vectors,
    vn_chunks,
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


def test_mixer_vectors_reach_beyond_int16_sums() -> None:
    # no domain restriction any more: the int32_t mixer is compared on every int16_t input
    vs = mix_vectors(np.random.default_rng(3), 3000)
    big = [v for v in vs if abs(v.roll_mv) + abs(v.pitch_mv) + abs(v.yaw_mv) + v.vbat_mv > 32767]
    assert len(big) > 100
    assert any(not v.armed for v in vs)


def test_vn_vectors_include_what_fixsfsi_saturates() -> None:
    data = b"".join(c.data for c in vn_chunks(np.random.default_rng(4), 3000))
    seen = set()
    for i in range(len(data) - 3):
        seen.add(float32_convert(int.from_bytes(data[i:i + 4], "little"), 100)[1])
    assert len(seen) == 7 and FIELD_NORMAL in seen  # every cost class, NaN and inf included


def test_probe_table_spells_out_the_counts() -> None:
    names = [op.name for op in KERNEL_OPS if op.kernel == "ppm"]
    probe = probe_table(names, CostTable.load())
    charge = 3 * probe.cycles(names[0]) + probe.cycles(names[-1]) + 2 * probe.cycles("alu8")
    counts, leak = _decode_counts(charge, len(names))
    assert counts[0] == 3 and counts[-1] == 1 and sum(counts) == 4 and leak == 2


def test_append_ops_adds_measured_tables() -> None:
    out = append_ops(TABLE, {"c": (12, "fitted")})
    assert out.startswith(TABLE)
    assert out.endswith('\n[ops.c]\ncycles = 12\nsource = "fitted"\nkind = "measured"\n')
    assert rewrite_cost_table(out, {"c": (13, "refit")}).count("cycles = 13") == 1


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


def _compa_like_profile(set_runs: int, missed_runs: int) -> list[tuple[int, int, int]]:
    """A profile of a two-path ISR at 0x100 (vector 11, its JMP at 0x2c): a 10-cycle common
    head, a branch taken (2) on the set path and not (1) on the missed one, 3 cycles set-only,
    22 missed-only, a 19-cycle common tail."""
    n = set_runs + missed_runs
    return [(0x2C, n, 3 * n), (0x100, n, 10 * n), (0x104, n, 2 * set_runs + missed_runs),
            (0x106, missed_runs, 22 * missed_runs), (0x108, set_runs, 3 * set_runs),
            (0x10A, n, 19 * n), (0x300, 7, 14)]  # the last: another function's


def test_two_paths_splits_a_branchy_isr() -> None:
    from tools.avr.isr_costs import two_paths

    a, b = two_paths(_compa_like_profile(900, 40), 0x100, 0x10, 11, 940, 40)
    assert (a, b) == (4 + 3 + 10 + 2 + 3 + 19, 4 + 3 + 10 + 1 + 22 + 19)


@pytest.mark.parametrize("set_runs, missed_runs", [(50, 50), (940, 0)])
def test_two_paths_refuses_paths_it_cannot_tell_apart(set_runs: int, missed_runs: int) -> None:
    from tools.avr.isr_costs import ProfileShapeError, two_paths

    with pytest.raises(ProfileShapeError):
        two_paths(_compa_like_profile(set_runs, missed_runs), 0x100, 0x10, 11,
                  set_runs + missed_runs, missed_runs)


def test_two_paths_refuses_a_third_path() -> None:
    from tools.avr.isr_costs import ProfileShapeError, two_paths

    table = _compa_like_profile(900, 40) + [(0x10C, 5, 10)]  # run neither always nor by a path
    with pytest.raises(ProfileShapeError, match="0x010c"):
        two_paths(table, 0x100, 0x10, 11, 940, 40)
