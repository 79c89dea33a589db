"""``capri reproduce``: section-11 oracle (real 20 s runs), scorecard rules on known inputs,
report writer (tables, links, data files), provenance, configuration and command line."""

import json
import re

import numpy as np
import pytest
import yaml

from capri_gym.cli import main
from capri_gym.config import config_dir
from capri_gym.reproduce import load_repro_config, plan, reproduce, run_matrix
from capri_gym.reproduce.config import TransientConfig
from capri_gym.reproduce.figures import envelope
from capri_gym.reproduce.findings import FINDINGS, NA, NOT, PARTLY, REPRODUCED, combine, fmt, scorecard
from capri_gym.reproduce.summary import Transient, paper_value, paper_view, transient_times
from capri_gym.reproduce.tables import reference_rows

CFG = load_repro_config()
TH = CFG.scorecard
JUDGE = {f.key: f.judge for f in FINDINGS}


# ---- the oracle: capri-model.md section 11, real 20 s runs -------------------------------------
@pytest.fixture(scope="module")
def ideal20():
    cfg = CFG.replace(controllers=("pd", "sli", "spb", "c1", "c3", "c4"), artefacts=("ideal",),
                      transient=TransientConfig(controllers=()))
    assert cfg.T == 20.0
    return run_matrix(cfg)


def test_ideal_rigid_rows_match_section_11_within_5_percent(ideal20):
    rows = [r for r in reference_rows(ideal20, "ideal") if r["controller"] in ("pd", "sli", "spb")]
    assert len(rows) == 2 * 11  # 10 tabulated columns + PD traj 2 with traj-1 gains, no saturation
    for r in rows:
        assert r["simulated"] is not None, r
        assert abs(r["deviation_pct"]) < 5.0, r


def test_flexible_controllers_converge_on_every_column(ideal20):
    for o in ideal20.outcomes.values():
        if o.run.controller in ("c1", "c3", "c4"):
            assert not o.metrics["failed"][0] and not o.metrics["diverged"][0], o.run
            assert o.metrics["rms_e12"][0] < 5e-3 and o.metrics["err2"][0] < 2.0, o.run


# ---- the scorecard rules ------------------------------------------------------------------------
def _row(err2, failed=False, **extra):
    return {"failed": failed, "err1": None if failed else 0.1, "err2": None if failed else err2, **extra}


def test_rules_say_reproduced_on_the_papers_own_tables():
    verdicts = {f.key: v.status for f, v in scorecard(paper_view(CFG), {}, TH)}
    assert verdicts == {"c2_c3": REPRODUCED, "sli_invariant": REPRODUCED, "c1_traj3": REPRODUCED,
                        "pd_poor": REPRODUCED, "spb_traj2": REPRODUCED, "c3_c4": REPRODUCED,
                        "inputs": NA, "transients": NA}


def test_combine_all_none_some_and_unknown():
    assert combine({"a": True, "b": None}, "").status == REPRODUCED
    assert combine({"a": False, "b": False}, "").status == NOT
    assert combine({"a": True, "b": False}, "").status == PARTLY
    assert combine({"a": None}, "").status == NA


@pytest.mark.parametrize("own, g1, expected", [
    (_row(93.0), _row(None, True), REPRODUCED),
    (_row(10.0), _row(25.0), PARTLY),          # >= 2x worse, not failing
    (_row(None, True), _row(None, True), PARTLY),
    (_row(0.021), _row(0.005), NOT),           # the nominal model
])
def test_c1_trajectory_3_rule(own, g1, expected):
    assert JUDGE["c1_traj3"]({("c1", "3/3"): own, ("c1", "3/1"): g1}, {}, TH).status == expected


@pytest.mark.parametrize("t2, pd2, expected", [(1300.0, 360.0, REPRODUCED), (125.0, 5284.0, PARTLY),
                                               (20.0, 5284.0, NOT), (None, 360.0, REPRODUCED)])
def test_spb_trajectory_2_rule(t2, pd2, expected):
    view = {("spb", "1/1"): _row(17.8), ("spb", "2/2"): _row(t2, t2 is None), ("pd", "2/2"): _row(pd2)}
    assert JUDGE["spb_traj2"](view, {}, TH).status == expected


