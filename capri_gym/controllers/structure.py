"""Each law restricted to the single-link loops: the structure that pole placement uses.

The paper (Section 4, Remark 3) designed every controller with link 1 fixed to the base
(p11 = 0), so that link 2 turns about joint 2 on the elastic cable, and placed the poles of
that linear 4th-order loop. Restricted to it, a law's closed loop is a product of factors
whose coefficients are expressions in the law's gains (link-side SI) and the plant's
:class:`SingleLink` numbers. A :class:`PoleStructure` gives, per loop, the gains it involves,
those factors, a readable formula and the bilinear product (if any) that the convex
formulation of :mod:`tuning.poles` linearises. The factor functions are plain arithmetic, so
that they take floats as well as cvxpy variables.

Single-link plant (q = p12, theta = p22, reference 0)::

    d22 q'' + k (q - theta) = 0,    J22 theta'' - k (q - theta) = tau2

and the rigid joint-1 loop ``d11 p11'' = tau1``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from capri_gym.model.params import PlantParams

__all__ = ["SingleLink", "Factors", "Loop", "PoleStructure", "LOOPS", "PD", "SLI", "SPB", "C1", "C2",
           "C3", "C4"]

LOOPS = ("joint1", "joint2")
"""The two single-link loops, in the order of :attr:`PoleStructure.loops`."""

Factors = list[tuple[float, list[Any]]]
"""Closed-loop polynomial as factors ``(leading constant, [c0, c1, ...] ascending)``."""


@dataclass(frozen=True)
class SingleLink:
    """The linearised single-link plant (link 1 fixed), link-side SI.

    Attributes: ``d11`` rigid joint-1 inertia, ``d22`` link-2 inertia about joint 2,
    ``J22`` motor-2 chain inertia (kg m^2), ``k`` cable stiffness (N m/rad), ``kc``
    controller 2's stiffness factor k / gain_scale (capri-model.md section 5).
    """

    d11: float
    d22: float
    J22: float
    k: float
    kc: float

    @property
    def Jr(self) -> float:
        """Rigid joint-2 inertia d22 + J22 of SLI and SPB (kg m^2)."""
        return self.d22 + self.J22

    @classmethod
    def from_plant(cls, plant: PlantParams, gain_scale: float) -> SingleLink:
        """The single-link numbers of ``plant`` (kc = k / gain_scale)."""
        return cls(plant.d11, plant.d22, plant.J22, plant.k, plant.k / gain_scale)


@dataclass(frozen=True)
class Loop:
    """One loop of a law: its gains, closed-loop factors and formula.

    Attributes
    ----------
    gains
        The law's gains that appear in this loop.
    factors
        ``factors(g, w, plant) -> Factors``: ``g`` maps gain names to link-side SI values
        (floats, cvxpy variables or parameters), ``w`` stands for the product ``product``
        where the law has one, ``plant`` is a :class:`SingleLink`.
    formula
        The closed-loop polynomial as text (link-side SI gains).
    product
        The bilinear pair (scan variable first), or ``None`` for an affine loop.
    """

    gains: tuple[str, ...]
    factors: Callable[[Mapping[str, Any], Any, SingleLink], Factors]
    formula: str
    product: tuple[str, str] | None = None


@dataclass(frozen=True)
class PoleStructure:
    """The single-link loops of a law (``joint1``, ``joint2``) for stage 1 of ``tune``.

    Attributes
    ----------
    joint1, joint2
        The two loops.
    unsupported
        Why no convex formulation exists (the paper's gains are then kept and their poles
        reported); empty when stage 1 places the poles.
    """

    joint1: Loop
    joint2: Loop
    unsupported: str = ""

    @property
    def loops(self) -> tuple[Loop, Loop]:
        """(joint1, joint2), in the order of :data:`LOOPS`."""
        return self.joint1, self.joint2


# ---- factors: each takes (gains, w, plant) -------------------------------------------------------
def _pd1(g: Mapping[str, Any], w: Any, p: SingleLink) -> Factors:
    return [(p.d11, [g["kp1"], g["kd1"]])]


def _sl1(g: Mapping[str, Any], w: Any, p: SingleLink) -> Factors:
    return [(p.d11, [g["kd11"]]), (1.0, [g["lam1"]])]


def _pd2(g: Mapping[str, Any], w: Any, p: SingleLink) -> Factors:
    kp2, kd2 = g["kp2"], g["kd2"]
    return [(p.d22 * p.J22, [p.k * kp2, p.k * kd2, p.k * p.Jr + p.d22 * kp2, p.d22 * kd2])]


def _sli2(g: Mapping[str, Any], w: Any, p: SingleLink) -> Factors:
    u = p.Jr * g["lam2"] + g["kd22"]
    return [(p.d22 * p.J22, [p.k * w, p.k * u, p.k * p.Jr + p.d22 * w, p.d22 * u])]


def _spb2(g: Mapping[str, Any], w: Any, p: SingleLink) -> Factors:
    u = p.Jr * g["lam2"] + g["kd22"]
    return [(p.d22 * p.J22, [p.k * w, p.k * u, p.k * p.Jr, p.d22 * g["kp"]])]


def _c1_2(g: Mapping[str, Any], w: Any, p: SingleLink) -> Factors:
    return [(p.J22, [g["k1"], g["k2"]]), (p.d22, [g["kd22"]]), (1.0, [g["lam2"]])]


def _backstepping2(g: Mapping[str, Any], p: SingleLink, kc: float) -> Factors:
    a, lb2, lb3, beta = g["kd22"] / p.d22, g["lb2"], g["lb3"], kc * p.k / p.d22
    cubic = [a * lb2 * lb3 + a + beta * lb3, a * lb2 + a * lb3 + lb2 * lb3 + 1.0 + beta, a + lb2 + lb3]
    return [(1.0, cubic), (1.0, [g["lam2"]])]


def _c2_2(g: Mapping[str, Any], w: Any, p: SingleLink) -> Factors:
    return _backstepping2(g, p, p.kc)


def _c3_2(g: Mapping[str, Any], w: Any, p: SingleLink) -> Factors:
    return _backstepping2(g, p, 1.0)


def _c4_2(g: Mapping[str, Any], w: Any, p: SingleLink) -> Factors:
    lam2, kd22, kd33 = g["lam2"], g["kd22"], g["kd33"]
    cubic = [lam2 * kd22 * kd33 + p.k * (kd22 + kd33),
             lam2 * (p.d22 * kd33 + p.J22 * kd22) + kd22 * kd33 + p.k * p.Jr,
             p.d22 * p.J22 * lam2 + p.d22 * kd33 + p.J22 * kd22]
    return [(p.d22 * p.J22, cubic), (1.0, [lam2])]


# ---- the seven paper controllers ----------------------------------------------------------------
_JOINT1_PD = Loop(("kp1", "kd1"), _pd1, "d11 s^2 + kd1 s + kp1")
_JOINT1_SL = Loop(("lam1", "kd11"), _sl1, "(d11 s + kd11)(s + lam1)")

PD = PoleStructure(_JOINT1_PD, Loop(("kp2", "kd2"), _pd2, "(d22 s^2 + k)(J22 s^2 + kd2 s + kp2) + k J22 s^2"))
SLI = PoleStructure(_JOINT1_SL, Loop(("lam2", "kd22"), _sli2,
                                     "(d22 s^2 + k)(J22 s^2 + u s + w) + k J22 s^2, u = Jr lam2 + kd22, "
                                     "w = lam2 kd22", ("lam2", "kd22")))
SPB = PoleStructure(_JOINT1_SL, Loop(("lam2", "kp", "kd22"), _spb2,
                                     "d22 J22 s^4 + d22 kp s^3 + k Jr s^2 + k u s + k w", ("lam2", "kd22")))
C1 = PoleStructure(_JOINT1_SL, Loop(("lam2", "k1", "k2", "kd22"), _c1_2,
                                    "(J22 s^2 + k2 s + k1)(d22 s + kd22)(s + lam2)"))
C2 = PoleStructure(
    _JOINT1_SL,
    Loop(("lam2", "lb2", "lb3", "kd22"), _c2_2,
         "(s + lam2)[(s + a)(s + lb2)(s + lb3) + (1 + kc b) s + a + kc b lb3]"),
    "joint-2 cubic (s + a)(s + lb2)(s + lb3) + (1 + kc b) s + a + kc b lb3 (a = kd22/d22) has the "
    "trilinear term a lb2 lb3 and the asymmetric kc b lb3: no reparametrisation with a convex "
    "feasible set makes it affine; paper gains (Table 7, as for C3) returned")
C3 = PoleStructure(
    _JOINT1_SL,
    Loop(("lam2", "lb2", "lb3", "kd22"), _c3_2,
         "(s + lam2)[(s + a)(s + lb2)(s + lb3) + (1 + b) s + a + b lb3]"),
    "joint-2 cubic (s + a)(s + lb2)(s + lb3) + (1 + b) s + a + b lb3 (a = kd22/d22) has the "
    "trilinear term a lb2 lb3 and the asymmetric b lb3: no reparametrisation with a convex "
    "feasible set makes it affine; paper gains (Table 7) returned")
C4 = PoleStructure(
    _JOINT1_SL,
    Loop(("lam2", "kd22", "kd33"), _c4_2,
         "(s + lam2)[(s + lam2)(d22 s + kd22)(J22 s + kd33) + k (Jr s + kd22 + kd33)]"),
    "joint-2 polynomial (s + lam2)[(s + lam2)(d22 s + kd22)(J22 s + kd33) + k (Jr s + kd22 + kd33)] "
    "is trilinear (lam2 kd22 kd33) with lam2 in both factors; not convex after any product "
    "reparametrisation (the paper, Remark 3, could not keep its poles real either); paper gains "
    "(Table 8) returned")
