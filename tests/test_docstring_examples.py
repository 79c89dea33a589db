"""The examples in the packages' docstrings run and print what they say (``doctest``)."""

from __future__ import annotations

import doctest
import importlib

import pytest
from _paths import ROOT

MODULES = sorted(
    ".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
    for package in ("capri_gym", "tuning")
    for p in (ROOT / package).rglob("*.py")
    if ">>>" in p.read_text(encoding="utf-8")
)


def test_some_modules_have_examples():
    assert "tuning" in MODULES and "tuning.experiments.studies.answers" in MODULES


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.failed == 0
