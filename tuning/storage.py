"""Where a study lives: validated storage URLs and the Optuna storages they open.

Allowed forms (``--storage``):

- ``sqlite:///PATH.db``: one process on this machine (the default: ``study.db`` in the run
  directory);
- ``journal:///PATH``: an Optuna journal file (``JournalFileBackend``), for ``--workers N``
  processes on this machine (the default when ``--workers`` > 1);

  as in SQLAlchemy's sqlite URLs, ``PATH`` after three slashes is relative to the working
  directory, and an absolute path makes four (``sqlite:////abs/study.db``);
- ``postgresql+psycopg://USER[:PASSWORD]@HOST[:PORT]/DB`` (or ``postgresql+psycopg2://``,
  ``postgresql://``): workers on many machines share one study, with heartbeats and retry of
  the trials whose worker died.

Trials of a local worker that died (killed, crashed) are found at start-up by their
``worker`` attribute (host and pid, set right after ``ask``) and failed and re-queued;
on PostgreSQL the heartbeat does the same across machines.
"""

from __future__ import annotations

import contextlib
import datetime
import importlib.util
import inspect
import os
import socket
import sqlite3
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import optuna

__all__ = ["StorageSpec", "parse_storage", "open_storage", "add_trials", "WORKER",
           "ALLOWED_FORMS", "exclusive", "check_study_file", "check_nothing_lost", "run_lock",
           "RunBusy"]

ALLOWED_FORMS = ("sqlite:///PATH.db", "journal:///PATH (relative PATH; four slashes for an absolute one)",
                 "postgresql+psycopg://USER[:PASSWORD]@HOST[:PORT]/DB",
                 "postgresql+psycopg2://USER[:PASSWORD]@HOST[:PORT]/DB")
_PG_DRIVERS = {"postgresql": "psycopg2", "postgresql+psycopg2": "psycopg2", "postgresql+psycopg": "psycopg"}
WORKER = f"{socket.gethostname()}:{os.getpid()}"
"""This process as ``host:pid``, stored with every trial it asks for."""


@dataclass(frozen=True)
class StorageSpec:
    """A validated storage URL.

    Attributes
    ----------
    kind
        ``"sqlite"``, ``"journal"`` or ``"postgresql"``.
    url
        The URL as given (SQLAlchemy form for sqlite and postgresql).
    path
        The file of a sqlite or journal storage, else ``None``.
    """

    kind: str
    url: str
    path: Path | None = None

    @property
    def shared(self) -> bool:
        """Several processes may use it at once."""
        return self.kind in ("journal", "postgresql")

    def redacted(self) -> str:
        """The URL without a password (for provenance records)."""
        if self.kind != "postgresql":
            return self.url
        from sqlalchemy.engine import make_url

        return make_url(self.url).render_as_string(hide_password=True)


def _malformed(url: str, why: str) -> ValueError:
    return ValueError(f"malformed --storage {url!r}: {why}; allowed forms: {', '.join(ALLOWED_FORMS)}")


def parse_storage(url: str) -> StorageSpec:
    """Validate a storage URL.

    Raises
    ------
    ValueError
        A malformed URL, naming it and listing :data:`ALLOWED_FORMS`; or a PostgreSQL URL
        whose driver is not installed.
    """
    scheme, sep, rest = url.partition("://")
    if not sep:
        raise _malformed(url, "no scheme")
    if scheme in ("sqlite", "journal"):
        if not rest.startswith("/") or rest in ("/", "//"):
            raise _malformed(url, f"{scheme} needs a file path after '{scheme}:///'")
        path = Path(rest[1:])
        if scheme == "sqlite" and path.suffix not in (".db", ".sqlite", ".sqlite3"):
            raise _malformed(url, "a sqlite file name ends in .db, .sqlite or .sqlite3")
        return StorageSpec(scheme, url, path)
    if scheme not in _PG_DRIVERS:
        raise _malformed(url, f"unknown scheme {scheme!r}")
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    try:
        parsed = make_url(url)
        port = parsed.port
    except (ArgumentError, ValueError) as exc:
        raise _malformed(url, str(exc)) from None
    if not parsed.host or not parsed.database or not parsed.username:
        raise _malformed(url, "a postgresql URL needs a user, a host and a database")
    if port is not None and not 0 < port < 65536:
        raise _malformed(url, f"port {port} out of range")
    driver = _PG_DRIVERS[scheme]
    if importlib.util.find_spec(driver) is None:
        raise ValueError(f"--storage {scheme}:// needs the {driver} package: "
                         f"pip install 'capri-gym[postgres]'")
    return StorageSpec("postgresql", url)


