"""Fixtures of the AVR conformance tests: one build folder per session (never in the tree)."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def avr_build_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Build artifacts of avr-gcc and the simavr runner, shared by every conformance test."""
    return tmp_path_factory.mktemp("avr-build")
