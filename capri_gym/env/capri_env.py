"""``CapriArmEnv``: the Capri flexible-joint arm with its rig's sensors and actuators."""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np

from capri_gym.config import check_keys
from capri_gym.env.lanes import ACC_COST, ACC_RAN, ACC_REW, ACC_TERMS, OUT_NAMES, LaneBatch
from capri_gym.env.layout import REF_BOUNDS, observation_bounds
from capri_gym.env.render import ArmRenderer, HumanViewer
from capri_gym.env.setup import EnvSetup, env_signature
from capri_gym.env.task import CONSTRAINT_NAMES
from capri_gym.metrics import compute_metrics
from capri_gym.scenario import metric_window
from capri_gym.sim.core import OK, REASONS
from capri_gym.trajectories.families import make_family, parse_family_spec

__all__ = ["CapriArmEnv", "RESET_OPTIONS", "run_seed_from", "draw_x0", "create_setup"]

RESET_OPTIONS = ("trajectory", "x0")
_INFO_KEYS = OUT_NAMES[1:]
_STEP_KEYS = (*_INFO_KEYS, *CONSTRAINT_NAMES)  # info of a step: the lanes' outputs, then the monitor
_TERMS = slice(1, 5)  # the reward terms among the lanes' outputs


def run_seed_from(np_random: np.random.Generator) -> int:
    """The run seed of an episode reset without a seed: drawn from the env's own generator."""
    return int(np_random.integers(0, 2**63 - 1))


def reference_family(trajectory: Any, episode_length: float) -> Any:
    """The family of a ``"family:<name>"`` trajectory (one member drawn per reset, feasible over
    the episode), else ``None``."""
    name = parse_family_spec(trajectory)
    return make_family(name, duration=float(episode_length)) if name is not None else None


def draw_x0(x0: np.ndarray, spread: tuple[float, float] | None, rng: np.random.Generator) -> np.ndarray:
    """``x0`` plus uniform offsets: angles +-spread[0] (rad), speeds +-spread[1] (rad/s)."""
    if spread is None:
        return x0
    lim = np.repeat(np.asarray(spread, dtype=float), 3)
    return x0 + rng.uniform(-lim, lim)


def create_setup(kwargs: dict[str, Any]) -> tuple[EnvSetup, Any]:
    """The env's setup and its reference family (``trajectory="family:..."``), if any."""
    family = reference_family(kwargs.get("trajectory"), kwargs.get("episode_length") or 20.0)
    if family is not None:
        kwargs = {**kwargs, "trajectory": family.member(0)}
    return EnvSetup.create(**kwargs), family


def check_action(action: Any, shape: tuple[int, ...]) -> np.ndarray:
    """The action as float64 of ``shape`` (finiteness is checked by the compiled step)."""
    u = np.asarray(action, dtype=np.float64)
    if u.shape != shape:
        raise ValueError(f"action must have shape {shape} (current commands in units of 2.4 A), "
                         f"got {u.shape}")
    return u


