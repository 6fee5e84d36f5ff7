"""The codec fuzz runner: it covers every declared target and it catches undeclared errors."""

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