def _retry_callback(max_retry: int) -> tuple[str, object]:
    """Optuna's retry-on-stale callback (renamed in Optuna 4.9) and the keyword it goes by."""
    params = inspect.signature(optuna.storages.RDBStorage).parameters
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        if hasattr(optuna.storages, "RetryHeartbeatStaleTrialCallback"):
            callback = optuna.storages.RetryHeartbeatStaleTrialCallback(max_retry=max_retry)
        else:  # pragma: no cover - older Optuna
            callback = optuna.storages.RetryFailedTrialCallback(max_retry=max_retry)
    key = "heartbeat_stale_trial_callback" if "heartbeat_stale_trial_callback" in params else \
        "failed_trial_callback"
    return key, callback


def open_storage(spec: StorageSpec, heartbeat_interval: int = 10, grace_period: int = 60,
                 max_retry: int = 2) -> optuna.storages.BaseStorage:
    """Open the Optuna storage of ``spec`` (creating the folder of a file storage).

    Parameters
    ----------
    spec
        A validated URL (:func:`parse_storage`).
    heartbeat_interval, grace_period
        PostgreSQL only: seconds between a running trial's heartbeats, and the silence after
        which another worker fails it (and re-queues its parameters, at most ``max_retry``
        times).
    """
    if spec.path is not None:
        check_study_file(spec)
        spec.path.parent.mkdir(parents=True, exist_ok=True)
    if spec.kind == "sqlite":
        return optuna.storages.RDBStorage(spec.url, engine_kwargs={"creator": _sqlite_connector(spec.path)})
    if spec.kind == "journal":
        from optuna.storages.journal import JournalFileBackend

        return optuna.storages.JournalStorage(JournalFileBackend(str(spec.path)))
    key, callback = _retry_callback(max_retry)
    with exclusive(spec), warnings.catch_warnings():  # workers starting together must not race
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)  # to create the tables
        return optuna.storages.RDBStorage(
            spec.url, heartbeat_interval=heartbeat_interval, grace_period=grace_period,
            engine_kwargs={"pool_pre_ping": True}, **{key: callback},
        )


def add_trials(study: optuna.Study, trials: Sequence[optuna.trial.FrozenTrial]) -> None:
    """Add finished ``trials`` to ``study``, as ``study.add_trials`` does, in one transaction on
    an SQL storage (SQLite, PostgreSQL).

    Optuna's ``add_trials`` creates each trial through the ORM: about 29 statements and a
    commit per trial, 6 ms each on this machine (the main job's study phase was 80 % of this).
    Here a batch is a handful of multi-row inserts of the same rows Optuna writes (its own
    models and encodings: trials, values, params with their distributions, user and system
    attributes, intermediate values), numbered under the same study-row lock; a trial reads
    back from the study as one added by Optuna. Other storages, unfinished trials and
    multi-objective templates without values take Optuna's path.
    """
    backend = getattr(study._storage, "_backend", study._storage)  # Optuna wraps RDB in a cache
    if not trials or not isinstance(backend, optuna.storages.RDBStorage) or any(
            not t.state.is_finished() for t in trials):
        study.add_trials(trials)
        return
    for t in trials:
        t._validate()
    _rdb_add_finished(backend, study._study_id, trials)


