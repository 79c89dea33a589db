"""The walk of a parameter through the calls: which project functions receive it, in order.

``walk(run, T)`` runs ``run()`` under a profile hook and records every call of a function of
``capri_gym`` or ``tuning`` that receives an instance of ``T`` as an argument (the object's own
methods left out), with the files of the project frames above it. :func:`counts` gives the
figures of issue 28: functions, files, *returns* (the walk, in first-call order, enters a file
it had left before) and *up-calls* (a call into a file that is further up the same call stack:
a parameter going back up the floors).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from typing import Any

from _paths import ROOT

_PACKAGES = (str(ROOT / "capri_gym") + os.sep, str(ROOT / "tuning") + os.sep)


def _project(filename: str) -> bool:
    return filename.startswith(_PACKAGES)


def walk(run: Callable[[], Any], tracked: type) -> list[tuple[str, str, tuple[str, ...]]]:
    """(file, function, files of the project frames above it) of each call that receives one."""
    seen: list[tuple[str, str, tuple[str, ...]]] = []

    def hook(frame: Any, event: str, arg: Any) -> None:
        code = frame.f_code
        if event != "call" or not _project(code.co_filename):
            return
        names = code.co_varnames[: code.co_argcount + code.co_kwonlyargcount]
        local = frame.f_locals
        if names and names[0] in ("self", "cls") and isinstance(local.get(names[0]), (tracked, type)):
            return  # the object's own methods
        if any(isinstance(local.get(name), tracked) for name in names):
            stack, up = [], frame.f_back
            while up is not None:
                if _project(up.f_code.co_filename):
                    stack.append(os.path.relpath(up.f_code.co_filename, ROOT))
                up = up.f_back
            seen.append((os.path.relpath(code.co_filename, ROOT), code.co_name, tuple(stack)))

    sys.setprofile(hook)
    try:
        run()
    finally:
        sys.setprofile(None)
    return seen


def counts(calls: list[tuple[str, str, tuple[str, ...]]]) -> dict[str, Any]:
    """Functions, files, returns and up-calls of a walk (module docstring)."""
    functions = list(dict.fromkeys((f, name) for f, name, _ in calls))
    returns, entered, previous = 0, set(), None
    for f, _ in functions:
        if f != previous:
            returns += f in entered
            entered.add(f)
        previous = f
    up = sorted({(stack[0], f, name) for f, name, stack in calls
                 if stack and f != stack[0] and f in stack[1:]})
    return {"functions": len(functions), "files": len(entered), "returns": returns,
            "up_calls": up, "order": functions}