def test_pd_rule_counts_its_three_sub_claims():
    errs = {"sli": (36, 232, 18), "c4": (0.003, 0.004, 0.001)}
    others = {(c, f"{t}/{t}"): _row(e) for c, es in errs.items() for t, e in zip((1, 2, 3), es)}
    good = {("pd", "1/1"): _row(220.0), ("pd", "2/2"): _row(5284.0), ("pd", "3/3"): _row(54.0)}
    assert JUDGE["pd_poor"]({**others, **good}, {}, TH).status == REPRODUCED
    bad = {**good, ("pd", "3/3"): _row(None, True)}  # unstable and not better on 3
    v = JUDGE["pd_poor"]({**others, **bad}, {}, TH)
    assert v.status == PARTLY and v.checks["poor on trajectories 1 and 2"]
    assert not v.checks["better on trajectory 3"]


def test_inputs_rule_counts_relations():
    def rows(chat):
        return {(c, f"{t}/{t}"): _row(1.0, chattering2=chat[c], ic_peak2=10 * chat[c])
                for c in chat for t in (1, 3)}
    more = {"pd": 0.01, "sli": 0.03, "spb": 0.04, "c1": 0.6, "c3": 0.24, "c4": 0.1}
    assert JUDGE["inputs"](rows(more), {}, TH).status == REPRODUCED
    ideal = {"pd": 0.008, "sli": 0.006, "spb": 0.0058, "c1": 0.004, "c3": 0.004, "c4": 0.004}
    assert JUDGE["inputs"](rows(ideal), {}, TH).status == NOT
    half = dict(more, c3=0.005, c4=0.005)
    assert JUDGE["inputs"](rows(half), {}, TH).status == PARTLY


def test_transient_rule_band_and_err2():
    def tr(t, e0=10.0, e1=10.2, failed=False):
        return Transient(np.array([t]), e0, e1, failed)
    times = {"pd": 0.67, "sli": 0.27, "spb": 1.01, "c1": 0.21, "c3": 0.21, "c4": 0.23}  # section 11
    ok = {c: tr(t) for c, t in times.items()}
    assert JUDGE["transients"]({}, ok, TH).status == REPRODUCED
    assert JUDGE["transients"]({}, dict(ok, c1=tr(20.0, failed=True)), TH).status == NOT  # fails both
    assert JUDGE["transients"]({}, dict(ok, c3=tr(4.7)), TH).status == PARTLY
    assert JUDGE["transients"]({}, {}, TH).status == NA


def test_c3_c4_rule_uses_a_floor_for_sampling_level_errors():
    view = {("c3", "1/1"): _row(0.0011, ic_rms2=0.41, chattering2=0.243),
            ("c4", "1/1"): _row(0.0031, ic_rms2=0.41, chattering2=0.104),
            ("c3", "3/3"): _row(0.0013, ic_rms2=0.4, chattering2=0.109),
            ("c4", "3/3"): _row(0.0007, ic_rms2=0.4, chattering2=0.0884)}
    assert JUDGE["c3_c4"](view, {}, TH).status == REPRODUCED
    view[("c3", "1/1")] = _row(188.0, ic_rms2=0.76, chattering2=0.243)
    assert JUDGE["c3_c4"](view, {}, TH).status == PARTLY


def test_paper_values_as_printed():
    assert paper_value(CFG, "c3", "err1", "2/1") is None  # missing in the source
    assert paper_value(CFG, "c1", "err2", "3/1") == "x" and paper_value(CFG, "c1", "err2", "3/3") == 93
    assert paper_value(CFG, "pd", "err2", "2/1") == 1000 and paper_value(CFG, "pd", "err2", "1/1") == 84.5
    assert paper_value(CFG, "pd", "err2", "1/2") is None
    assert fmt(108.3, 2) == "110" and fmt(5284.0) == "5280" and fmt(None) == "x" and fmt(0.00234) == "0.00234"


def test_transient_times_and_envelope():
    t = np.arange(2001) * 1e-3
    zero = np.zeros((2, t.size))
    off = np.vstack([0.4 * np.exp(-t / 0.1), np.full(t.size, np.nan)])
    times = transient_times(zero, off, 1e-3, 0.02)
    assert times[0] == pytest.approx(0.1 * np.log(20), abs=2e-3) and np.isnan(times[1])
    y = np.sin(40 * t) + (t == t[1234])
    te, ye = envelope(t, y, bins=100)
    assert ye.shape == (200,) and ye.max() == y.max() and ye.min() == y.min() and te[0] < te[-1]


