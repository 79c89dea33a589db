"""``ControllerPolicy``: a paper controller driving the Capri env (SB3-style ``predict``).

The policy calls the controller's compiled law (the function the simulation core calls) and
converts its torques to actions with the core's own
:func:`capri_gym.sim.kernels.command_from_torque`, so a controller run through the env
reproduces ``capri_gym.rollout`` bit for bit. Bound to an env
(``env=...``) it reads the env's exact float64 measurement and reference instead of the
float32 observation; unbound it rebuilds both from the observation (float32 rounding then
makes the run close to, not identical with, the rollout).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from capri_gym.artefacts import get_profile
from capri_gym.controllers import Controller, get_controller
from capri_gym.controllers.base import GainsLike
from capri_gym.env.layout import OBS_REF, OBS_Y
from capri_gym.model import PlantParams
from capri_gym.sim.kernels import command_from_torque
from capri_gym.trajectories import paper_trajectory

__all__ = ["ControllerPolicy"]


class ControllerPolicy:
    """A paper controller as a policy: observation -> action (current commands, 2.4 A).

    Parameters
    ----------
    controller
        Registry name (``pd``, ``sli``, ``spb``, ``c1`` ... ``c4``) or a configured
        :class:`capri_gym.controllers.Controller`. A name bound to an env gets the env's
        belief parameters.
    gains
        Gains in table units (any spec of :meth:`Controller.gains`: ``"paper"`` = the column of
        the env's current trajectory, resolved once here; trajectory 1 when unbound or for a
        user trajectory; ``"paper:N"``, a file, a dict, a vector).
    env
        A :class:`CapriArmEnv` or :class:`CapriArmVectorEnv` (wrappers allowed). Bound, the
        policy reads the env's exact signals and its artefact array.

    Examples
    --------
    >>> env = gymnasium.make("capri_gym/CapriArm-v0", trajectory=1)          # doctest: +SKIP
    >>> policy = ControllerPolicy("c4", "paper", env=env)                     # doctest: +SKIP
    >>> obs, _ = env.reset(seed=0); action, _ = policy.predict(obs)          # doctest: +SKIP
    """

    def __init__(self, controller: str | Controller, gains: GainsLike = "paper", env: Any = None):
        base = env.unwrapped if isinstance(env, (gym.Env, gym.vector.VectorEnv)) else env
        if base is not None and not hasattr(base, "lanes"):
            raise TypeError(f"env must be a Capri env (single or vector), got {type(base).__name__}")
        if isinstance(controller, str) and base is not None:
            controller = base.setup.controller(controller)
        self.controller = get_controller(controller)
        traj = paper_trajectory(base.trajectory) if base is not None else 1
        self.controller = self.controller.bind(gains, traj if traj is not None else 1)
        self.env = base
        plant = base.setup.plant if base is not None else PlantParams.default()
        self._A = base.lanes.A[0].copy() if base is not None else get_profile("ideal").to_array(plant)

    def action(self, t: float, y: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Action (2,) float64 for measurement y (6,) and reference block r (2, 5) at t (s)."""
        tau = self.controller(t, y, r)
        return np.array(command_from_torque(self._A, tau[0], tau[1]))

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """Actions for one observation (18,) or a batch (N, 18), as SB3's ``evaluate_policy`` calls.

        Returns
        -------
        (numpy.ndarray, None)
            (2,) or (N, 2) float64 actions (units of 2.4 A, unclipped: the env's current
            limit clips them); the policy has no recurrent state.
        """
        obs = np.asarray(observation)
        single = obs.ndim == 1
        rows = obs[None] if single else obs
        out = np.empty((rows.shape[0], 2))
        for i, row in enumerate(rows):
            out[i] = self.action(*self._signals(i, row))
        return (out[0] if single else out), None

    def _signals(self, i: int, row: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        if self.env is not None:
            lanes = self.env.lanes
            k = int(lanes.IDX[i, 0])
            return k * self.env.setup.sim.Ts, lanes.Y[i], lanes.ref[k]
        y = np.asarray(row[OBS_Y:OBS_Y + 6], dtype=float)
        r = np.asarray(row[OBS_REF:OBS_REF + 10], dtype=float).reshape(2, 5)
        return 0.0, y, r
