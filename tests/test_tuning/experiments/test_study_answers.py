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
from tuning.experiments.studies.table import read_rows

STUDIES = ("stiffness", "stiffness_models", "period", "sensors", "uncertainty")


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
    rows = read_rows(folder / "results.json")  # as --report-only reads them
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


def test_report_only_rewrites_a_report_from_its_table_and_keeps_the_runs_record(tmp_path):
    import shutil

    from tuning.experiments.studies.run import rewrite_report

    folder = tmp_path / "stiffness"
    shutil.copytree(ROOT / "results" / "studies" / "stiffness", folder)
    before = json.loads((folder / "results.json").read_text())
    run_prov = json.loads((folder / "provenance.json").read_text())
    rewrite_report("stiffness", out=folder)
    after = json.loads((folder / "results.json").read_text())
    assert after["rows"] == before["rows"] and after["answer"] == before["answer"]
    prov = json.loads((folder / "provenance.json").read_text())
    assert prov["git"] == run_prov["git"] and prov["time_utc"] == run_prov["time_utc"]
    assert prov["report"]["command"][-1] == "--report-only"
    readme = (folder / "README.md").read_text()
    assert readme.count("rewritten from the table in `results.json`") == 1
    assert [ln for ln in readme.splitlines() if ln.startswith("Wall time")] == \
        [ln for ln in (ROOT / "results/studies/stiffness/README.md").read_text().splitlines()
         if ln.startswith("Wall time")]


def test_report_only_refuses_a_table_of_another_study_file(tmp_path):
    import shutil

    from tuning.experiments.studies.run import rewrite_report

    folder = tmp_path / "period"
    shutil.copytree(ROOT / "results" / "studies" / "period", folder)
    stored = json.loads((folder / "results.json").read_text())
    stored["study_file"]["seeds"] = 2
    (folder / "results.json").write_text(json.dumps(stored))
    with pytest.raises(ValueError, match="study file differs"):
        rewrite_report("period", out=folder)
    with pytest.raises(ValueError, match="no results.json"):
        rewrite_report("period", out=tmp_path / "nowhere")


def _by_hand(readme: str) -> list[tuple[dict, list[str]]]:
    """(the row's key, the command's arguments after ``capri``) of every cell the report reruns."""
    import re
    import shlex

    out, key = [], None
    for ln in readme.split("## Rerun one cell by hand", 1)[1].splitlines():
        m = re.match(r"- (\w+), point (\S+), trajectory (\S+), (\S+) sensors:", ln)
        if m:
            key = {"controller": m[1].lower(), "point": m[2], "trajectory": m[3], "artefacts": m[4]}
        elif ln.strip().startswith("capri simulate"):
            out.append((key, shlex.split(ln.strip())[1:]))
    return out


@pytest.mark.parametrize("name", STUDIES)
def test_a_cell_reruns_by_hand_from_its_report_to_its_numbers(name, capsys):
    """The `capri simulate --set ...` commands a committed report prints give that report's rows,
    to the bit (the frozen gains)."""
    from capri_gym.cli import main

    folder = ROOT / "results" / "studies" / name
    rows = json.loads((folder / "results.json").read_text())["rows"]
    found = _by_hand((folder / "README.md").read_text())
    assert len(found) == len({r["artefacts"] for r in rows})
    for key, argv in found:
        row = next(r for r in rows if r["gains"] == "frozen" and all(str(r[k]) == v for k, v in key.items()))
        assert main(argv) == 0
        out = json.loads(capsys.readouterr().out)
        for k in ("err2_mean", "err1_mean", "chattering2_mean", "ic_rms2_mean", "sat_frac2_mean", "n_failed"):
            assert out[k] == row[k], (name, key, k)


def test_model_dependence_names_the_stages_a_conclusion_depends_on():
    from tuning.experiments.studies.answers.common import dependence_lines, differing_stages

    assert differing_stages("all_nosat") == ["tachometers"]
    fitted = "results/studies/identify/fitted_profile.yaml"
    assert set(differing_stages(str(ROOT / fitted))) == \
        {"potentiometer", "velocity", "tachometers", "delay_s", "friction"}
    models = ["paper", "all_nosat", str(ROOT / fitted)]
    wins = {"paper": "5-73.4", "all_nosat": "5-500", models[2]: "5-73.4"}
    never = {m: "nowhere" for m in models}
    lines = dependence_lines({"C4 beats SLI by 2x at k": wins, "SLI fails at k": never}, models)
    table = {ln.split(" | ")[0].lstrip("| "): ln.rstrip(" |").split(" | ")[-1] for ln in lines
             if ln.startswith(("| C4", "| SLI"))}
    assert table == {"C4 beats SLI by 2x at k": "depends on tachometers (`all_nosat`)",
                     "SLI fails at k": "holds under every model"}
    assert "not measured here" in dependence_lines({}, ["paper"])[-1]


