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


# -- the long run: processes, state file, resume (tools/fuzz_state.py) ----------------------

def _table(stats):
    from dataclasses import asdict

    return {name: asdict(s) for name, s in stats.items()}


def test_two_processes_and_a_resumed_run_give_each_target_the_same_inputs(tmp_path):
    names = ["vn100.parse_binary", "logrecord.card", "ppm.betaflight", "openlog.escape"]
    targets = {n: fuzz_codecs.all_targets()[n] for n in names}
    one = fuzz_codecs.run_mutational(targets, float("inf"), seed=3, max_inputs=400)
    two = fuzz_codecs.run_mutational(targets, float("inf"), seed=3, max_inputs=400, jobs=2)
    assert _table(one) == _table(two)
    # stopped at 150 inputs a target and saved, then resumed to 400 from the file
    state = tmp_path / "state.json"
    save = lambda runs: fuzz_codecs.save_runs(state, 3, "mixed", runs)  # noqa: E731
    runs = fuzz_codecs.start_runs(names, 3, "mixed", state)
    fuzz_codecs.fuzz_runs(runs, targets, float("inf"), "mixed", max_inputs=150, save=save)
    resumed = fuzz_codecs.start_runs(names, 3, "mixed", state)
    assert {n: r.stats.tried for n, r in resumed.items()} == dict.fromkeys(names, 150)
    fuzz_codecs.fuzz_runs(resumed, targets, float("inf"), "mixed", max_inputs=400, jobs=2)
    assert _table({n: r.stats for n, r in resumed.items()}) == _table(one)
    # another seed's stream differs, so the comparison above could fail
    other = fuzz_codecs.run_mutational(targets, float("inf"), seed=4, max_inputs=400)
    assert _table(other) != _table(one)


def _fuzz_cli(*args):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "tools.fuzz_codecs", *args],
                          capture_output=True, text=True, timeout=120)


def test_a_bad_state_file_is_one_line_and_exit_2(tmp_path):
    state = tmp_path / "state.json"
    state.write_text('{"kaylion_fuzz_state": 1, "seed": 1, "mode": "mix')  # cut short
    out = _fuzz_cli("--inputs", "5", "--state", str(state))
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "not JSON" in out.stderr
    assert _fuzz_cli("--inputs", "5", "--state", str(tmp_path / "s2.json")).returncode == 0
    out = _fuzz_cli("--inputs", "5", "--seed", "9", "--state", str(tmp_path / "s2.json"))
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "seed 1" in out.stderr
    out = _fuzz_cli("--inputs", "5", "--state", str(tmp_path / "no" / "such" / "s.json"))
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "cannot write" in out.stderr
    assert _fuzz_cli("--inputs", "5", "--jobs", "0").returncode == 2
    # a state another run holds is refused, not shared
    import fcntl

    with open(tmp_path / "s2.json.lock", "a") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        out = _fuzz_cli("--inputs", "5", "--state", str(tmp_path / "s2.json"))
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "in use" in out.stderr
    # one target fuzzed on a state of all of them: the others' runs stay in the file
    import json

    assert _fuzz_cli("--inputs", "9", "--target", "ppm.multiwii", "--state",
                     str(tmp_path / "s2.json")).returncode == 0
    saved = json.loads((tmp_path / "s2.json").read_text())["targets"]
    assert set(saved) == set(fuzz_codecs.all_targets())
    assert {n: t["stats"]["tried"] for n, t in saved.items() if t["stats"]["tried"] != 5} \
        == {"ppm.multiwii": 9}


def test_ctrl_c_saves_the_state_and_the_run_resumes_from_it(tmp_path):
    import json
    import signal
    import subprocess
    import sys
    import time

    state = tmp_path / "state.json"
    proc = subprocess.Popen([sys.executable, "-m", "tools.fuzz_codecs", "--inputs", "10000000",
                             "--jobs", "2", "--state", str(state)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not state.exists() and time.monotonic() < deadline:  # saved once at the start
        time.sleep(0.2)
    time.sleep(3)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert f"resume with --state {state}" in err
    saved = json.loads(state.read_text())["targets"]
    tried = {n: t["stats"]["tried"] for n, t in saved.items()}
    assert sum(tried.values()) > 0 and set(tried) == set(fuzz_codecs.all_targets())
    assert f"{sum(tried.values())} inputs" in out  # the table printed is the state saved
    resumed = _fuzz_cli("--seconds", "2", "--state", str(state))
    assert resumed.returncode == 0 and f"resumed from {state} at {sum(tried.values())}" \
        in resumed.stdout