def _rdb_add_finished(storage: optuna.storages.RDBStorage, study_id: int,
                      trials: Sequence[optuna.trial.FrozenTrial]) -> None:
    import json

    import sqlalchemy
    from optuna import distributions
    from optuna.storages._rdb import models
    from optuna.storages._rdb.storage import _create_scoped_session

    with _create_scoped_session(storage.scoped_session) as session:
        models.StudyModel.find_or_raise_by_id(study_id, session, for_update=True)
        known: dict[str, distributions.BaseDistribution] = {}
        for name in {n for t in trials for n in t.distributions}:
            first = (session.query(models.TrialParamModel).join(models.TrialModel)
                     .filter(models.TrialModel.study_id == study_id)
                     .filter(models.TrialParamModel.param_name == name).first())
            if first is not None:
                known[name] = distributions.json_to_distribution(first.distribution_json)
        for t in trials:
            for name, dist in t.distributions.items():
                if name in known:
                    distributions.check_distribution_compatibility(known[name], dist)
                known.setdefault(name, dist)
        n = (session.query(sqlalchemy.func.count(models.TrialModel.trial_id))
             .filter(models.TrialModel.study_id == study_id).scalar())
        rows = [models.TrialModel(study_id=study_id, number=n + i, state=t.state,
                                  datetime_start=t.datetime_start, datetime_complete=t.datetime_complete)
                for i, t in enumerate(trials)]
        session.add_all(rows)
        session.flush()  # the trial ids
        values, params, user, system, steps = [], [], [], [], []
        for row, t in zip(rows, trials):
            tid = row.trial_id
            for k, v in enumerate(t.values or []):
                stored, kind = models.TrialValueModel.value_to_stored_repr(v)
                values.append({"trial_id": tid, "objective": k, "value": stored, "value_type": kind})
            for name, v in t.params.items():
                dist = t.distributions[name]
                params.append({"trial_id": tid, "param_name": name, "param_value": dist.to_internal_repr(v),
                               "distribution_json": distributions.distribution_to_json(dist)})
            user += [{"trial_id": tid, "key": k, "value_json": json.dumps(v)}
                     for k, v in t.user_attrs.items()]
            system += [{"trial_id": tid, "key": k, "value_json": json.dumps(v)}
                       for k, v in t.system_attrs.items()]
            for step, v in t.intermediate_values.items():
                stored, kind = models.TrialIntermediateValueModel.intermediate_value_to_stored_repr(v)
                steps.append({"trial_id": tid, "step": step, "intermediate_value": stored,
                              "intermediate_value_type": kind})
        for model, batch in ((models.TrialValueModel, values), (models.TrialParamModel, params),
                             (models.TrialUserAttributeModel, user),
                             (models.TrialSystemAttributeModel, system),
                             (models.TrialIntermediateValueModel, steps)):
            if batch:
                session.execute(sqlalchemy.insert(model), batch)


_SQLITE_MAGIC = b"SQLite format 3\x00"


def check_study_file(spec: StorageSpec) -> None:
    """Refuse a study file that is not what its URL says, before Optuna touches it.

    Raises
    ------
    ValueError
        A ``sqlite`` file that exists, is not empty and does not start with SQLite's header
        (garbage bytes, a truncated copy, another format); a ``journal`` file whose first
        line is not a JSON object; or a path that is a directory. Nothing is written.
    """
    path = spec.path
    if path is None or not path.exists():
        return
    if path.is_dir():
        raise ValueError(f"study file {str(path)!r} is a directory; allowed: a {spec.kind} file path")
    try:
        with path.open("rb") as fh:
            head = fh.read(4096)
    except OSError as exc:
        raise ValueError(f"study file {str(path)!r} cannot be read ({exc.strerror or exc})") from None
    if not head:
        return
    if spec.kind == "sqlite" and not head.startswith(_SQLITE_MAGIC):
        raise ValueError(f"study file {str(path)!r} is not a SQLite database (corrupted or another "
                         "format); move it away to start a new study, or restore it from a copy")
    if spec.kind == "journal" and not head.lstrip().startswith(b"{"):
        raise ValueError(f"study file {str(path)!r} is not an Optuna journal (corrupted or another "
                         "format); move it away to start a new study, or restore it from a copy")


