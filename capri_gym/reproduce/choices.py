"""The [CHOICE]s in force during a reproduction, read from the objects and configs that ran.

Every value below is read at run time: controller options from the configured controllers
(:meth:`Controller.describe`), the plant's [CHOICE] parameters from ``configs/plant.yaml``,
the trajectories' [CHOICE] keys from the comments of ``configs/trajectories.yaml`` with the
values of the built references, sampling from the rollout provenance, and the artefact
parameters from the resolved profiles. Only the register numbers are fixed here: ``M#`` for
the ambiguity register of capri-model.md section 13, ``A#`` for the artefact choice register
of capri-artefacts.md section 10.
"""

from __future__ import annotations

import re
from typing import Any

from capri_gym.artefacts import ArtefactConfig
from capri_gym.config import config_dir, load_config
from capri_gym.metrics import FAIL_ERR2, PAPER_ERR_UNIT
from capri_gym.model.params import PlantParams
from capri_gym.reproduce.runner import Results
from capri_gym.rollout import OFFSET_X0, metric_window
from capri_gym.trajectories import make_reference

__all__ = ["choices_in_force", "artefact_choices", "trajectory_choices"]

_OPTION_REGISTER = {"gain_scale": "M5", "kc": "M6", "spb_correction": "M12", "rigid_joint2": "M13",
                    "c4_base": "M14", "belief": "M3, M4"}
_PLANT_REGISTER = {"I_R": "M3", "Kt": "M7"}
_TRAJ_REGISTER = {"phase": "M8", "a": "M9", "square": "M10", "n": "M11"}
_CHOICE_LINE = re.compile(r"^\s+(\w+):\s*(\S+)\s*#\s*\[CHOICE\]\s*(.*)$")
_TRAJ_KEY = re.compile(r'^"?(\w+)"?:\s*(#.*)?$')


def _row(register: str, topic: str, value: Any, source: str) -> dict[str, Any]:
    return {"register": register, "topic": topic, "value": value, "source": source}


def trajectory_choices(trajectories: tuple[int, ...]) -> list[dict[str, Any]]:
    """Rows for every ``# [CHOICE]`` key of ``configs/trajectories.yaml`` of these trajectories."""
    rows, current = [], None
    for line in (config_dir() / "trajectories.yaml").read_text().splitlines():
        head = _TRAJ_KEY.match(line)
        if head and not line.startswith(" "):
            current = head.group(1)
            continue
        m = _CHOICE_LINE.match(line)
        if m and current is not None and current.isdigit() and int(current) in trajectories:
            key, _, comment = m.groups()
            value = make_reference(int(current)).describe()[key]
            rows.append(_row(_TRAJ_REGISTER.get(key, "M"), f"trajectory {current}: {key} ({comment})",
                             value, "configs/trajectories.yaml"))
    return rows


def artefact_choices(case: str, profile: ArtefactConfig, plant: PlantParams) -> list[dict[str, Any]]:
    """Rows A1-A11 of the artefact choice register for one resolved profile."""
    src = f"artefact profile {case!r}"
    e, p, v, d = profile.encoders, profile.potentiometer, profile.velocity, profile.dac
    t, off = profile.tachometers, "off"
    clip = f"{t.clipping_speed(plant.N):.4g} rad/s link side" if t.clip else "no clipping"
    clip = clip if t.enabled else off
    return [
        _row("A1", "encoder lines per motor revolution",
             f"{e.lines:g} x{e.multiplication:g}" if e.enabled else off, src),
        _row("A2", "potentiometer mounting", p.mounting if p.enabled else off, src),
        _row("A3", "potentiometer noise (rad RMS)", p.sigma if p.enabled else off, src),
        _row("A4", "p12' estimate cut-off (Hz)", v.cutoff_hz if v.enabled else off, src),
        _row("A5", "tachometer clipping", clip, src),
        _row("A6", "tachometer ripple / noise (V)",
             f"{t.ripple:g} / {t.noise_v:g}" if t.enabled else off, src),
        _row("A7", "post-saturation burst (V RMS)", t.burst_v if t.enabled and t.clip else off, src),
        _row("A8", "DAC full scale (A)", d.full_scale_a if d.enabled else off, src),
        _row("A9", "computation delay (s)", profile.delay_s, src),
        _row("A10", "motor friction", off if profile.friction is None else str(profile.friction), src),
        _row("A11", "plant/belief mismatch", off if profile.mismatch is None else str(profile.mismatch), src),
    ]


def choices_in_force(results: Results) -> dict[str, list[dict[str, Any]]]:
    """Every [CHOICE] of the run, grouped: ``model``, ``controllers``, ``run``, ``artefacts``.

    Returns
    -------
    dict
        Group -> rows ``{"register", "topic", "value", "source"}``.
    """
    cfg = results.cfg
    plant = PlantParams.default()
    params = load_config("plant")["parameters"]
    model = [_row("M3, M4", "inertia variant (actuator chain, reduction)", plant.variant_name,
                  "configs/plant.yaml default_variant")]
    for name, entry in params.items():
        if "[CHOICE]" in str(entry.get("provenance", "")):
            model.append(_row(_PLANT_REGISTER.get(name, "M"), f"{name}: {entry['provenance']}",
                              f"{entry['value']} {entry.get('unit', '')}".strip(), "configs/plant.yaml"))
    model += trajectory_choices(tuple(sorted(set(cfg.trajectories) | {cfg.transient.trajectory})))
    controllers = []
    for name, ran in results.run_provenance.items():
        for key, value in ran.items():
            if key in _OPTION_REGISTER:
                controllers.append(_row(_OPTION_REGISTER[key], f"{name}: {key}", value,
                                        "the configured Controller (rollout provenance)"))
    prov = next(iter(results.run_provenance.values()), {})
    w = metric_window(cfg.T)
    run = [
        _row("M7", "torque limits (N m, link side)", cfg.saturation, cfg.source),
        _row("M18", "nonzero initial state [p11, p12, p22, p11', p12', p22']", OFFSET_X0.tolist(),
             "capri_gym.rollout.OFFSET_X0"),
        _row("M19", "error window (s) and table unit (rad^2 s)", f"{w[0]:g}-{w[1]:g}, {PAPER_ERR_UNIT:g}",
             "capri_gym.metrics"),
        _row("A14", "failure: diverged or err2 above (1e-4 rad^2 s)", FAIL_ERR2, "capri_gym.metrics"),
        _row("-", "control period Ts (s) / RK4 substeps per period",
             f"{prov.get('Ts')} / {prov.get('substeps')}", "SimConfig defaults (rollout provenance)"),
    ]
    arte = [dict(r, topic=f"{case}: {r['topic']}") for case, profile in results.profiles.items()
            for r in artefact_choices(case, profile, plant)]
    return {"model": model, "controllers": controllers, "run": run, "artefacts": arte}