def test_a_study_under_two_rig_models_labels_each_conclusion(tmp_path):
    """A small stiffness study on the default profile and without tachometer clipping: the
    answer carries the model-dependence table, every row labelled."""
    import yaml

    from tuning.experiments.studies.cells import run_study_cells
    from tuning.experiments.studies.table import table

    data = {"title": "t", "question": "q?", "axes": {"plant.k": [20.0, 50.0]}, "nominal": {"plant.k": 50.0},
            "controllers": ["sli", "c4"], "trajectories": [1], "artefacts": ["paper", "all_nosat"],
            "seeds": 2,
            "scenario": {"sim.T": 1.0}, "report": {"kind": "stiffness"}, "gains": {"frozen": "paper:1"}}
    path = tmp_path / "models.yaml"
    path.write_text(yaml.safe_dump(data))
    spec = load_study(path)
    cells, _ = run_study_cells(spec, tmp_path / "cache", progress=False)
    section = answers.answer("stiffness", spec, table(spec, cells))
    rows = [ln for ln in section.lines if ln.startswith("| traj1: ")]
    assert len(rows) == 2  # C4's 2x wins and SLI's failures (the other designs are not in this study)
    assert all("| 20" in ln for ln in rows)  # a value under each model
    assert all(ln.rstrip(" |").endswith(("holds under every model", "depends on tachometers (`all_nosat`)"))
               for ln in rows)


def test_the_committed_index_is_generated_from_the_committed_tables():
    from tuning.experiments.studies.index import index_lines

    root = ROOT / "results" / "studies"
    assert (root / "README.md").read_text() == "\n".join(index_lines(root))


def test_the_sensitivity_claim_holds_only_beyond_both_rate_intervals():
    from tuning.experiments.studies.answers.uncertainty import _verdict

    def case(rate_c, rate_ref, n=288):
        return {"c3": {"draws": n, "not_usable_rate": rate_c, "p90_ratio": 2.0},
                "sli": {"draws": n, "not_usable_rate": rate_ref, "p90_ratio": 1.0}}

    assert _verdict(case(0.95, 0.22), "c3", "sli") == "more"
    assert _verdict(case(0.08, 0.22), "c3", "sli") == "not more"
    assert _verdict(case(0.19, 0.23), "c3", "sli") == "too close to call"
    assert _verdict(case(0.30, 0.22, n=20), "c3", "sli") == "too close to call"  # few draws: wide
    assert _verdict(case(1.0, 1.0), "c3", "sli") == "more"  # both always fail: the ratio decides


def test_the_sobol_sample_size_check_shrinks_the_intervals_and_finds_a_clear_top_parameter():
    """On y = 4 x1 + x2 (x3 inert) the total index of x1 is the largest and its interval clears
    x2's at N = 256; the prefixes N/4 and N/2 are SALib's own samples of that size."""
    from types import SimpleNamespace

    import numpy as np
    from SALib.sample import sobol

    from tuning.experiments.studies.answers.uncertainty import _sample_size
    from tuning.experiments.studies.spec import salib_problem

    axes = [SimpleNamespace(field=f"x{i}", bounds=(0.0, 1.0)) for i in (1, 2, 3)]
    sweep = SimpleNamespace(axes=axes, design="sobol", draws=256, seed=0)
    X = sobol.sample(salib_problem(sweep), 256, calc_second_order=False, seed=0)
    assert np.array_equal(sobol.sample(salib_problem(sweep), 64, calc_second_order=False, seed=0), X[:64 * 5])
    y = 4 * X[:, 0] + X[:, 1]
    rows = [{a.field: float(x) for a, x in zip(axes, row)} for row in X]
    res = _sample_size(sweep, rows, y)
    assert [s["n"] for s in res["steps"]] == [64, 128, 256]
    assert all(s["top"] == "x1" for s in res["steps"])
    assert res["separated"] and res["n_separate"] is None
    assert res["steps"][-1]["max_conf"] < res["steps"][0]["max_conf"]  # more samples, narrower
