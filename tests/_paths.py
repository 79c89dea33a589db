"""Paths the tests share: the repository root, wherever a test file sits under ``tests/``."""

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TESTS = ROOT / "tests"