class CapriArmEnv(gym.Env[np.ndarray, np.ndarray]):
    """The 2-DOF Capri flexible-joint robot tracking a reference through its rig's sensors.

    ## Description

    A planar two-link arm (no gravity) of the Laboratoire d'Automatique de Grenoble, both
    motors on the base; joint 1 is rigid, joint 2 drives link 2 through an elastic cable
    (k = 50 N m/rad, flexible mode 13.7 Hz). The agent commands the two motor currents every
    1 ms and must make the link angles (p11, p12) follow a reference trajectory (the paper's
    trajectories 1-3 or a user definition). It sees only what the rig's controllers saw: the
    encoder, potentiometer and tachometer readings of the artefact profile, never the true
    state (with ``artefacts="ideal"`` they coincide). The physics is the simulation core's
    (closed-form dynamics, zero-order hold, RK4 with 2 substeps of 0.5 ms by default, 6 with
    friction; within 1e-6 rad of the spec's 10), the sensor and
    actuator stages those of ``capri-artefacts.md`` (section 3 order): a paper controller run
    through :class:`capri_gym.ControllerPolicy` gives bit for bit the errors of
    ``capri_gym.rollout`` and of the batched evaluator for the same seed and profile.

    ## Action Space

    ``Box(-1, 1, (2,), float32)``: the current commands Ic1, Ic2 in units of 2.4 A (1 = the
    software limit, 7.5 N m link side). They pass through the software current limit and the
    12-bit DAC of the profile, and act after the profile's computation delay. Larger finite
    values are accepted (a controller's unclipped computation): the limit clips them and the
    episode metrics see them unclipped. Float64 actions are used without rounding.
    Non-finite actions raise ``ValueError``.

    | index | action | unit |
    | --- | --- | --- |
    | 0 | Ic1, motor-1 current command | 2.4 A |
    | 1 | Ic2, motor-2 current command | 2.4 A |

    ## Observation Space

    ``Box(-high, high, (18,), float32)`` (:data:`capri_gym.env.OBS_FIELDS`), at t_k = k Ts:

    | index | name | unit | meaning |
    | --- | --- | --- | --- |
    | 0 | p11m | rad | link-1 (= motor-1) angle from the motor-1 encoder |
    | 1 | p12m | rad | link-2 absolute angle: encoder p11 + elbow potentiometer (16-bit ADC) |
    | 2 | p22m | rad | motor-2 chain angle, link side, from the motor-2 encoder |
    | 3 | v11m | rad/s | p11' from tachometer 1 (ripple, noise, clipping, burst, 16-bit ADC) |
    | 4 | v12m | rad/s | p12' estimate: low-passed backward difference of p12m |
    | 5 | v22m | rad/s | p22' from tachometer 2 |
    | 6-10 | p11d, p11d', ..., p11d'''' | rad ... rad/s^4 | desired link-1 angle, derivatives 0-4 |
    | 11-15 | p12d, p12d', ..., p12d'''' | rad ... rad/s^4 | desired link-2 angle, derivatives 0-4 |
    | 16 | u1_prev | 2.4 A | previous action of joint 1, clipped to [-1, 1] |
    | 17 | u2_prev | 2.4 A | previous action of joint 2, clipped to [-1, 1] |

    Bounds: angles 2 ``max_angle``, speeds 2 ``max_speed`` (twice the divergence bounds, so
    noise never reaches them), reference orders 0-4: 1e1, 1e3, 1e5, 1e7, 1e9 (the paper's
    references peak at 0.8 rad, 9.4 rad/s, 130 rad/s^2, 1.7e5 rad/s^4); values beyond are
    clipped (the terminal observation of a diverged run, a user reference beyond the bounds).

    ## Rewards

    Per step, with the errors of the true angles at the new sample t_(k+1) and u the action:

        reward = -w_e11 (p11 - p11d)^2 Ts / 1e-4 - w_e12 (p12 - p12d)^2 Ts / 1e-4
                 - w_input (clip(u1)^2 + clip(u2)^2) - w_termination [diverged]

    so that the tracking terms summed over 10-20 s are the paper's criterion err1 + err2 in
    its unit 1e-4 rad^2 s; clip(u) clips the action to [-1, 1] (the current the software limit
    lets through). On a diverging step the errors are clipped to the angle bounds of the
    observation, so that every reward is finite. Defaults: w_e11 = w_e12 = 1, w_input = 1e-3,
    w_termination = 1e4 (the failure level of err2). Every term is in ``info``
    (``reward_e11``, ``reward_e12``, ``reward_input``, ``reward_termination``, uncapped: the
    paper's criterion) with the errors ``e11``, ``e12`` (true angles) and ``e12m`` (measured p12).

    With ``cost_cap = c`` (the registered variants: 10, an error of 1 rad) each tracking term
    is capped at c per period, and the divergence penalty becomes w_termination + n_periods
    (2 c + 2 w_input): more than any episode that does not diverge can cost, so a diverging
    policy's return is below every non-diverging policy's (:mod:`capri_gym.env.task`). With
    ``action_repeat = N`` a step holds the action for N periods and its reward and reward
    terms are sums over them (``e11``, ``e12``, ``e12m`` those of the last sample).

    Constraint monitor, every step: ``cost_current`` (commands beyond the software limit),
    ``cost_speed`` (p11', p22' beyond the tachometers' 6.98 rad/s), ``cost_deflection``
    (|p22 - p12| beyond 0.1 rad), each the relative excess summed over the step's periods,
    and their sum ``cost`` (0 when every constraint holds).

    ## Starting State

    The arm at rest, x0 = 0 (``x0`` argument or reset option for another state), stage states
    as in section 3 (filter and tachometers without history, no previous command). The run
    seed of ``reset(seed=s)`` is s: it seeds the potentiometer, tachometer and mismatch streams
    exactly as ``rollout(..., seed=s)`` does. ``reset()`` without a seed draws the run seed
    from the env's generator (``info["run_seed"]``).

    ## Episode End

    * Termination: divergence, as in the simulation core: |angle| > ``max_angle`` (20 rad),
      |speed| > ``max_speed`` (500 rad/s) or a non-finite state; ``info["reason"]`` says which.
    * Truncation: the time limit ``episode_length`` (20 s = 20 000 steps).

    At the end ``info["metrics"]`` holds the section-5 metrics of the episode (err1, err2,
    err2_meas, Ic RMS, chattering, HF RMS, Ic peak, saturation fraction, failed, ...) computed by
    :func:`capri_gym.metrics.compute_metrics` on the episode's traces (window 10-20 s, or the
    second half of a shorter episode).

    ## Arguments

    ```python
    gymnasium.make("capri_gym/CapriArm-v0", trajectory=1, artefacts="paper")
    ```

    * ``scenario``: a :class:`capri_gym.Scenario` to start from (default ``Scenario()``);
      each argument below that is given replaces its field.
    * ``trajectory``: 1, 2, 3, a user definition file or mapping, a Reference (default 1), or
      ``"family:sines"`` / ``"family:steps"``: a new member of that family
      (:mod:`capri_gym.trajectories.families`) drawn from the env's generator at every reset.

    * ``artefacts``: artefact profile name (``ideal``, ``paper`` (default), ``realistic``, one
      stage alone, ...), file, mapping or ``ArtefactConfig``; ``artefact_overrides``:
      ``{"stage.param": value}``.
    * ``plant``: true plant before mismatch (``PlantParams`` or a variant name; default
      ``chain25``); ``belief``: the parameters a controller believes (default: ``plant``).
    * ``episode_length`` (s, 20), ``control_period`` (s, 1e-3), ``substeps`` (RK4 steps per
      period; default auto: 2, 6 with friction), ``max_angle`` (rad, 20), ``max_speed`` (rad/s, 500).
    * ``reward_weights``: mapping of ``e11``, ``e12``, ``input``, ``termination``.
    * ``x0``: initial state (6 values, rad and rad/s).
    * ``render_mode``: ``None``, ``"rgb_array"`` or ``"human"``; ``render_fps`` (50): human
      mode shows one frame every 1 / (render_fps Ts) steps.
    * ``record_traces``: keep the error and command traces for the end-of-episode metrics
      (also :meth:`episode_metrics`, e.g. after a shorter ``TimeLimit``).
    * ``cost_cap``: cap of each tracking term per period (``None``: uncapped, default).
    * ``action_repeat``: control periods per step (default 1; the controller period stays
      ``control_period``).
    * ``obs_scaling``: ``None`` (the 18 entries above) or ``"fixed"``: each entry divided by a
      fixed physical scale (angles 1 rad, speeds 10 rad/s, reference orders 1, 10, 1e2, 1e3,
      1e4), then the measured errors p11m - p11d, p12m - p12d (/0.1 rad), v11m - p11d',
      v12m - p12d' (/1 rad/s) and the deflection p22m - p12m (/0.1 rad): 23 entries clipped
      to +-100 (:data:`capri_gym.env.task.SCALED_NAMES`).
    * ``scenario_overrides``: dotted Scenario fields applied after the arguments above, e.g.
      ``{"plant.k": 50.0, "artefacts.tachometers.clip": False}`` (``capri rl train --set``).
    * ``x0_spread``: (rad, rad/s): each reset adds uniform offsets within +-spread to the
      angles and speeds of ``x0`` (drawn from the env's generator, so ``reset(seed=s)``
      repeats them).

    Registered variants (:mod:`capri_gym.env.variants`): ``capri_gym/CapriArm-Ideal-v0``,
    ``-Rig-v0``, ``-Random-v0``, ``-Transfer-v0`` (capped cost, 5 ms actions, scaled
    observation, 2 s episodes) and ``capri_gym/CapriArm-v0`` (the defaults above).


    Reset options: ``{"trajectory": spec, "x0": state}``; both stay in force for the
    following resets.

    ## Version History

    * v0: initial version (sensor and actuator artefacts of capri-artefacts.md, 18-entry
      observation); the options ``cost_cap``, ``action_repeat``, ``obs_scaling`` and
      ``x0_spread`` and the constraint costs were added without changing the defaults.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 50}

    def __init__(self, **kwargs: Any):
        self.setup, self.family = create_setup(kwargs)
        self.task, self.x0_spread = self.setup.task, self.setup.x0_spread
        self._plain, self._raw_obs = self.task.plain, self.task.obs_scaling is None
        render_mode, render_fps = self.setup.render_mode, self.setup.render_fps
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r}; allowed: None, {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": render_fps}
        self.steps_per_frame = max(1, round(1.0 / (render_fps * self.setup.sim.Ts)))
        high = self.task.observation_bounds(observation_bounds(self.setup.sim.max_angle,
                                                               self.setup.sim.max_speed))
        self.observation_space = gym.spaces.Box(-high, high, (self.task.n_obs,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.lanes = LaneBatch(1, self.setup, self.setup.record_traces)
        self._lane, self._seed = np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.uint64)
        self.trajectory, self._x0 = self.setup.trajectory, np.array(self.setup.x0)
        _warn_if_clipped(self.lanes.ref)
        self._Ts = self.setup.sim.Ts
        self._done = True
        self._renderer: ArmRenderer | None = None
        self._viewer: HumanViewer | None = None

    # ---- Gymnasium API ----------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode; ``options``: ``trajectory``, ``x0`` (see the class docstring)."""
        super().reset(seed=seed)
        apply_reset_options(self, options)
        if self.family is not None and not (options and "trajectory" in options):
            self.trajectory = self.family.sample(self.np_random, 1)[0]
            self.lanes.set_reference(self.trajectory.sample(self.setup.sim.T, self.setup.sim.Ts))
        run_seed = int(seed) if seed is not None else run_seed_from(self.np_random)
        x0 = draw_x0(self._x0, self.x0_spread, self.np_random)
        self._seed[0] = run_seed
        self.lanes.reset(self._lane, self._seed, x0[None])
        self._done = False
        if self.render_mode == "human":
            self.render()
        return self._obs(), {"run_seed": run_seed, "t": 0.0}

    def step(self, action: Any):
        """One control period under ``action`` (current commands in units of 2.4 A)."""
        if self._done:
            raise RuntimeError("step() called after the episode ended (or before reset()); call reset()")
        lanes = self.lanes
        if type(action) is np.ndarray and action.shape == (2,):
            lanes.U[0] = action  # fast path; float64 kept exact, float32 widened exactly
        else:
            lanes.U[0] = check_action(action, (2,))
        reward, info = self._periods()
        k, _, status, _ = lanes.IDX[0].tolist()
        terminated = status != OK
        truncated = not terminated and k == lanes.n_steps
        info["t"] = k * self._Ts
        if terminated or truncated:
            self._done = True
            info.update(self._episode_end(status, k))
        if self.render_mode == "human" and (k % self.steps_per_frame == 0 or self._done):
            self.render()
        return self._obs(), reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """The current frame (``rgb_array``), or show it in a window (``human``)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        if self._renderer is None:
            self._renderer = ArmRenderer(self.setup.plant.l1)
        k = int(self.lanes.IDX[0, 0])
        sim = self.setup.sim
        frame = self._renderer.frame(self.lanes.X[0], self.lanes.ref[k], k * sim.Ts, sim.T)
        if self.render_mode == "rgb_array":
            return frame
        if self._viewer is None:
            self._viewer = HumanViewer(self.metadata["render_fps"])
        self._viewer.show(frame)
        return None

    def close(self) -> None:
        """Close the viewer window, if any."""
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None

    def episode_metrics(self) -> dict[str, float]:
        """The section-5 metrics of the episode so far (window: the second half of the time run
        if shorter than the episode), e.g. after a ``TimeLimit`` cut the episode short."""
        k, status = int(self.lanes.IDX[0, 0]), int(self.lanes.IDX[0, 2])
        if not self.lanes.record_traces or k == 0:
            raise RuntimeError("episode_metrics() needs record_traces=True and at least one step")
        return self._episode_end(status, k, cut=k < self.lanes.n_steps and status == OK)["metrics"]

    # ---- exact signals, for ControllerPolicy and tests ---------------------------------
    @property
    def time(self) -> float:
        """Current time t_k (s)."""
        return int(self.lanes.IDX[0, 0]) * self.setup.sim.Ts

    @property
    def measurement(self) -> np.ndarray:
        """The exact float64 measured vector y at t_k (what the observation rounds)."""
        return self.lanes.Y[0]

    @property
    def reference(self) -> np.ndarray:
        """The (2, 5) float64 reference block at t_k."""
        return self.lanes.ref[int(self.lanes.IDX[0, 0])]

    @property
    def state(self) -> np.ndarray:
        """The true state x(t_k) (rad, rad/s): for analysis only, not part of the observation."""
        return self.lanes.X[0].copy()

    @property
    def artefact_array(self) -> np.ndarray:
        """The packed artefact array of the lane (for ``kernels.command_from_torque``)."""
        return self.lanes.A[0]

    # ---- helpers ------------------------------------------------------------------------
    def _obs(self) -> np.ndarray:
        obs = self.lanes.OBS[0]
        return obs.copy() if self._raw_obs else self.task.observe(obs[None])[0]

    def _periods(self) -> tuple[float, dict[str, Any]]:
        """Run the step's control periods under the action in ``U``; reward and info.

        One period (no cap): the lanes' reward and terms as they are. Otherwise the capped
        rewards (:class:`TaskOptions`) and the terms summed over the periods run, by the
        compiled step (``LaneBatch.step(action_repeat)``, its sums ``ACC``).
        """
        lanes, task = self.lanes, self.task
        lanes.step(1 if self._plain else task.action_repeat)
        out = lanes.OUT[0].tolist()
        if self._plain:
            costs = lanes.COST[0].tolist()
            info: dict[str, Any] = dict(zip(_STEP_KEYS, out[1:] + costs))
            info["cost"] = costs[0] + costs[1] + costs[2]
            return out[0], info
        acc = lanes.ACC[0].tolist()
        reward, terms, costs = acc[ACC_REW], acc[ACC_TERMS:ACC_COST], acc[ACC_COST:ACC_RAN]
        info = dict(zip(_STEP_KEYS, [*terms, *out[_TERMS.stop:], *costs]))
        info["cost"] = costs[0] + costs[1] + costs[2]
        return reward, info

    def _episode_end(self, status: int, k: int, cut: bool = False) -> dict[str, Any]:
        """Status, reason, end time and metrics (window of the time actually run if ``cut`` short)."""
        end: dict[str, Any] = {"status": status, "reason": REASONS[status], "t_end": k * self.setup.sim.Ts}
        if self.lanes.record_traces:
            err, cmd = self.lanes.err[0], self.lanes.cmd[0]
            m = (compute_metrics(err, cmd, status, end["t_end"], self._Ts, metric_window(end["t_end"]),
                                 i_max=self.setup.current_limits) if cut
                 else self.setup.metrics(err, cmd, status, end["t_end"]))
            end["metrics"] = {name: v.item() for name, v in m.items()}
        return end


CapriArmEnv.__init__.__signature__ = env_signature(CapriArmEnv.__init__)  # type: ignore[attr-defined]


def apply_reset_options(env: Any, options: Mapping[str, Any] | None) -> None:
    """Apply the reset options ``trajectory`` and ``x0`` to a Capri env (single or vector)."""
    if not options:
        return
    check_keys(options, RESET_OPTIONS, "reset option(s)")
    if "trajectory" in options:
        ref = env.setup.replace(trajectory=options["trajectory"]).samples
        _warn_if_clipped(ref)
        env.lanes.set_reference(ref)
        env.trajectory = options["trajectory"]
    if "x0" in options:
        env._x0 = np.array(env.setup.replace(x0=options["x0"]).x0)


def _warn_if_clipped(ref: np.ndarray) -> None:
    peak = np.abs(ref).max(axis=(0, 1))
    if np.any(peak > np.asarray(REF_BOUNDS)):
        warnings.warn(f"reference derivatives {peak.tolist()} exceed the observation bounds "
                      f"{REF_BOUNDS}: the observation clips them", stacklevel=3)
