"""Bad input to every ``capri`` command: one line naming the value, exit 2, nothing lost.

Each row is a command line with one bad value: a missing, malformed, out-of-range or
wrongly typed value, a file that is unreadable (a folder, binary bytes, broken YAML/JSON)
or an output place that cannot be written (a file, a path under a file, a read-only
folder). Every row must exit with code 2 before any work starts, print one line that names
the value, and leave an existing tune run directory byte for byte as it was.
"""

from __future__ import annotations

import contextlib
import gc
import sqlite3
from pathlib import Path
from typing import Any

import pytest

from capri_gym.cli import main

TINY = ["--T", "2", "--seeds", "1", "--batch-size", "2", "--no-plots", "--no-progress", "--no-stage1",
        "--transfer", "1"]
UNWRITABLE = "/sys/capri-gym-out"  # read-only even for root


@pytest.fixture(scope="module")
def run_root(tmp_path_factory) -> Path:
    """A results root with one finished tune run (pd, trajectory 1)."""
    root = tmp_path_factory.mktemp("results")
    argv = ["tune", "--controller", "pd", "--traj", "1", *TINY, "--trials", "2", "--out", str(root)]
    assert main(argv) == 0
    gc.collect()  # close the run's SQLite connections now (their WAL checkpoint moves pages)
    return root


@pytest.fixture()
def files(tmp_path: Path) -> dict[str, str]:
    """Bad files: broken YAML, truncated JSON, binary bytes, a folder, a plain file."""
    (tmp_path / "broken.yaml").write_text("type: sines\np11d: [{amplitude: 0.5, omega: 3.0\n")
    (tmp_path / "truncated.json").write_text('{"controller": "sli", "gains": {"lam1": 5')
    (tmp_path / "binary.yaml").write_bytes(b"\xff\xfe\x00garbage\x9c")
    (tmp_path / "folder.yaml").mkdir()
    (tmp_path / "folder.png").mkdir()
    (tmp_path / "plain").write_text("a file, not a folder")
    (tmp_path / "wide.json").write_text('{"controller": "sli", "gains": {"lam1": -50, "lam2": 50, '
                                        '"kd11": 42, "kd22": 6}}')
    (tmp_path / "huge.json").write_text('{"controller": "sli", "gains": {"lam1": 1e9, "lam2": 50, '
                                        '"kd11": 42, "kd22": 6}}')
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    (tmp_path / "garbage.db").write_bytes(b"\x00not sqlite" * 50)
    return {k: str(tmp_path / v) for k, v in {
        "BROKEN": "broken.yaml", "TRUNC": "truncated.json", "BINARY": "binary.yaml", "FOLDER": "folder.yaml",
        "FOLDER_PNG": "folder.png",
        "FILE": "plain", "UNDER": "plain/sub", "NEG": "wide.json", "HUGE": "huge.json", "LIST": "list.yaml",
        "GARBAGE_DB": "garbage.db",
    }.items()} | {"UNWRITABLE": UNWRITABLE}


