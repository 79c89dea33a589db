"""``capri simulate``: JSON output, the figure, and exit code 2 for user mistakes."""

import json

import pytest
from _paths import ROOT

from capri_gym import __version__, get_controller
from capri_gym.cli import main


def _json(capsys, *argv):
    assert main(["simulate", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_json_has_the_metrics_and_the_provenance(capsys):
    out = _json(capsys, "--controller", "sli", "--traj", "1", "--artefacts", "ideal")
    assert out["err1"] == pytest.approx(0.00234, rel=0.05) and out["err2"] == pytest.approx(36.6, rel=0.05)
    assert out["err2_si"] == pytest.approx(out["err2"] * 1e-4)
    assert 0 < out["rms_e12"] < 0.1 and len(out["max_abs_tau"]) == 2
    assert out["diverged"] is False and out["t_diverged"] is None and out["reason"] == ""
    assert out["controller"] == "sli" and out["gains_spec"] == "paper" and out["seed"] == 0
    assert out["gains"] == {"lam1": 50, "lam2": 50, "kd11": 42, "kd22": 6}
    assert out["version"] == __version__ and "git_commit" in out
    assert out["trajectory"]["trajectory"] == "1" and out["saturation"] == [7.5, 7.5]


def test_default_artefacts_are_the_rigs(capsys):
    """Without --artefacts the run has the paper's sensors: SLI err2 of capri-artefacts 7.1 (c)."""
    out = _json(capsys, "--controller", "sli", "--traj", "1")
    assert out["artefacts"] == "paper" and out["substeps"] == 2
    assert out["err2"] == pytest.approx(34.8, rel=0.01)


def test_divergence_is_reported_not_raised(capsys):
    out = _json(capsys, "--controller", "c2", "--saturation", "none", "--T", "2", "--artefacts", "ideal")
    assert out["diverged"] is True and 0.1 < out["t_diverged"] < 0.3 and out["reason"]
    assert out["err2"] is None  # nan is not JSON: null


def test_options_gains_file_and_short_runs(capsys, tmp_path):
    c4 = get_controller("c4")
    path = tmp_path / "tuned.json"
    gains = dict(c4.spec.as_dict(c4.gains("paper", 1)), lam2=20.0)
    path.write_text(json.dumps({"controller": "c4", "gains": gains}))
    out = _json(capsys, "--controller", "c4", "--traj", "2", "--gains", str(path), "--T", "2",
                "--x0", "offset", "--saturation", "15,15", "--substeps", "4")
    assert out["gains"] == gains and out["window"] == [1.0, 2.0] and out["substeps"] == 4
    out = _json(capsys, "--controller", "c2", "--option", "kc=50", "--T", "2")
    assert out["kc"] == 50 and out["diverged"] is False


def test_text_summary_and_plot(capsys, tmp_path):
    figure = tmp_path / "c4.png"
    assert main(["simulate", "--controller", "c4", "--T", "2", "--plot", str(figure)]) == 0
    text = capsys.readouterr().out
    assert "controller c4 on trajectory 1" in text and "err1 =" in text and "completed" in text
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(("argv", "message"), [
    (["--controller", "c5"], "unknown controller 'c5'; allowed: pd, sli, spb, c1, c2, c3, c4"),
    (["--controller", "c4", "--gains", "paper:7"], "expected 'paper'"),
    (["--controller", "c4", "--gains", "missing.json"], "existing JSON file"),
    (["--controller", "c4", "--saturation", "7.5"], "--saturation"),
    (["--controller", "c4", "--x0", "far"], "--x0"),
    (["--controller", "c4", "--option", "kc=50"], "option kc applies to controller(s) c2"),
    (["--controller", "c4", "--option", "kc"], "KEY=VALUE"),
    (["--controller", "c4", "--plot", "figure.pdf"], ".png"),
    (["--controller", "c4", "--seed", "-1"], "seed"),
    (["--controller", "c4", "--artefacts", "nowhere"], "unknown artefact profile"),
    (["--controller", "c4", "--traj", "4"], "4"),
    (["--controller", "c4", "--T", "-1"], "T"),
    (["--controller", "c4", "--T", "abc"], "invalid float"),
    (["--traj", "1"], "--controller"),
    (["--controller", "c4", "--set", "plant.kk=5"], "unknown scenario field 'plant.kk'; allowed: plant.m2"),
    (["--controller", "c4", "--set", "plant.k=-5"], "PlantParams.k must be > 0"),
    (["--controller", "c4", "--set", "plant.k"], "expected DOTTED=VALUE"),
    (["--controller", "c4", "--set", "trajectory=2"], "trajectory is set by --traj"),
    (["--controller", "c4", "--seeds", "0"], "--seeds 0"),
])
def test_bad_input_exits_2_with_one_line(capsys, argv, message):
    assert main(["simulate", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_a_gains_file_for_another_controller_exits_2(capsys, tmp_path):
    path = tmp_path / "c3.json"
    path.write_text(json.dumps({"controller": "c3", "gains": list(get_controller("c3").gains())}))
    assert main(["simulate", "--controller", "c4", "--gains", str(path)]) == 2
    assert "for controller 'c3', not 'c4'" in capsys.readouterr().err


# ---- issue 13: what a new user hit ----------------------------------------------------------------
def test_a_failed_run_says_failed_and_why(capsys):
    """Item 2: SLI with its paper gains on trajectory 2 completes but tracks nothing (err2 > 1e4)."""
    assert main(["simulate", "--controller", "sli", "--traj", "2", "--seed", "0"]) == 0
    text = capsys.readouterr().out
    assert "completed" not in text
    assert "FAILED: err2 = " in text and "above the failure threshold 10000" in text
    out = _json(capsys, "--controller", "sli", "--traj", "2")
    assert out["failed"] is True and out["diverged"] is False


def test_a_user_trajectory_runs_with_paper_1_gains_by_default_and_shows_its_name(capsys, tmp_path):
    """Item 16: the default --gains works on a user trajectory, which is named in the summary."""

    example = ROOT / "configs" / "trajectory_example.yaml"
    assert main(["simulate", "--controller", "sli", "--traj", str(example), "--T", "2"]) == 0
    text = capsys.readouterr().out
    assert "on trajectory two_tone_example (paper:1 (default on a user trajectory" in text
    assert "trajectory ?" not in text
    assert main(["simulate", "--controller", "sli", "--traj", str(example), "--gains", "paper"]) == 2
    assert "--gains paper on user trajectory 'two_tone_example'" in capsys.readouterr().err


def test_plot_says_where_the_figure_went(capsys, tmp_path):
    """Item 15: the PNG's path is printed; its folder is created."""
    figure = tmp_path / "new" / "c4.png"
    assert main(["simulate", "--controller", "c4", "--T", "2", "--plot", str(figure)]) == 0
    assert f"figure: {figure}" in capsys.readouterr().out and figure.is_file()


def test_the_help_gives_the_gains_file_format(capsys):
    """Item 16: the gains-file format (its 'controller' key) is in --help."""
    assert main(["simulate", "--help"]) == 0
    assert '"controller": "sli", "gains":' in " ".join(capsys.readouterr().out.split())


def test_a_gains_file_is_checked_against_the_bounds_it_records(capsys, tmp_path):
    """Item 3: one gains check; a tune run's best.json records its (maybe widened) bounds."""
    gains = {"lam1": 1500.0, "lam2": 50, "kd11": 42, "kd22": 6}
    plain = tmp_path / "plain.json"
    plain.write_text(json.dumps({"controller": "sli", "gains": gains}))
    assert main(["simulate", "--controller", "sli", "--gains", str(plain), "--T", "1"]) == 2
    assert "gain lam1 = 1500 of controller sli is outside its bounds [2, 1000]" in capsys.readouterr().err
    wide = tmp_path / "wide.json"
    wide.write_text(json.dumps({"controller": "sli", "gains": gains, "bounds": {"lam1": [2, 2000]}}))
    assert main(["simulate", "--controller", "sli", "--gains", str(wide), "--T", "1"]) == 0
    capsys.readouterr()
    wide.write_text(json.dumps({"controller": "sli", "gains": gains, "bounds": {"lam1": [2, 1200]}}))
    assert main(["simulate", "--controller", "sli", "--gains", str(wide), "--T", "1"]) == 2
    assert "outside the bounds [2, 1200] its file records" in capsys.readouterr().err


def test_set_reruns_a_study_cell_to_its_bits(capsys):
    """``--set`` gives the scenario of a study cell (the controller believes the plant as set):
    the stiffness study's PD cell at k = 5 on the ideal profile, committed in results.json."""
    rows = json.loads((ROOT / "results/studies/stiffness/results.json").read_text())["rows"]
    row = next(r for r in rows if r["plant.k"] == 5.0 and r["controller"] == "pd" and r["trajectory"] == 1
               and r["artefacts"] == "ideal" and r["gains"] == "frozen")
    out = _json(capsys, "--controller", "pd", "--artefacts", "ideal", "--gains", "paper:1",
                "--set", "plant.k=5.0", "--seeds", "1")
    assert out["err2_mean"] == row["err2_mean"] and out["ic_rms2_mean"] == row["ic_rms2_mean"]
    assert out["set"] == {"plant.k": 5.0} and out["seeds"] == [0]
    # Without --set the plant is the rig's: another number.
    rig = _json(capsys, "--controller", "pd", "--artefacts", "ideal", "--seeds", "1")
    assert rig["err2_mean"] != row["err2_mean"]


def test_seeds_gives_each_seed_and_the_means_over_those_that_did_not_fail(capsys):
    out = _json(capsys, "--controller", "sli", "--T", "2", "--seeds", "2", "--seed", "3")
    one = [_json(capsys, "--controller", "sli", "--T", "2", "--seed", str(s))["err2"] for s in (3, 4)]
    assert out["seeds"] == [3, 4] and out["per_seed"]["err2"] == one
    assert out["err2_mean"] == pytest.approx(sum(one) / 2) and out["n_failed"] == 0
