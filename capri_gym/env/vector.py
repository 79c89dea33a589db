"""``CapriArmVectorEnv``: N Capri lanes stepped in one compiled call (``vector_entry_point``).

Lane i behaves exactly as a :class:`~capri_gym.env.CapriArmEnv` reset with the i-th seed
(``reset(seed=s)`` gives lane i the seed s + i, as Gymnasium's ``SyncVectorEnv`` does), with
the same per-step ``info`` keys (batched, with ``_key`` masks) and next-step autoreset: the
step after a lane ends resets it (its action is ignored, reward 0), drawing its run seed from
the lane's own generator as the single env's ``reset()`` does.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from capri_gym.env.capri_env import (
    apply_reset_options,
    check_action,
    create_setup,
    draw_x0,
    run_seed_from,
)
from capri_gym.env.lanes import ACC_COST, ACC_RAN, ACC_REW, ACC_TERMS, OUT_NAMES, LaneBatch
from capri_gym.env.layout import observation_bounds
from capri_gym.env.render import ArmRenderer
from capri_gym.env.setup import env_signature
from capri_gym.env.task import CONSTRAINT_NAMES
from capri_gym.sim.core import OK, REASONS

__all__ = ["CapriArmVectorEnv"]


class CapriArmVectorEnv(VectorEnv):
    """``num_envs`` lanes of the Capri env in one compiled step.

    Parameters
    ----------
    num_envs
        Number of lanes N.
    **kwargs
        The arguments of :class:`capri_gym.env.CapriArmEnv` (``render_mode`` only
        ``"rgb_array"``: a tuple of one frame per lane).
    max_episode_steps
        What ``gymnasium.make_vec`` passes from the spec: at least the episode's own steps.

    Notes
    -----
    ``step(actions)`` takes (N, 2) actions (units of 2.4 A, float64 kept exact) and returns
    float32 observations (N, 18), rewards (N,), terminations, truncations and the batched
    infos. ``reset(seed=s | [s_0, ...], options={"trajectory": ..., "x0": ...})`` applies the
    options to every lane (and to their later autoresets); ``options["reset_mask"]`` resets a
    subset of lanes. The lanes share one reference: with ``trajectory="family:..."`` a full
    ``reset()`` draws a new member for all of them, autoresets keep it.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": ["rgb_array"],
                "render_fps": 50}

    def __init__(self, num_envs: int, max_episode_steps: int | None = None, **kwargs: Any):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.setup, self.family = create_setup(kwargs)
        self.task, self.x0_spread = self.setup.task, self.setup.x0_spread
        steps = -(-self.setup.sim.n_steps // self.task.action_repeat)
        if max_episode_steps is not None and max_episode_steps < steps:
            raise ValueError(f"max_episode_steps={max_episode_steps} would cut the lanes' {steps}-step "
                             f"episodes short; set episode_length instead")
        render_mode, render_fps = self.setup.render_mode, self.setup.render_fps
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r}; allowed: None, 'rgb_array'")
        self.num_envs, self.render_mode = int(num_envs), render_mode
        self.metadata = {**self.metadata, "render_fps": int(render_fps)}
        high = self.task.observation_bounds(observation_bounds(self.setup.sim.max_angle,
                                                               self.setup.sim.max_speed))
        self.single_observation_space = gym.spaces.Box(-high, high, (self.task.n_obs,), np.float32)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.lanes = LaneBatch(self.num_envs, self.setup, self.setup.record_traces)
        self.trajectory, self._x0 = self.setup.trajectory, np.array(self.setup.x0)
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self._needs_reset = np.zeros(self.num_envs, dtype=np.bool_)
        self._started = False
        self._renderer: ArmRenderer | None = None

    # ---- Gymnasium API ----------------------------------------------------------------
    def reset(self, *, seed: int | Sequence[int | None] | None = None,
              options: dict[str, Any] | None = None):
        """Reset every lane (or those of ``options["reset_mask"]``)."""
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        lanes = np.arange(self.num_envs) if mask is None else np.flatnonzero(self._mask(mask))
        seeds = self._seeds(seed)
        apply_reset_options(self, options)
        for i in lanes:
            if seeds[i] is not None or self._rngs[i] is None:
                self._rngs[i], _ = seeding.np_random(seeds[i])
        if self.family is not None and mask is None and "trajectory" not in options:
            self.trajectory = self.family.sample(self._rngs[0], 1)[0]  # shared by the lanes
            self.lanes.set_reference(self.trajectory.sample(self.setup.sim.T, self.setup.sim.Ts))
        self._started = True
        infos = self._reset_lanes(lanes, seeds)
        return self.task.observe(self.lanes.OBS), infos

    def step(self, actions: Any):
        """One control period of every lane (lanes that ended at the last step are reset)."""
        U = check_action(actions, (self.num_envs, 2))
        if not self._started:
            raise RuntimeError("step() called before reset()")
        lanes = self.lanes
        restart = np.flatnonzero(self._needs_reset)
        stepped = ~self._needs_reset
        lanes.U[:] = U
        rewards, out, costs = self._periods(stepped)  # lanes to restart are inactive: skipped
        k, status = lanes.IDX[:, 0], lanes.IDX[:, 2]
        terminated = stepped & (status != OK)
        truncated = stepped & ~terminated & (k == self.setup.sim.n_steps)
        infos: dict[str, Any] = {}
        for j, name in enumerate(OUT_NAMES[1:], start=1):
            infos[name], infos[f"_{name}"] = np.where(stepped, out[:, j], 0.0), stepped.copy()
        for j, name in enumerate((*CONSTRAINT_NAMES, "cost")):
            infos[name], infos[f"_{name}"] = np.where(stepped, costs[:, j], 0.0), stepped.copy()
        infos["t"], infos["_t"] = np.where(stepped, k * self.setup.sim.Ts, 0.0), stepped.copy()
        ended = np.flatnonzero(terminated | truncated)
        if ended.size:
            self._end_infos(infos, ended)
        if restart.size:
            self._merge(infos, self._reset_lanes(restart, [None] * self.num_envs))
        self._needs_reset = terminated | truncated
        return self.task.observe(lanes.OBS), rewards, terminated, truncated, infos

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One frame per lane (``rgb_array``)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        if self._renderer is None:
            self._renderer = ArmRenderer(self.setup.plant.l1)
        sim, lanes = self.setup.sim, self.lanes
        return tuple(self._renderer.frame(lanes.X[i], lanes.ref[lanes.IDX[i, 0]],
                                          lanes.IDX[i, 0] * sim.Ts, sim.T)
                     for i in range(self.num_envs))

    # ---- helpers ------------------------------------------------------------------------
    def _periods(self, stepped: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Run the step's periods: rewards (N,), outputs (N, 8) (terms summed), costs (N, 4)."""
        lanes, task = self.lanes, self.task
        lanes.step(1 if task.plain else task.action_repeat)  # the repeat runs in the compiled step
        if task.plain:
            rewards, out = np.where(stepped, lanes.OUT[:, 0], 0.0), lanes.OUT
            costs = lanes.COST
        else:
            acc = lanes.ACC
            ran = acc[:, ACC_RAN] > 0.0
            rewards, costs = acc[:, ACC_REW].copy(), acc[:, ACC_COST:ACC_RAN].copy()
            out = np.zeros_like(lanes.OUT)
            out[:, 1:5] = acc[:, ACC_TERMS:ACC_COST]
            out[ran, 5:] = lanes.OUT[ran, 5:]
        return rewards, out, np.concatenate([costs, costs.sum(axis=1, keepdims=True)], axis=1)

    def _mask(self, mask: Any) -> np.ndarray:
        mask = np.asarray(mask)
        if mask.shape != (self.num_envs,) or mask.dtype != np.bool_ or not mask.any():
            raise ValueError(f"options['reset_mask'] must be a bool array of shape ({self.num_envs},) "
                             f"with at least one True, got {mask!r}")
        return mask

    def _seeds(self, seed: int | Sequence[int | None] | None) -> list[int | None]:
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            return [int(seed) + i for i in range(self.num_envs)]
        seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(f"seed list must have num_envs={self.num_envs} entries, got {len(seeds)}")
        return seeds

    def _reset_lanes(self, lanes: np.ndarray, seeds: list[int | None]) -> dict[str, Any]:
        run_seeds = np.array([seeds[i] if seeds[i] is not None else run_seed_from(self._rngs[i])
                              for i in lanes], dtype=np.int64)
        x0 = np.broadcast_to(self._x0, (len(lanes), 6))
        if self.x0_spread is not None:
            x0 = np.stack([draw_x0(self._x0, self.x0_spread, self._rngs[i]) for i in lanes])
        self.lanes.reset(lanes, run_seeds, x0)
        self._needs_reset[lanes] = False
        mask = np.zeros(self.num_envs, dtype=np.bool_)
        mask[lanes] = True
        seed_arr = np.zeros(self.num_envs, dtype=np.int64)
        seed_arr[lanes] = run_seeds
        return {"run_seed": seed_arr, "_run_seed": mask, "t": np.zeros(self.num_envs), "_t": mask.copy()}

    def _end_infos(self, infos: dict[str, Any], ended: np.ndarray) -> None:
        n, Ts = self.num_envs, self.setup.sim.Ts
        lanes = self.lanes
        mask = np.zeros(n, dtype=np.bool_)
        mask[ended] = True
        status = lanes.IDX[:, 2].copy()
        t_end = lanes.IDX[:, 0] * Ts
        reasons = np.full(n, None, dtype=object)
        reasons[ended] = [REASONS[int(s)] for s in status[ended]]
        for key, value in (("status", np.where(mask, status, 0)), ("reason", reasons),
                           ("t_end", np.where(mask, t_end, 0.0))):
            infos[key], infos[f"_{key}"] = value, mask.copy()
        if lanes.record_traces:
            m = self.setup.metrics(lanes.err[ended], lanes.cmd[ended], status[ended], t_end[ended])
            metrics: dict[str, Any] = {}
            for name, v in m.items():
                full = np.zeros(n, dtype=v.dtype)
                full[ended] = v
                metrics[name], metrics[f"_{name}"] = full, mask.copy()
            infos["metrics"], infos["_metrics"] = metrics, mask.copy()

    def _merge(self, infos: dict[str, Any], extra: dict[str, Any]) -> None:
        for key, value in extra.items():
            if key.startswith("_") or key not in infos:
                if key.startswith("_") and key in infos:
                    infos[key] = infos[key] | value
                else:
                    infos[key] = value
            else:
                infos[key] = np.where(extra[f"_{key}"], value, infos[key])


CapriArmVectorEnv.__init__.__signature__ = env_signature(  # type: ignore[attr-defined]
    CapriArmVectorEnv.__init__, "num_envs", "max_episode_steps")