ROWS = [
    # info
    (["info", "--variant", "chain99"], "chain99"),
    (["info", "--traj", "7"], "'7'"),
    (["info", "--traj", "{BROKEN}"], "is not valid YAML at line 3"),
    (["info", "--traj", "{BINARY}"], "is not UTF-8 text"),
    (["info", "--traj", "{FOLDER}"], "not an existing file"),
    (["info", "--traj", "{LIST}"], "must hold a mapping"),
    (["info", "--saturation", "7.5"], "--saturation '7.5'"),
    (["info", "--saturation=-1,2"], "--saturation '-1,2'"),
    (["info", "--T", "abc"], "invalid float value: 'abc'"),
    (["info", "--T", "-1"], "--T -1.0"),
    (["info", "--T", "1e6"], "--T 1000000.0"),
    (["info", "--traj"], "--traj: expected one argument"),
    # simulate
    (["simulate"], "--controller"),
    (["simulate", "--controller", "c5"], "unknown controller 'c5'"),
    (["simulate", "--controller", "sli", "--traj", "{BROKEN}"], "is not valid YAML"),
    (["simulate", "--controller", "sli", "--traj", "{TRUNC}"], "truncated.json"),
    (["simulate", "--controller", "sli", "--gains", "{TRUNC}"], "not valid JSON"),
    (["simulate", "--controller", "sli", "--gains", "{BINARY}"], "not UTF-8 text"),
    (["simulate", "--controller", "sli", "--gains", "{FOLDER}"], "existing JSON file"),
    (["simulate", "--controller", "sli", "--gains", "{NEG}"], "gain lam1 = -50"),
    (["simulate", "--controller", "sli", "--gains", "{HUGE}"], "gain lam1 = 1e+09"),
    (["simulate", "--controller", "sli", "--gains", "paper:9"], "paper:9"),
    (["simulate", "--controller", "sli", "--x0", "far"], "--x0 'far'"),
    (["simulate", "--controller", "sli", "--saturation", "x,y"], "--saturation 'x,y'"),
    (["simulate", "--controller", "sli", "--artefacts", "nowhere"], "'nowhere'"),
    (["simulate", "--controller", "sli", "--seed", "-1"], "seed"),
    (["simulate", "--controller", "sli", "--seed", "1.5"], "invalid int value: '1.5'"),
    (["simulate", "--controller", "sli", "--T", "1e6"], "--T 1000000.0"),
    (["simulate", "--controller", "sli", "--T", "nan"], "--T nan"),
    (["simulate", "--controller", "sli", "--Ts", "0"], "Ts must be finite and > 0, got 0.0"),
    (["simulate", "--controller", "sli", "--substeps", "0"], "substeps"),
    (["simulate", "--controller", "sli", "--option", "kc"], "--option 'kc'"),
    (["simulate", "--controller", "sli", "--option", "nope=1"], "nope"),
    (["simulate", "--controller", "sli", "--plot", "f.pdf"], "--plot 'f.pdf'"),
    (["simulate", "--controller", "sli", "--plot", "{FOLDER_PNG}"], "is a directory"),
    (["simulate", "--controller", "sli", "--plot", "{UNDER}.png"], "is a file"),
    (["simulate", "--controller", "sli", "--plot", "{UNWRITABLE}/f.png"], "cannot write in"),
    # reproduce
    (["reproduce", "--seeds", "0"], "--seeds 0"),
    (["reproduce", "--T", "-2"], "--T -2.0"),
    (["reproduce", "--config", "{BROKEN}"], "is not valid YAML"),
    (["reproduce", "--out", "{FILE}"], "is a file"),
    (["reproduce", "--out", "{UNDER}"], "is a file"),
    (["reproduce", "--out", "{UNWRITABLE}"], "cannot write in"),
    # bench
    (["bench", "--json", "{FOLDER}"], "--json"),
    (["bench", "--json", "{UNDER}.json"], "is a file"),
    (["bench", "--md", "{UNWRITABLE}/b.md"], "cannot write in"),
    # rl (checked before the rl extra is needed)
    (["rl", "train", "--algo", "sac", "--timesteps", "0"], "--timesteps 0"),
    (["rl", "train", "--algo", "sac", "--traj", "{BROKEN}"], "is not valid YAML"),
    (["rl", "train", "--algo", "sac", "--episode-length", "-1"], "--episode-length -1.0"),
    (["rl", "train", "--algo", "sac", "--out", "{FILE}"], "is a file"),
    (["rl", "train", "--algo", "dqn"], "invalid choice: 'dqn'"),
    (["rl", "eval", "missing-run", "--seeds", "0"], "--seeds 0"),
    (["rl", "eval", "missing-run", "--out", "{UNWRITABLE}"], "cannot write in"),
    (["rl", "compare", "--notes", "{FOLDER}"], "--notes"),
    (["rl", "compare", "--out", "{UNDER}"], "is a file"),
    # transfer
    (["transfer", "--controller", "sli"], "--gains"),
    (["transfer", "--controller", "c9", "--gains", "paper"], "'c9'"),
    (["transfer", "--controller", "sli", "--gains", "{TRUNC}"], "not valid JSON"),
    (["transfer", "--controller", "sli", "--gains", "{BINARY}"], "not UTF-8 text"),
    (["transfer", "--controller", "sli", "--gains", "{FOLDER}"], "existing JSON file"),
    (["transfer", "--controller", "sli", "--gains", "{NEG}"], "gain lam1 = -50"),
    (["transfer", "--controller", "sli", "--gains", "{HUGE}"], "gain lam1 = 1e+09"),
    (["transfer", "--controller", "sli", "--gains", "paper:7"], "paper:7"),
    (["transfer", "--controller", "sli", "--gains", "paper", "--traj", "9"], "'9'"),
    (["transfer", "--controller", "sli", "--gains", "paper:1", "--traj", "{BROKEN}"], "is not valid YAML"),
    (["transfer", "--controller", "sli", "--gains", "paper", "--seeds", "0"], "seeds must be an integer"),
    (["transfer", "--controller", "sli", "--gains", "paper", "--seeds", "x"], "invalid int value: 'x'"),
    (["transfer", "--controller", "sli", "--gains", "paper", "--artefacts", "nowhere"], "'nowhere'"),
    (["transfer", "--controller", "sli", "--gains", "paper", "--T", "-1"], "T must be in (0, 3600] s"),
    (["transfer", "--controller", "sli", "--gains", "paper", "--T", "1e6"], "got 1000000.0"),
    (["transfer", "--controller", "sli", "--gains", "paper", "--config", "{BROKEN}"], "is not valid YAML"),
    (["transfer", "--controller", "sli", "--gains", "paper", "--config", "missing.yaml"], "missing.yaml"),
    (["transfer", "--controller", "sli", "--gains", "paper", "--out", "{FILE}"], "is a file"),
    (["transfer", "--controller", "sli", "--gains", "paper", "--out", "{UNWRITABLE}"], "cannot write in"),
    # tune (TINY keeps a row that wrongly ran short)
    (["tune", *TINY], "--controller is required"),
    (["tune", "--controller", "c9", *TINY], "'c9'"),
    (["tune", "--controller", "pd", "--traj", "{BROKEN}", *TINY], "is not valid YAML"),
    (["tune", "--controller", "pd", "--traj", "{TRUNC}", *TINY], "truncated.json"),
    (["tune", "--controller", "pd", "--traj", "8", *TINY], "'8'"),
    (["tune", "--controller", "pd", "--sampler", "bayes", *TINY], "'bayes'"),
    (["tune", "--controller", "pd", "--trials", "-1", *TINY], "trials must be an integer >= 0, got -1"),
    (["tune", "--controller", "pd", "--trials", "two", *TINY], "invalid int value: 'two'"),
    (["tune", "--controller", "pd", "--time-budget", "-5", *TINY], "time budget must be > 0 s, got -5.0"),
    (["tune", "--controller", "pd", "--seeds", "0", *TINY[:2], *TINY[4:]], "seeds must be an integer >= 1"),
    (["tune", "--controller", "pd", "--artefacts", "nowhere", *TINY], "'nowhere'"),
    (["tune", "--controller", "pd", "--workers", "0", *TINY], "workers must be an integer >= 1, got 0"),
    (["tune", "--controller", "pd", "--storage", "nonsense://x", *TINY], "'nonsense://x'"),
    (["tune", "--controller", "pd", "--storage", "sqlite:///study.txt", *TINY], "'sqlite:///study.txt'"),
    (["tune", "--controller", "pd", "--storage", "sqlite:///{GARBAGE_DB}", *TINY], "not a SQLite database"),
    (["tune", "--controller", "pd", "--out", "{FILE}", *TINY], "is a file"),
    (["tune", "--controller", "pd", "--out", "{UNDER}", *TINY], "is a file"),
    (["tune", "--controller", "pd", "--out", "{UNWRITABLE}", *TINY], "cannot write in"),
    (["tune", "--resume", "{FILE}", *TINY], "not a run directory"),
    (["tune", "--controller", "pd", "--config", "{BROKEN}", *TINY], "is not valid YAML"),
    (["tune", "--controller", "pd", "--config", "missing.yaml", *TINY], "missing.yaml"),
    (["tune", "--controller", "pd", "--bound", "kd2", *TINY], "--bound 'kd2'"),
    (["tune", "--controller", "pd", "--bound", "kd2=5:1", *TINY], "kd2"),
    (["tune", "--controller", "pd", "--bound", "kp1=1:2", *TINY], "kp1"),
    (["tune", "--controller", "pd", "--bound", "zz=1:2", *TINY], "'zz'"),
    (["tune", "--controller", "pd", *TINY, "--transfer", "7"], "'7'"),
    (["tune", "--controller", "pd", *TINY, "--transfer", "{BROKEN}"], "is not valid YAML"),
    (["tune", "--controller", "pd", *TINY[2:], "--T", "-1"], "T must be in (0, 3600] s"),
    (["tune", "--controller", "pd", *TINY[2:], "--T", "1e6"], "got 1000000.0"),
    (["tune", "--controller", "pd", "--batch-size", "0", *TINY[:4], *TINY[6:]], "batch_size must be an"),
    (["tune", "--controller", "pd", "--sampler-seed", "-1", *TINY], "sampler_seed must be an integer >= 0"),
    (["tune", "--controller", "pd", "--more", "-2", *TINY], "--more -2"),
    (["tune", "--controller", "pd", "--more", "2", "--trials", "2", *TINY], "not allowed with argument"),
]