def check_nothing_lost(n_stored: int, run_dir: Path, study_file: Path | None) -> None:
    """Refuse to go on when the stored study is empty but the run directory reports trials
    (an emptied or replaced ``study.db``): going on would overwrite ``trials.csv`` and
    ``best.json`` with a study started from zero.

    Raises
    ------
    ValueError
        Naming the study file and what the run directory holds.
    """
    if n_stored:
        return
    reported = _reported_trials(run_dir)
    if reported:
        where = str(study_file) if study_file is not None else "the storage"
        raise ValueError(f"study file {where!r} holds no trials but {run_dir} reports {reported} "
                         "(best.json, trials.csv); refusing to overwrite them: restore the study file, "
                         "or move the run directory away to start again")


def _reported_trials(run_dir: Path) -> int:
    """Trials that ``best.json`` or ``trials.csv`` of ``run_dir`` say were stored (0: none)."""
    import json

    best = run_dir / "best.json"
    try:
        n = int(json.loads(best.read_text()).get("n_trials", 0)) if best.is_file() else 0
    except (OSError, ValueError, AttributeError):
        n = 0
    csv = run_dir / "trials.csv"
    try:
        rows = max(0, len(csv.read_text().splitlines()) - 1) if csv.is_file() else 0
    except (OSError, UnicodeDecodeError):
        rows = 0
    return max(n, rows)


_LOCK_KEY = 0x4361_7072  # "Capr": the advisory lock of capri-gym's tuner


@contextlib.contextmanager
def exclusive(spec: StorageSpec) -> Iterator[None]:
    """Hold a PostgreSQL advisory lock (session level) for the block; a no-op for the local
    storages, whose workers are started only after the study is prepared."""
    if spec.kind != "postgresql":
        yield
        return
    from sqlalchemy import create_engine, text

    engine = create_engine(spec.url, poolclass=_null_pool())
    try:
        with engine.connect() as conn:
            conn.execute(text(f"SELECT pg_advisory_lock({_LOCK_KEY})"))
            try:
                yield
            finally:
                conn.execute(text(f"SELECT pg_advisory_unlock({_LOCK_KEY})"))
    finally:
        engine.dispose()


def _null_pool() -> type:
    from sqlalchemy.pool import NullPool

    return NullPool


def _sqlite_connector(path: Path) -> Callable[[], sqlite3.Connection]:
    """Connections in WAL mode with ``synchronous=NORMAL``: a commit survives the death of
    the process (SIGKILL) without an fsync per write, which made every Optuna call ~30 ms."""
    def connect() -> sqlite3.Connection:
        conn = sqlite3.connect(str(path), timeout=60, check_same_thread=False)
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("PRAGMA synchronous=NORMAL")
        return conn

    return connect


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class RunBusy(ValueError):
    """Another process holds the run directory (its message is the one line to print)."""


@contextlib.contextmanager
def run_lock(run_dir: Path, what: str = "tuned") -> Iterator[None]:
    """Hold ``<run_dir>/.lock`` (an exclusive ``flock``) for the block.

    Two processes started on one new run directory raced to create the SQLite study's tables
    (``table studies already exists``, an 87-line traceback). The second now stops at once.
    The lock dies with its process, so a killed run leaves nothing to clean up.

    Raises
    ------
    RunBusy
        Another process holds it: one line naming it (host:pid and since when).
    """
    import fcntl

    run_dir.mkdir(parents=True, exist_ok=True)
    fh = (run_dir / ".lock").open("a+")
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        fh.seek(0)
        holder = fh.read().strip() or "another process"
        fh.close()
        raise RunBusy(f"{run_dir} is being {what} by {holder}; wait for it to end and rerun this command "
                      "to resume, or share one study between processes with --workers N") from None
    try:
        stamp = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
        fh.seek(0)
        fh.truncate()
        fh.write(f"{WORKER} (since {stamp})\n")
        fh.flush()
        yield
    finally:
        fcntl.flock(fh, fcntl.LOCK_UN)
        fh.close()
