"""``capri info``: the report and its errors (main(argv) called directly)."""

from capri_gym.cli import main


def test_info_reports_the_flexible_mode_and_feasibility(capsys):
    assert main(["info", "--traj", "1", "--traj", "2"]) == 0
    out = capsys.readouterr().out
    assert "85.977 rad/s" in out and "76.066 rad/s" in out
    assert "trajectory 1 (traj1): feed-forward torque peak (4.32, 3.70) N m" in out
    assert "trajectory 2 (traj2)" in out and "NOT feasible" in out  # 7.77 N m > 7.5 N m briefly


def test_info_with_a_variant_and_no_saturation(capsys):
    assert main(["info", "--variant", "chain50a", "--traj", "2", "--saturation", "none"]) == 0
    out = capsys.readouterr().out
    assert "62.07" in out and "-> feasible" in out


def test_info_bad_input_exit_code_2(capsys):
    assert main(["info", "--variant", "chain99"]) == 2
    assert "unknown plant variant 'chain99'" in capsys.readouterr().err
    assert main(["info", "--traj", "7"]) == 2
    assert "unknown trajectory spec" in capsys.readouterr().err
    assert main(["info", "--saturation", "7.5"]) == 2
    assert "--saturation '7.5'" in capsys.readouterr().err
    assert main(["nonsense"]) == 2


def test_fields_lists_every_set_name_with_its_default(capsys):
    from capri_gym.scenario import Scenario

    assert main(["info", "--fields"]) == 0
    out = capsys.readouterr().out
    names = [ln.split()[0] for ln in out.splitlines() if ln.strip()]
    assert names == list(Scenario.fields())
    assert "  plant.k" in out and "50.0" in out.split("plant.k", 1)[1].splitlines()[0]
