"""Recovery of a study whose worker died: its running trials failed and re-queued (the
engine calls it when a worker starts, before it samples)."""

from __future__ import annotations

import datetime
import socket

import optuna
from optuna.trial import TrialState

from tuning.storage import _pid_alive

__all__ = ["recover_dead_local_trials"]


def recover_dead_local_trials(study: optuna.Study, max_retry: int = 2, only_process: bool = False,
                              grace_period: float = 60.0) -> list[int]:
    """Fail the RUNNING trials of dead processes on this host and re-queue their parameters.

    A trial counts as dead when its ``worker`` attribute names this host and a pid that no
    longer runs. A trial without the attribute (its process died between creating it and
    naming itself) counts as dead when this process is the study's only one
    (``only_process``, the default SQLite study) or when it started more than
    ``grace_period`` seconds ago. The parameters of a dead trial go back into the queue
    (with ``retry_of``), at most ``max_retry`` times along one chain.

    Returns
    -------
    list of int
        Numbers of the trials failed.
    """
    host = socket.gethostname()
    now = datetime.datetime.now()
    failed = []
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        worker = str(t.user_attrs.get("worker", ""))
        name, _, pid = worker.rpartition(":")
        if not worker:
            old = t.datetime_start is not None and (now - t.datetime_start).total_seconds() > grace_period
            if not (only_process or old):
                continue
        elif name != host or not pid.isdigit() or _pid_alive(int(pid)):
            continue
        study.tell(t.number, state=TrialState.FAIL)
        failed.append(t.number)
        retries = int(t.user_attrs.get("retries", 0))
        if t.params and retries < max_retry:
            keep = {k: v for k, v in t.user_attrs.items() if k in ("origin",)}
            study.enqueue_trial(t.params, user_attrs={**keep, "retry_of": t.number, "retries": retries + 1})
    return failed
