"""The study engine: strict study files, the cell cache (resume, edits), the local pool
against a real Dask LocalCluster, the nominal point against results/paper, quick variants."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from _paths import ROOT

from tuning.experiments.studies.cells import plan_cells, run_study_cells
from tuning.experiments.studies.run import run_named_study
from tuning.experiments.studies.spec import DERIVED, load_study


def _write(tmp_path: Path, data: dict, name: str = "mystudy") -> Path:
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _small(**over) -> dict:
    data = {
        "title": "t",
        "question": "q?",
        "axes": {"plant.k": [20.0, 50.0]},
        "nominal": {"plant.k": 50.0},
        "controllers": ["sli"],
        "trajectories": [1],
        "artefacts": ["paper"],
        "seeds": 2,
        "scenario": {"sim.T": 1.0},
        "report": {"kind": "stiffness"},
        "gains": {"frozen": "paper:1", "retune": {"trials": 3, "batch_size": 3, "seeds": 1}},
    }
    data.update(over)
    return data


# ---- strict validation ------------------------------------------------------------------------
@pytest.mark.parametrize(
    "over, needle",
    [
        ({"axis": {"plant.k": [1.0]}}, "unknown key(s) of study"),
        ({"axes": {"plant.kk": [20.0]}}, "plant.kk"),
        ({"axes": {"plant.k": [-5.0]}}, "PlantParams.k must be > 0"),
        ({"axes": {"artefacts.potentiometer.sigma": [-1.0]}}, "sigma"),
        ({"axes": {"sim.period": [0.0003]}}, "multiple of Ts"),
        ({"controllers": ["sli", "c9"]}, "unknown controller(s) ['c9']"),
        ({"axes": {"plant.k": {"log": [0.0, 10.0], "points": 3}}}, "log grid needs 0 < low"),
        ({"axes": {"plant.k": {"log": [1.0, 10.0]}}}, "points must be an integer"),
        ({"design": "latin"}, "design='latin'; allowed"),
        ({"gains": {"frozen": "tuned"}}, "gains.frozen='tuned'"),
        ({"gains": {"retune": {"trials": 0}}}, "gains.retune.trials must be an integer >= 1"),
        ({"gains": {"retune": {"budget": 3}}}, "gains.retune"),
        ({"gains": {"retune": {"storage": "mysql://x"}}}, "mysql"),
        ({"sweeps": [{"axes": {"plant.k": [20.0]}}]}, "either sweeps or axes"),
        (
            {
                "sweeps": [{"design": "sobol", "draws": 6, "axes": {"plant.k": {"range": [0.9, 1.1]}}}],
                "axes": None,
                "gains": {"retune": None},
            },
            "power of 2",
        ),
        ({"seeds": 0}, "seeds must be an integer >= 1"),
        ({"trajectories": [7]}, "trajectory"),
    ],
)
def test_bad_study_file_is_one_line_error_before_anything_runs(tmp_path, over, needle):
    data = _small(**over)
    data = {k: v for k, v in data.items() if v is not None}
    path = _write(tmp_path, data)
    with pytest.raises(ValueError) as exc:
        run_named_study(str(path), out=tmp_path / "out", progress=False)
    msg = str(exc.value)
    assert needle in msg and "\n" not in msg
    assert not (tmp_path / "out").exists()


def test_sampled_design_refuses_retune(tmp_path):
    data = _small(
        axes=None,
        sweeps=[
            {
                "name": "mc",
                "design": "random",
                "draws": 3,
                "axes": {"plant.k": {"range": [0.9, 1.1], "relative": True}},
            }
        ],
    )
    with pytest.raises(ValueError, match="retune needs grid or oat"):
        load_study(_write(tmp_path, {k: v for k, v in data.items() if v is not None}))


def test_points_grid_snaps_to_nominal_and_waves_go_outward(tmp_path):
    spec = load_study(_write(tmp_path, _small(axes={"plant.k": {"log": [5.0, 500.0], "points": 13}})))
    ks = [p.values["plant.k"] for p in spec.points()]
    assert len(ks) == 13 and ks[6] == 50.0 and ks[0] == 5.0
    cells = plan_cells(spec)
    waves = {c.point.values["plant.k"]: (c.wave, c.neighbour) for c in cells}
    assert waves[50.0] == (0, None)
    assert waves[5.0][0] == 6 and waves[5.0][1].values["plant.k"] == pytest.approx(ks[1])
    assert waves[500.0][1].values["plant.k"] == pytest.approx(ks[11])


def test_derived_encoder_axis_quantises_at_one_count(tmp_path):
    from capri_gym.scenario import Scenario

    ov = DERIVED["sensors.p12_encoder_lines"](1000)
    pot = Scenario().replace(**ov).artefacts.potentiometer
    step = np.radians(pot.travel_deg) / 2**pot.bits
    assert step == pytest.approx(2 * np.pi / 4000) and pot.sigma == 0.0


# ---- the cache ----------------------------------------------------------------------------------
def _results(cells):
    return {c.key: {k: v for k, v in r.items() if k != "wall_s"} for c, r in cells}


def test_edited_study_recomputes_only_what_changed(tmp_path):
    cache = tmp_path / "cache"
    spec = load_study(_write(tmp_path, _small()))
    first, s1 = run_study_cells(spec, cache, progress=False)
    assert (s1.computed, s1.cached) == (2, 0)
    again, s2 = run_study_cells(spec, cache, progress=False)
    assert (s2.computed, s2.cached) == (0, 2) and _results(again) == _results(first)
    spec3 = load_study(_write(tmp_path, _small(axes={"plant.k": [20.0, 50.0, 100.0]})))
    _, s3 = run_study_cells(spec3, cache, progress=False)
    assert s3.cached == 2 and [k[0] for k in s3.computed_keys] == ["main[2]"]
    spec4 = load_study(_write(tmp_path, _small(seeds=3)))  # every cell's seeds changed
    _, s4 = run_study_cells(spec4, cache, progress=False)
    assert s4.computed == 2


def test_editing_a_kernel_source_invalidates_the_study_cache(tmp_path, monkeypatch):
    """The cell hash holds the digest of the code that computes the cell: after an edit to a
    compiled kernel's source the same study recomputes every cell instead of reading old ones."""
    import shutil

    from capri_gym import sources
    from tuning.experiments.studies import cells as cells_module

    root = tmp_path / "src"
    for package in sources.PACKAGES:
        shutil.copytree(ROOT / package, root / package, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(cells_module, "code_digest", lambda names: sources.code_digest(names, root=root))
    cache = tmp_path / "cache"
    spec = load_study(_write(tmp_path, _small()))
    _, s1 = run_study_cells(spec, cache, progress=False)
    _, s2 = run_study_cells(spec, cache, progress=False)
    assert (s1.computed, s2.cached) == (2, 2)
    kernels = root / "capri_gym/sim/kernels.py"
    kernels.write_text(kernels.read_text(encoding="utf-8") + "\n# an edit\n", encoding="utf-8")
    sources._digest.cache_clear()
    _, s3 = run_study_cells(spec, cache, progress=False)
    assert (s3.computed, s3.cached) == (2, 0)


def test_killed_study_restarts_without_recomputing_a_finished_cell(tmp_path):
    data = _small(axes={"plant.k": [10.0, 20.0, 35.0, 50.0, 70.0, 100.0, 200.0]}, controllers=["sli", "c4"])
    path = _write(tmp_path, data)
    cache = tmp_path / "cache"
    code = (
        "import sys; from pathlib import Path; from tuning.experiments.studies.cells import run_study_cells; "
        "from tuning.experiments.studies.spec import load_study; "
        f"run_study_cells(load_study({str(path)!r}), Path({str(cache)!r}), progress=False)"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, start_new_session=True)
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and len(list(cache.glob("*.json"))) < 3 and proc.poll() is None:
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    done = {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in cache.glob("*.json")}
    assert 3 <= len(done) < 14, f"{len(done)} cells finished before the kill"
    cells, stats = run_study_cells(load_study(path), cache, progress=False)
    assert stats.cached == len(done) and stats.computed == 14 - len(done)
    for p, (mtime, content) in done.items():
        assert p.stat().st_mtime_ns == mtime and p.read_bytes() == content


# ---- executors ----------------------------------------------------------------------------------
def test_dask_local_cluster_gives_the_local_pool_numbers(tmp_path):
    from distributed import LocalCluster

    spec = load_study(_write(tmp_path, _small(controllers=["sli", "c4"])))
    local, _ = run_study_cells(spec, tmp_path / "pool", workers=2, progress=False)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        dask, stats = run_study_cells(
            spec, tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False
        )
    assert stats.computed == 4
    assert _results(dask) == _results(local)


def test_unreachable_scheduler_is_a_one_line_error(tmp_path):
    spec = load_study(_write(tmp_path, _small()))
    with pytest.raises(ValueError, match="no Dask scheduler answered"):
        run_study_cells(spec, tmp_path / "c", scheduler="tcp://127.0.0.1:9", progress=False)


# ---- the nominal point is results/paper -----------------------------------------------------------
def _paper_seeds() -> dict[tuple[str, str, int], dict[str, str]]:
    with (ROOT / "results" / "paper" / "seeds.csv").open() as fh:
        return {(r["case"], r["run"], int(r["seed"])): r for r in csv.DictReader(fh) if r["x0"] == "zero"}


def test_nominal_point_reproduces_results_paper(tmp_path):
    """The nominal cells are the reproduction's runs: bit for bit what ``capri reproduce``'s
    batched call gives at this commit, and results/paper (written at an older commit, whose
    last bits differ for a few runs) to 1e-9."""
    from capri_gym import rollout_batch

    data = _small(
        axes={"plant.k": [50.0]},
        controllers=["sli", "c4", "pd"],
        trajectories=[1, 2],
        artefacts=["ideal", "paper"],
        seeds=8,
        scenario={},
        gains={"frozen": "paper:1", "retune": None},
    )
    cells, _ = run_study_cells(load_study(_write(tmp_path, data)), tmp_path / "c", progress=False)
    paper = _paper_seeds()
    checked = 0
    for cell, res in cells:
        seeds = res["seeds"]
        b = rollout_batch(cell.controller, "paper:1", cell.trajectory, seeds, artefacts=cell.artefacts)
        run = f"{cell.controller}_t{cell.trajectory}_g1"
        for i, seed in enumerate(seeds):
            row = paper[(cell.artefacts, run, seed)]
            for m in ("err1", "err2", "chattering2", "ic_rms2"):
                got = res["frozen"]["metrics"][m][i]
                assert got == b.metrics[m][i], (cell.key, seed, m)
                assert got == pytest.approx(float(row[m]), rel=1e-9, abs=0), (cell.key, seed, m)
            checked += 1
    assert checked == 3 * 2 * (1 + 8)


# ---- the quick variants and the command ------------------------------------------------------------
@pytest.mark.parametrize("name", ["stiffness", "period", "sensors", "uncertainty"])
def test_quick_variant_writes_a_report(tmp_path, name):
    import argparse

    from tuning.experiments.studies.command import add_arguments, run

    p = argparse.ArgumentParser()
    add_arguments(p)
    assert (
        run(p.parse_args([name, "--quick", "--out", str(tmp_path / name), "--workers", "1", "--no-progress"]))
        == 0
    )
    out = tmp_path / name
    readme = (out / "README.md").read_text()
    assert "## The question" in readme and "## Fixed gains (question 5)" in readme
    assert "capri study " + name + " --quick" in readme
    data = json.loads((out / "results.json").read_text())
    assert data["rows"] and data["study"] == name
    assert list((out / "figures").glob("*.png"))
    assert json.loads((out / "provenance.json").read_text())["git"]["commit"]


def test_restarts_give_the_winner_and_an_interval_over_restarts_and_seeds(tmp_path):
    from tuning.experiments.studies.table import table

    retune = {"trials": 3, "batch_size": 3, "seeds": 1, "restarts": 2}
    data = _small(axes={"plant.k": [50.0]}, seeds=2, gains={"frozen": "paper:1", "retune": retune})
    spec = load_study(_write(tmp_path, data))
    cells, _ = run_study_cells(spec, tmp_path / "cache", progress=False)
    (cell, res), = cells
    objectives = [r["tuning_objective"] for r in res["restarts"]]
    assert len(objectives) == 2 and res["tuning"]["restart"] == int(np.argmin(objectives))
    assert res["retuned"] == {k: res["restarts"][res["tuning"]["restart"]][k] for k in ("gains", "metrics")}
    rows = {r["gains"]: r for r in table(spec, cells)}
    assert rows["retuned"]["interval"] == "2 restarts x 2 seeds" and rows["frozen"]["interval"] == "2 seeds"
    for r in rows.values():
        assert r["err2_lo"] <= r["err2_hi"] and len(r["err2_seeds"]) == 2
    assert len(rows["retuned"]["restart_err2_means"]) == 2