def _snapshot(root: Path) -> dict[str, Any]:
    """Every file's bytes; a SQLite study by its content (its pages move when the WAL of the
    process that wrote it is checkpointed, whatever the command under test does)."""
    out: dict[str, Any] = {}
    for p in sorted(root.rglob("*")):
        if not p.is_file() or p.name.endswith(("-wal", "-shm")):
            continue
        if p.suffix == ".db":
            with contextlib.closing(sqlite3.connect(p)) as conn:
                out[str(p.relative_to(root))] = list(conn.iterdump())
        else:
            out[str(p.relative_to(root))] = p.read_bytes()
    return out


@pytest.mark.parametrize(("argv", "message"), ROWS, ids=[" ".join(r[0]) for r in ROWS])
def test_bad_input_is_one_line_exit_2_and_loses_nothing(argv, message, files, run_root, capsys, tmp_path,
                                                        monkeypatch):
    monkeypatch.chdir(tmp_path)  # default outputs (results/...) would land here
    argv = [a.format(**files) for a in argv]
    message = message.format(**files)
    before = _snapshot(run_root)
    assert main(argv) == 2
    captured = capsys.readouterr()
    lines = [line for line in captured.err.splitlines() if "error:" in line]  # argparse adds usage
    assert len(lines) == 1, captured.err
    assert message in lines[0] and "Traceback" not in captured.err
    assert _snapshot(run_root) == before
    assert not (tmp_path / "results").exists()
