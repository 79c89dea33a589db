"""The committed studies' answers recompute from their committed rows, to the printed digit.

``results/studies/<name>/results.json`` holds every row of the study's table and the numbers
of its answer; the answer's rules (:mod:`tuning.experiments.studies.answers`) run on those rows
here, without simulating, and must give the same numbers and the same Markdown lines as the
committed README. A change to a rule that is not followed by a rerun of the study fails here.
"""

from __future__ import annotations

import json
import math

import pytest
from _paths import ROOT

from tuning.experiments.studies import answers
from tuning.experiments.studies.spec import load_study

STUDIES = ("stiffness", "period", "sensors", "uncertainty")


def _as_stored(value):
    """What write_json stores: non-finite floats as null."""
    if isinstance(value, dict):
        return {k: _as_stored(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_as_stored(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


@pytest.mark.parametrize("name", STUDIES)
def test_the_committed_answer_recomputes_from_its_rows(name):
    folder = ROOT / "results" / "studies" / name
    stored = json.loads((folder / "results.json").read_text())
    spec = load_study(name)
    rows = stored["rows"]
    section = answers.answer(spec.report.get("kind", spec.name), spec, rows)
    fixed = answers.fixed_gains(spec, rows)
    assert _as_stored(section.numbers) == stored["answer"]
    assert _as_stored(fixed.numbers) == stored["fixed_gains"]
    readme = (folder / "README.md").read_text()
    expected = [*section.lines, *fixed.lines, *answers.failure_summary(rows)]
    missing = [ln for ln in expected if ln not in readme]
    assert missing == []


def test_a_changed_rule_is_seen(monkeypatch):
    """The check can fail: a stiffness rule of 3x instead of 2x changes the committed answer."""
    spec = load_study("stiffness")
    rows = json.loads((ROOT / "results" / "studies" / "stiffness" / "results.json").read_text())["rows"]
    stiffness = answers.REPORTS["stiffness"]
    real_err2 = stiffness.err2
    monkeypatch.setattr(stiffness, "err2", lambda r: 1.5 * real_err2(r) if r and r["controller"] != "sli"
                        else real_err2(r))
    stored = json.loads((ROOT / "results" / "studies" / "stiffness" / "results.json").read_text())
    assert _as_stored(stiffness.numbers(spec, rows)) != stored["answer"]
