"""``tune`` workers on a real PostgreSQL server (Debian's ``postgresql`` package).

The fixture creates a throwaway cluster in a temporary folder with the server's own
``initdb``/``pg_ctl`` (``/usr/lib/postgresql/*/bin``), listening on 127.0.0.1 at a free port,
run by the ``postgres`` OS user when the tests run as root (the server refuses root). It is
skipped only when the server binaries are absent (``apt-get install -y postgresql``).
"""

from __future__ import annotations

import glob
import json
import os
import pwd
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import optuna
import pytest
from _paths import ROOT

from tuning.engine.loops import Heartbeat as _Heartbeat
from tuning.storage import open_storage, parse_storage

COMPLETE = (optuna.trial.TrialState.COMPLETE,)


def _server_bin() -> Path | None:
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
    if found:
        return Path(found[-1]).parent
    which = shutil.which("initdb")
    return Path(which).resolve().parent if which else None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def postgres_url() -> Iterator[str]:
    """``postgresql+psycopg://tune@127.0.0.1:PORT/tune`` of a fresh cluster."""
    bindir = _server_bin()
    if bindir is None:
        msg = ("PostgreSQL server binaries not found (no /usr/lib/postgresql/*/bin/initdb): "
               "apt-get install -y postgresql")
        print(msg)
        if os.environ.get("CI"):  # .ci/run installs the server: a skip there would hide a failure
            pytest.fail(msg)
        pytest.skip(msg)
    import psycopg

    root = Path(tempfile.mkdtemp(prefix="capri-pg-"))
    prefix: list[str] = []
    if os.geteuid() == 0:  # the server refuses to run as root: use Debian's postgres user
        name = "postgres"
        try:
            user = pwd.getpwnam(name)
        except KeyError:  # binaries without the package's user: make a dedicated one
            name = "capri-pg"
            subprocess.run(["useradd", "--system", "--no-create-home", name], check=False)
            user = pwd.getpwnam(name)
        os.chown(root, user.pw_uid, user.pw_gid)
        prefix = ["runuser", "-u", name, "--"]
    data, port = root / "data", _free_port()
    subprocess.run([*prefix, str(bindir / "initdb"), "-D", str(data), "-A", "trust", "-U", "tune",
                    "-E", "UTF8", "--no-sync"], check=True, capture_output=True)
    opts = f"-p {port} -k {root} -c listen_addresses=127.0.0.1 -c fsync=off -c max_connections=50"
    subprocess.run([*prefix, str(bindir / "pg_ctl"), "-D", str(data), "-l", str(root / "server.log"), "-w",
                    "-t", "60", "-o", opts, "start"], check=True, capture_output=True)
    try:
        with psycopg.connect(f"postgresql://tune@127.0.0.1:{port}/postgres", autocommit=True) as conn:
            conn.execute("CREATE DATABASE tune")
        yield f"postgresql+psycopg://tune@127.0.0.1:{port}/tune"
    finally:
        subprocess.run([*prefix, str(bindir / "pg_ctl"), "-D", str(data), "-m", "immediate", "stop"],
                       capture_output=True)
        shutil.rmtree(root, ignore_errors=True)


def _env() -> dict[str, str]:
    root = str(ROOT)
    return {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")]))}


def test_two_workers_on_one_postgresql_study_add_up_without_duplicates(postgres_url, tmp_path):
    """Two `tune` processes (as on two machines: own output folders) share one study."""
    base = ["tune", "--controller", "pd", "--traj", "1", "--T", "2", "--seeds", "1", "--batch-size", "2",
            "--trials", "6", "--no-plots", "--no-progress", "--no-stage1", "--transfer", "1",
            "--storage", postgres_url, "--sampler", "tpe", "--restarts", "1"]  # processes share one study
    cmd = [sys.executable, "-m", "capri_gym.cli", *base]
    procs = [subprocess.Popen([*cmd, "--out", str(tmp_path / f"m{i}")], env=_env(), stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE) for i in range(2)]
    for p in procs:
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, err.decode()[-2000:]
    (run,) = (tmp_path / "m0" / "pd" / "traj1").iterdir()
    assert (tmp_path / "m1" / "pd" / "traj1" / run.name).is_dir()  # same settings, same study
    cfg = json.loads((run / "config.json").read_text())
    study = optuna.load_study(study_name=cfg["study_name"], storage=open_storage(parse_storage(postgres_url)))
    trials = study.get_trials(states=COMPLETE)
    numbers = [t.number for t in trials]
    assert len(trials) == 12 and sorted(numbers) == list(range(12))
    assert len({t.user_attrs["worker"] for t in trials}) == 2
    assert [t.user_attrs.get("origin") for t in trials].count("paper:1") == 1  # enqueued once
    assert not study.get_trials(states=(optuna.trial.TrialState.RUNNING,))


def test_heartbeat_keeps_a_batch_alive_and_a_silent_trial_is_failed_and_retried(postgres_url):
    storage = open_storage(parse_storage(postgres_url), heartbeat_interval=1, grace_period=2)
    study = optuna.create_study(study_name="heartbeat", storage=storage)
    dist = {"x": optuna.distributions.FloatDistribution(0.0, 1.0)}
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        alive, silent = study.ask(dist), study.ask(dist)
    storage.record_heartbeat(silent._trial_id)
    with _Heartbeat(study, [alive], enabled=True), warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        time.sleep(3.5)
        optuna.storages.fail_stale_trials(study)
        states = {t.number: t.state for t in study.get_trials()}
    assert states[alive.number] == optuna.trial.TrialState.RUNNING
    assert states[silent.number] == optuna.trial.TrialState.FAIL
    waiting = study.get_trials(states=(optuna.trial.TrialState.WAITING,))
    assert len(waiting) == 1 and waiting[0].params == silent.params  # re-queued for another worker
