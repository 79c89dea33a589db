"""Plant parameters of the Capri robot as a frozen, validated dataclass.

Values, units and provenance come from ``configs/plant.yaml`` (capri-model.md sections 3-4).
The reflected actuator inertias ``J11`` and ``J22`` are derived from the drive chain
(section 4) unless given explicitly.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

from capri_gym.config import load_config

__all__ = ["PlantParams", "reflected_inertias", "VARIANTS"]

_CHAIN_FIELDS = ("I_M1", "I_M2", "I_R", "I_P2", "I_P4", "I_P6", "I_B9", "rho1", "rho2")


def _f(unit: str, doc: str) -> Any:
    return field(metadata={"unit": unit, "doc": doc})


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters of the 2-DOF Capri arm, link side, SI.

    Attributes are named as in capri-model.md. ``J11`` and ``J22`` are the actuator
    inertias reflected to the link side (kg m^2); the other chain fields only document how
    they were obtained (and feed :func:`reflected_inertias`). Construct with
    :meth:`default` or :meth:`variant`; ``dataclasses.replace`` keeps ``J11``/``J22`` fixed.
    """

    m2: float = _f("kg", "mass of link 2")
    l1: float = _f("m", "length of link 1 (joint 1 to joint 2)")
    a2: float = _f("m", "distance joint 2 to the centre of mass of link 2")
    I1: float = _f("kg m^2", "inertia of link 1 about joint 1")
    I2: float = _f("kg m^2", "inertia of link 2 about its centre of mass")
    k: float = _f("N m/rad", "stiffness of the elastic joint 2")
    J11: float = _f("kg m^2", "actuator-1 chain inertia, link side")
    J22: float = _f("kg m^2", "actuator-2 chain inertia, link side")
    I_M1: float = _f("kg m^2", "rotor inertia of motor 1")
    I_M2: float = _f("kg m^2", "rotor inertia of motor 2")
    I_R: float = _f("kg m^2", "intermediate-shaft inertia")
    I_P2: float = _f("kg m^2", "motor-shaft pulleys A2/B2")
    I_P4: float = _f("kg m^2", "intermediate-shaft pulleys A4/B4")
    I_P6: float = _f("kg m^2", "intermediate-shaft pulleys A6/B6")
    I_B9: float = _f("kg m^2", "pulleys B8/B9 on the joint-1 axis (chain 2)")
    rho1: float = _f("-", "speed ratio motor shaft -> intermediate shaft")
    rho2: float = _f("-", "speed ratio intermediate shaft -> joint pulley")
    Kt: float = _f("N m/A", "motor torque constant (both motors)")
    variant_name: str = field(default="custom", compare=False)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            if f.name == "variant_name":
                continue
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                raise TypeError(f"PlantParams.{f.name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"PlantParams.{f.name} must be finite, got {value!r}")
        for name in ("m2", "l1", "a2", "I1", "I2", "k", "J11", "J22", "Kt"):
            if getattr(self, name) <= 0.0:
                raise ValueError(
                    f"PlantParams.{name} must be > 0, got {getattr(self, name)!r} "
                    f"({self.unit(name)})"
                )
        for name in ("I_M1", "I_M2", "I_R", "I_P2", "I_P4", "I_P6", "I_B9"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"PlantParams.{name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("rho1", "rho2"):
            if not 0.0 < getattr(self, name) <= 1.0:
                raise ValueError(f"PlantParams.{name} must be in (0, 1], got {getattr(self, name)!r}")
        if self.d11 * self.d22 - self.h**2 <= 0.0:
            raise ValueError("inertia matrix D is not positive definite for these parameters")

    # ---- construction -------------------------------------------------------------------
    @classmethod
    def default(cls) -> PlantParams:
        """The default plant (variant ``chain25``)."""
        return cls.variant(_plant_config()["default_variant"])

    @classmethod
    def variant(cls, name: str = "chain25", **overrides: float) -> PlantParams:
        """A named inertia variant with optional field overrides.

        Parameters
        ----------
        name
            One of ``chain25`` (default), ``two_rotors``, ``chain50a``, ``chain50b``.
        **overrides
            Any field, e.g. ``k=5.0`` (N m/rad). Chain fields recompute ``J11``/``J22``
            unless those are overridden too.
        """
        cfg = _plant_config()
        if name not in cfg["variants"]:
            raise ValueError(f"unknown plant variant {name!r}; allowed: {sorted(cfg['variants'])}")
        allowed = [f.name for f in dataclasses.fields(cls) if f.name != "variant_name"]
        unknown = sorted(set(overrides) - set(allowed))
        if unknown:
            raise ValueError(f"unknown plant parameter(s) {unknown}; allowed: {allowed}")
        values = {key: float(entry["value"]) for key, entry in cfg["parameters"].items()}
        values.update(cfg["variants"][name].get("overrides") or {})
        values.update({k: v for k, v in overrides.items() if k not in ("J11", "J22")})
        j11, j22 = reflected_inertias(**{k: values[k] for k in _CHAIN_FIELDS})
        values["J11"] = overrides.get("J11", j11)
        values["J22"] = overrides.get("J22", j22)
        return cls(**values, variant_name=name if not overrides else f"{name}+overrides")

    def replace(self, **changes: float) -> PlantParams:
        """Copy with fields changed (validated); ``J11``/``J22`` are not recomputed."""
        return dataclasses.replace(self, **changes, variant_name=f"{self.variant_name}+replace")

    # ---- derived quantities -------------------------------------------------------------
    @property
    def h(self) -> float:
        """Coupling inertia h = m2 l1 a2 (kg m^2)."""
        return self.m2 * self.l1 * self.a2

    @property
    def M11(self) -> float:
        """Link inertia about joint 1, M11 = m2 l1^2 + I1 (kg m^2)."""
        return self.m2 * self.l1**2 + self.I1

    @property
    def d11(self) -> float:
        """d11 = M11 + J11 (kg m^2): motor 1 is rigidly coupled to joint 1."""
        return self.M11 + self.J11

    @property
    def d22(self) -> float:
        """d22 = M22 = m2 a2^2 + I2 (kg m^2)."""
        return self.m2 * self.a2**2 + self.I2

    @property
    def N(self) -> float:
        """Overall reduction ratio 1 / (rho1 rho2) (25 by default)."""
        return 1.0 / (self.rho1 * self.rho2)

    @property
    def torque_per_amp(self) -> float:
        """Link-side torque per ampere of motor current, N Kt (N m/A)."""
        return self.N * self.Kt

    @staticmethod
    def unit(name: str) -> str:
        """Unit of a field."""
        return {f.name: f.metadata.get("unit", "") for f in dataclasses.fields(PlantParams)}[name]

    def describe(self) -> list[tuple[str, float, str, str]]:
        """Rows (name, value, unit, provenance) for every parameter."""
        prov = {k: v.get("provenance", "") for k, v in _plant_config()["parameters"].items()}
        prov["J11"] = prov["J22"] = "reconstructed from the chain (capri-model.md section 4)"
        rows = []
        for f in dataclasses.fields(self):
            if f.name != "variant_name":
                rows.append((f.name, getattr(self, f.name), f.metadata["unit"], prov.get(f.name, "")))
        return rows

    def to_dict(self) -> dict[str, Any]:
        """All fields as a plain dict (for provenance records)."""
        return dataclasses.asdict(self)


def reflected_inertias(
    I_M1: float, I_M2: float, I_R: float, I_P2: float, I_P4: float, I_P6: float,
    I_B9: float, rho1: float, rho2: float,
) -> tuple[float, float]:
    """Actuator inertias reflected to the link side (capri-model.md section 4).

    Returns
    -------
    (J11, J22) : tuple of float
        kg m^2. J11 = (I_M + I_P2)/(rho1 rho2)^2 + (I_P4 + I_R + I_P6)/rho2^2 for chain 1;
        chain 2 uses its own rotor and adds the pulleys B8/B9 (I_B9).
    """
    shaft = (I_P4 + I_R + I_P6) / rho2**2
    j11 = (I_M1 + I_P2) / (rho1 * rho2) ** 2 + shaft
    j22 = (I_M2 + I_P2) / (rho1 * rho2) ** 2 + shaft + I_B9
    return j11, j22


@lru_cache(maxsize=1)
def _plant_config() -> dict[str, Any]:
    return load_config("plant")


def _variants() -> tuple[str, ...]:
    return tuple(_plant_config()["variants"])


VARIANTS = ("chain25", "two_rotors", "chain50a", "chain50b")
