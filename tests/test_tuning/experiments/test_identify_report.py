"""The README of ``capri study identify`` regenerated from the committed data.

Checks that ``tuning.experiments.identify.report._readme``, fed the committed
``results/studies/identify/results.json`` and ``provenance.json`` and the study file
``configs/studies/identify.yaml``, writes the committed ``README.md`` line for line (the one
wall-time line excepted), so a change to the report code that would alter the README is caught
without rerunning the study.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import yaml
from _paths import ROOT

from tuning.experiments.identify import report
from tuning.experiments.identify.study import parse_identify

# Relative, as the study writes it: the README quotes ``out`` (``--artefacts results/studies/...``).
OUT = Path("results") / "studies" / "identify"


def _is_wall_time(line: str) -> bool:
    return line.startswith("capri-gym ") and "Wall time on this machine" in line


def test_readme_matches_committed() -> None:
    folder = ROOT / OUT
    r = json.loads((folder / "results.json").read_text())
    prov = json.loads((folder / "provenance.json").read_text())
    with open(ROOT / "configs" / "studies" / "identify.yaml") as fh:
        spec = parse_identify(yaml.safe_load(fh), "identify")
    committed = (folder / "README.md").read_text()
    figs = [folder / "figures" / name for name in re.findall(r"\(figures/([^)]+\.png)\)", committed)]
    assert figs, "the committed README links no figures"
    new = report._readme(spec, r, figs, prov, r["wall_s"], OUT).splitlines()
    old = committed.splitlines()
    assert len(new) == len(old)
    for i, (a, b) in enumerate(zip(new, old), start=1):
        # The wall-time record is built from the run log under ``.cache/``, which is not committed:
        # without it (or with a local one) this line differs from the committed README.
        if _is_wall_time(b):
            assert _is_wall_time(a), f"line {i}"
            continue
        assert a == b, f"line {i}"