# ---- configuration ------------------------------------------------------------------------------
def test_plan_runs_identical_gains_once_and_adds_transients():
    p = plan(CFG)
    assert p.resolve("spb", "2/1") == "2/2" and p.resolve("pd", "3/1") == "3/3"
    assert p.resolve("c1", "3/1") == "3/1" and p.resolve("c3", "2/1") == "2/1"
    labels = [r.label for r in p.runs]
    assert len(labels) == len(set(labels))
    assert {f"{c}_t1_g1_offset" for c in CFG.transient.controllers} <= set(labels)
    assert "c2_t1_g1_offset" not in labels and "pd_t2_g1_extra0" in labels


def test_config_is_strict(tmp_path):
    data = yaml.safe_load((config_dir() / "reproduce.yaml").read_text())
    data["experiment"]["seed"] = 3
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ValueError, match="seed"):
        load_repro_config(bad)
    with pytest.raises(ValueError, match="unknown controller"):
        CFG.replace(controllers=("pd", "c9"))


# ---- the report writer and the command line -----------------------------------------------------
@pytest.fixture(scope="module")
def small(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    cfg = CFG.replace(controllers=("pd", "c4"), trajectories=(1, 3), T=2.0, seeds=2,
                      transient=TransientConfig(controllers=("pd", "c4"), figure_T=1.0))
    return reproduce(cfg, out, command="capri reproduce (test)"), out


def test_report_has_tables_links_and_data(small):
    report, out = small
    text = (out / "README.md").read_text()
    for heading in ("## Findings scorecard", "### Table 1 (trajectories 1 and 2)",
                    "### Table 2 (trajectory 3)", "## Transients (Figs 21-32)", "## Figures",
                    "## Inputs per run", "## Provenance"):
        assert heading in text
    assert "| controller | err1 (traj.1) | err2 (traj.1) | err1 (traj.2) | err2 (traj.2) |" in text
    assert "**84.5**" in text and "**360** (**1000**)" in text and "Wall time of the whole run" in text
    links = re.findall(r"\]\((figures/[^)]+\.png)\)", text)
    assert links and all((out / link).is_file() for link in links)
    expected = {"figures/pd_traj1.png", "figures/c4_traj3.png", "figures/c4_transient_paper.png"}
    assert expected <= set(report.figures)
    for name in ("results.json", "runs.csv", "seeds.csv", "scorecard.csv"):
        assert (out / name).is_file()
    seeds = (out / "seeds.csv").read_text().splitlines()
    assert seeds[0].startswith("case,run,controller") and len(seeds) > 10


def test_provenance_and_choices_are_recorded(small):
    _, out = small
    data = json.loads((out / "results.json").read_text())
    prov = data["provenance"]
    assert prov["command"] == "capri reproduce (test)" and prov["git"]["commit"]
    assert prov["versions"]["numpy"] and prov["seeds"] == {"ideal": [0], "paper": [0, 1]}
    rows = {(r["register"], r["topic"]): r["value"] for group in prov["choices"].values() for r in group}
    assert rows[("M5", "pd: gain_scale")] == 0.25 and rows[("M14", "c4: c4_base")] == "p12d"
    assert any(k[0] == "M8" and v == "literal" for k, v in rows.items())
    assert any(k[0] == "M7" and v == [7.5, 7.5] for k, v in rows.items())
    assert any(k[0] == "A5" and "rad/s" in str(v) for k, v in rows.items())
    assert set(data["scorecard"]) == {"paper_tables", "ideal", "paper"}
    run = next(r for r in data["runs"] if r["run"] == "c4_t1_g1" and r["case"] == "paper")
    assert len(run["per_seed"]["chattering2"]) == 2 and run["mean"]["chattering2"] > 0


def test_command_line_runs_and_rejects_mistakes(tmp_path, capsys):
    data = yaml.safe_load((config_dir() / "reproduce.yaml").read_text())
    data["experiment"].update(controllers=["pd"], trajectories=[1], T=1.0, extra=[],
                              transient={"controllers": ["pd"], "figure_T": 0.5})
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(yaml.safe_dump(data))
    out = tmp_path / "out"
    assert main(["reproduce", "--config", str(cfg), "--out", str(out), "--seeds", "1", "--quiet",
                 "--no-figures"]) == 0
    assert (out / "README.md").is_file() and "wrote" in capsys.readouterr().out
    assert main(["reproduce", "--config", str(cfg), "--seeds", "0", "--out", str(out)]) == 2
    assert main(["reproduce", "--config", str(cfg), "--artefacts", "nosuch", "--out", str(out)]) == 2
