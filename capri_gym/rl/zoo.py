"""Hyper-parameters as data, in the RL Baselines3 Zoo's layout: ``configs/rl/hyperparams/<algo>.yml``.

Each file maps an env id (``capri_gym/CapriArm-Ideal-v0``) to the Zoo's keys: ``n_timesteps``,
``n_envs``, ``policy`` (``MlpPolicy``), ``policy_kwargs`` (the Zoo's string,
``"dict(net_arch=[64, 64], log_std_init=-1)"``) and the algorithm's constructor arguments. The
same file works with ``rl-zoo3``'s ``train.py --algo ppo --env capri_gym/CapriArm-Ideal-v0
--gym-packages capri_gym`` as it is. ``capri rl train --algo ppo --variant CapriArm-Ideal-v0``
reads its entry (``--hyperparams none`` does not); a command-line option given explicitly wins.

Examples
--------
>>> from capri_gym.rl.zoo import policy_kwargs
>>> policy_kwargs("dict(net_arch=[64, 64], log_std_init=-1)")
{'net_arch': [64, 64], 'log_std_init': -1}
"""

from __future__ import annotations

import ast
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from capri_gym.config import config_dir

__all__ = ["hyperparams_dir", "zoo_entry", "policy_kwargs", "to_rl_options"]

_ZOO_ONLY = ("n_timesteps", "n_envs", "policy", "policy_kwargs", "normalize", "frame_stack", "env_wrapper")
"""Keys of a Zoo entry that are not constructor arguments of the algorithm."""


def hyperparams_dir() -> Path:
    """``configs/rl/hyperparams``."""
    return config_dir() / "rl" / "hyperparams"


def zoo_entry(algo: str, env_id: str, folder: Path | None = None) -> dict[str, Any] | None:
    """The Zoo entry of ``env_id`` in ``<folder>/<algo>.yml`` (``None`` if the file or the entry
    is missing). ``env_id`` with or without the ``capri_gym/`` namespace."""
    path = (folder or hyperparams_dir()) / f"{algo}.yml"
    if not path.is_file():
        return None
    data = yaml.safe_load(path.read_text()) or {}
    full = env_id if "/" in env_id else f"capri_gym/{env_id}"
    entry = data.get(full)
    return None if entry is None else dict(entry)


def policy_kwargs(text: str | Mapping[str, Any] | None) -> dict[str, Any]:
    """The Zoo's ``policy_kwargs`` string (``dict(...)`` of literals) as a mapping.

    Raises
    ------
    ValueError
        Anything but ``dict(key=literal, ...)``.
    """
    if text is None:
        return {}
    if isinstance(text, Mapping):
        return dict(text)
    try:
        node = ast.parse(str(text), mode="eval").body
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict"
                and not node.args):
            raise ValueError
        return {kw.arg: ast.literal_eval(kw.value) for kw in node.keywords}
    except (SyntaxError, ValueError):
        raise ValueError(f"policy_kwargs {text!r}: expected dict(key=literal, ...), e.g. "
                         "dict(net_arch=[64, 64], log_std_init=-1)") from None


def to_rl_options(entry: Mapping[str, Any], where: str) -> dict[str, Any]:
    """A Zoo entry -> :class:`capri_gym.rl.RLConfig` keyword arguments (``timesteps``,
    ``n_envs``, ``net_arch``, ``hyperparams``).

    Raises
    ------
    ValueError
        A policy other than ``MlpPolicy``, a wrapper or normalisation this package does not
        apply, or a ``policy_kwargs`` key other than ``net_arch`` and ``log_std_init``.
    """
    if entry.get("policy", "MlpPolicy") != "MlpPolicy":
        raise ValueError(f"{where}: policy {entry['policy']!r}; allowed: MlpPolicy")
    unsupported = [k for k in ("normalize", "frame_stack", "env_wrapper") if entry.get(k)]
    if unsupported:
        raise ValueError(f"{where}: {unsupported} are not applied by capri rl train; allowed: "
                         "n_timesteps, n_envs, policy, policy_kwargs and the algorithm's arguments")
    pk = policy_kwargs(entry.get("policy_kwargs"))
    extra = sorted(set(pk) - {"net_arch", "log_std_init"})
    if extra:
        raise ValueError(f"{where}: policy_kwargs {extra}; allowed: net_arch, log_std_init")
    out: dict[str, Any] = {}
    if "n_timesteps" in entry:
        out["timesteps"] = int(float(entry["n_timesteps"]))
    if "n_envs" in entry:
        out["n_envs"] = int(entry["n_envs"])
    if "net_arch" in pk:
        out["net_arch"] = tuple(int(n) for n in pk["net_arch"])
    hyper = {k: v for k, v in entry.items() if k not in _ZOO_ONLY}
    if "log_std_init" in pk:
        hyper["log_std_init"] = pk["log_std_init"]
    out["hyperparams"] = hyper
    return out
