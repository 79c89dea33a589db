"""The tuner's view of the batched evaluator :func:`capri_gym.rollout.run_scenario`.

:class:`Setting` is a controller on a :class:`capri_gym.Scenario` (everything but the gains
and seeds that defines a lane); :meth:`Setting.evaluate` is the
``evaluate(gains (M, G), seeds (M,)) -> metrics`` function the objective calls, one
``run_scenario`` call per batch of M lanes, on its metrics-only path (blocks of lanes, traces
dropped).
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import signal
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from capri_gym.controllers import Controller
from capri_gym.rollout import BatchRollout, run_scenario
from capri_gym.scenario import Scenario

__all__ = ["Setting", "CompileAhead"]


@dataclass(frozen=True, eq=False)
class Setting:
    """One controller on one scenario (trajectory, artefacts, plant, sampling).

    Attributes
    ----------
    controller
        The configured controller (its gain spec gives names, bounds, paper values).
    scenario
        The experiment; its belief is the controller's (``Setting.create`` sets it).
    core
        The compiled core of every batched call (:data:`capri_gym.sim.tiles.CORES`).
    """

    controller: Controller
    scenario: Scenario
    core: str = "scalar"

    @classmethod
    def create(cls, controller: Controller, scenario: Scenario, core: str = "scalar") -> Setting:
        """``controller`` on ``scenario``, the scenario believing what the controller believes."""
        return cls(controller, scenario.replace(belief=controller.belief), core)

    @property
    def paper_traj(self) -> int | None:
        """1, 2 or 3 for the paper's trajectories, else ``None``."""
        return self.scenario.paper_trajectory

    def replace(self, **changes: Any) -> Setting:
        """The same controller on the scenario with fields changed (``Scenario.replace`` names:
        ``plant=...`` for another true plant, the belief staying the controller's)."""
        return dataclasses.replace(self, scenario=self.scenario.replace(**changes))

    def with_core(self, core: str) -> Setting:
        """The same setting run on another compiled core."""
        return self if core == self.core else dataclasses.replace(self, core=core)

    def with_traj(self, traj: Any) -> Setting:
        """The same setting on another trajectory."""
        return self.replace(trajectory=traj)

    def rollout(self, gains: np.ndarray, seeds: np.ndarray, record_full: bool = False,
                traces: bool = True) -> BatchRollout:
        """One batched run: (M, G) table-unit gains, (M,) seeds (``traces=False``: metrics only)."""
        return run_scenario(self.scenario, self.controller, np.atleast_2d(np.asarray(gains, dtype=float)),
                            np.asarray(seeds, dtype=np.int64), record_full=record_full,
                            check_bounds=False, core=self.core, traces=traces)

    def evaluate(self, gains: np.ndarray, seeds: np.ndarray) -> Mapping[str, np.ndarray]:
        """Metrics of M lanes (``compute_metrics`` output) on the metrics-only path: blocks of
        lanes whose traces are dropped, so that memory stays bounded for any M."""
        return self.rollout(gains, seeds, traces=False).metrics

    def compile_ahead(self) -> CompileAhead:
        """Start compiling this setting's kernel in a new process, now (see
        :class:`CompileAhead`)."""
        return CompileAhead(self)

    def describe(self) -> dict[str, Any]:
        """Plain data for the run's config and provenance."""
        s = self.scenario.resolved()
        return {
            "controller": self.controller.describe(),
            "trajectory": s.reference.describe(),
            "artefacts": s.artefacts.name,
            "artefacts_resolved": s.artefacts.to_dict(),
            "sim": dataclasses.asdict(s.sim),  # substeps as run
            "plant": s.plant.variant_name,
            "plant_params": dataclasses.asdict(s.plant),  # as run: a --set plant.* shows here
            "belief_params": dataclasses.asdict(s.belief_params),
            "core": self.core,
        }


class CompileAhead:
    """A setting's kernel compiling in another process, into the disk cache.

    This process then finds the kernel in the cache at its first call. A run that searches on
    one core and reports on another starts the report core's compile here while it compiles
    and runs the search core on the other CPU: on 2 cores the two first compiles overlap
    instead of adding up. The child ignores Ctrl-C and is a daemon, so an interrupted run
    exits at once (the child is stopped, not waited for); a failure only means that this
    process compiles the kernel itself.
    """

    def __init__(self, setting: Setting) -> None:
        ctx = multiprocessing.get_context("spawn")
        self._answer, send = ctx.Pipe(duplex=False)
        self._process = ctx.Process(target=_compile_child, args=(setting, send), daemon=True)
        self._process.start()
        send.close()

    def wait(self) -> str | None:
        """Wait for the child: ``None`` when the kernel is compiled, else why not (one line)."""
        self._process.join()
        if self._answer.poll():
            return self._answer.recv()
        return f"the compiling process ended with exit code {self._process.exitcode}"


def _compile_child(setting: Setting, answer: Any) -> None:
    """The child of :class:`CompileAhead`: compile, say how it went, never a traceback."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    try:
        _compile(setting)
    except Exception as exc:  # reported by the parent, which then compiles the kernel itself
        first = (str(exc).splitlines() or [""])[0]
        answer.send(f"{type(exc).__name__}: {first}")
    else:
        answer.send(None)


def _compile(setting: Setting) -> None:
    """Run ``setting``'s kernel once on a 10 ms episode: every compile-time constant of a
    kernel (controller, stages, substeps, core, noise) is the setting's, the length is not."""
    scenario = setting.scenario.replace(**{"sim.T": 0.01})
    spec = setting.controller.spec
    gains = (0.5 * (spec.lower + spec.upper))[None]  # inside the bounds, whatever the controller
    scenario.lane_inputs(setting.controller, gains, [0], None, False).run(False, setting.core)
