"""The codec fuzz runner: it covers every declared target and it catches undeclared errors."""

import protocols.logrecord as logrecord
from protocols import ProtocolError
from tools import fuzz_codecs


def test_every_codec_module_contributes_targets():
    names = set(fuzz_codecs.all_targets())
    for prefix in ("vn100.", "ppm.", "openlog.", "logrecord.", "pctx."):
        assert any(n.startswith(prefix) for n in names), prefix


def test_a_short_run_finds_nothing_undeclared():
    stats = fuzz_codecs.run_mutational(fuzz_codecs.all_targets(), seconds=1.0, seed=7)
    assert all(s.tried > 0 for s in stats.values())
    assert {n: s.failures for n, s in stats.items() if s.failures} == {}


def test_an_undeclared_exception_is_reported_and_a_declared_one_is_not():
    def leaky(data: bytes) -> None:
        if len(data) % 2:
            raise ValueError("odd")
        raise ProtocolError("even")

    stats = fuzz_codecs.run_mutational({"leaky": leaky}, seconds=0.2, seed=3)["leaky"]
    assert stats.failures and stats.failures[0][1].startswith("ValueError")
    assert stats.declared_errors > 0


def test_mutation_is_deterministic_for_a_seed():
    import random

    corpus = fuzz_codecs.seed_corpus()
    a = [fuzz_codecs.mutate(random.Random(5), corpus[0], corpus) for _ in range(3)]
    b = [fuzz_codecs.mutate(random.Random(5), corpus[0], corpus) for _ in range(3)]
    assert a == b


# -- structure-aware inputs (tools/fuzz_frames.py) -------------------------------------------

def _planted_decode_binary(layout, record):
    """A copy of protocols.logrecord.decode_binary with a bug planted past the CRC: a record
    whose roll is -32768 (its s16 minimum) indexes past the end of its values."""
    values = logrecord.decode_binary(layout, record)  # raises before the bug on a bad CRC
    if values[2] == -0x8000:
        return values[len(values)]  # IndexError: the bug
    return values


def test_the_structure_aware_fuzzer_finds_a_bug_behind_the_crc_and_garbage_does_not():
    target = {"logrecord.decode_binary":
              lambda data: _planted_decode_binary(logrecord.DEFAULT_LAYOUT, data)}
    found = fuzz_codecs.run_mutational(target, float("inf"), seed=1, mode="structure",
                                       max_inputs=2000)["logrecord.decode_binary"]
    assert found.failures and found.failures[0][1].startswith("IndexError")
    assert found.first_failure is not None and found.first_failure < 200
    # the garbage fuzzer, given fifty times the inputs, never gets a record past the CRC
    garbage = fuzz_codecs.run_mutational(target, float("inf"), seed=1, mode="garbage",
                                         max_inputs=100_000)["logrecord.decode_binary"]
    assert garbage.failures == [] and garbage.past_checksum == 0


def test_each_checksummed_target_gets_a_third_of_its_inputs_past_the_checksum():
    stats = fuzz_codecs.run_mutational(fuzz_codecs.all_targets(), float("inf"), seed=2,
                                       max_inputs=300)
    shares = {name: s.past_share for name, s in stats.items() if s.past_share is not None}
    assert {"vn100.parse_binary", "vn100.parse_ascii", "logrecord.decode_binary",
            "pctx.stream", "vn100.framer"} <= set(shares)
    assert {n: v for n, v in shares.items() if v < 1 / 3} == {}
    assert {n: s.failures for n, s in stats.items() if s.failures} == {}


def test_every_target_has_a_shape_and_each_shape_makes_what_its_decoder_accepts():
    import random

    from tools.fuzz_frames import SHAPES

    targets = fuzz_codecs.all_targets()
    assert set(SHAPES) == set(targets)
    rng = random.Random(4)
    for name, shape in SHAPES.items():
        decoded = 0
        for _ in range(200):
            try:
                decoded += shape.decoded(targets[name](shape.make(rng)))
            except ProtocolError:
                pass
        assert decoded > 0, name  # each shape reaches its decoder's accepting path


def test_the_checksum_oracles_tell_a_good_frame_from_a_flipped_one():
    from protocols.vn100 import build_ascii, build_binary
    from tools.fuzz_frames import SHAPES

    good_bin = build_binary({"yaw_pitch_roll": (1.0, 2.0, 3.0)})
    good_ascii = build_ascii("VNYPR", [1.0, 2.0, 3.0])
    record = logrecord.encode_binary(logrecord.DEFAULT_LAYOUT, [1] * 20)
    for name, good in (("vn100.parse_binary", good_bin), ("vn100.parse_ascii", good_ascii),
                       ("logrecord.decode_binary", record)):
        check = SHAPES[name].checksum_ok
        bad = bytearray(good)
        bad[4] ^= 0x01
        assert check(good, None) and not check(bytes(bad), None), name


def test_coverage_refuses_the_compiled_modules_with_one_line(monkeypatch, capsys):
    from tools import fuzz_coverage

    monkeypatch.setenv("KAYLION_NATIVE", "1")
    assert fuzz_coverage.main(["--seconds", "0.1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "KAYLION_NATIVE=0" in err


def test_coverage_run_reports_each_decoder_module(tmp_path):
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "tools.fuzz_codecs", "--inputs", "40",
                          "--coverage"], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr
    from tools.fuzz_coverage import DECODER_MODULES

    rows = {line.split()[0]: line for line in out.stdout.splitlines()
            if line.startswith("protocols/")}
    assert set(rows) == set(DECODER_MODULES)
    assert all(float(line.split()[-2]) > 0 for line in rows.values())
