"""Stage 1 of ``tune`` (issue 7): initial gains by structured pole placement with cvxpy.

The paper (Section 4, Remark 3) first designed every controller with link 1 fixed to the
base (p11 = 0), so that link 2 turns about joint 2 on the elastic cable, and placed the
poles of that linear 4th-order loop "for fast, non-oscillatory response"; it notes that
the poles cannot in general be placed arbitrarily because of the structure of the laws.
This package automates that step and reports by how much the targets are missed. Each law's
single-link structure (the factors below, per loop) is declared with the controller in the
registry (:mod:`capri_gym.controllers.structure`); a registered controller with a structure
gets stage 1 too.

Modules: :mod:`~tuning.poles.polynomials` (closed-loop polynomials and poles of given gains),
:mod:`~tuning.poles.convex` (the convex problems), :mod:`~tuning.poles.placement`
(:func:`initial_gains`), :mod:`~tuning.poles.report` (text report, ``python -m tuning.poles``).

Single-link plant (link-side SI; q = p12, theta = p22, reference 0)::

    d22 q'' + k (q - theta) = 0,    J22 theta'' - k (q - theta) = tau2

and the rigid joint-1 loop ``d11 p11'' = tau1``. For a static state feedback
``tau2 = -(kq q + kt theta + kdq q' + kdt theta')`` the closed loop is::

    d22 J22 s^4 + d22 kdt s^3 + (k (d22 + J22) + d22 kt) s^2 + k (kdq + kdt) s + k (kq + kt)

Each law restricted to joint 2 (gains in link-side SI, Jr = d22 + J22, a = kd22 / d22,
b = k / d22) gives, with the controller's model used for the accelerations and jerks:

=====  =========================================================================  ==========
law    joint-2 closed-loop polynomial                                             structure
=====  =========================================================================  ==========
PD     (d22 s^2 + k)(J22 s^2 + kd2 s + kp2) + k J22 s^2                            affine
SLI    the PD polynomial with kd2 -> u = Jr lam2 + kd22, kp2 -> w = lam2 kd22      bilinear
SPB    d22 J22 s^4 + d22 kp s^3 + k Jr s^2 + k u s + k w                          bilinear
C1     (J22 s^2 + k2 s + k1)(d22 s + kd22)(s + lam2)                               factors
C2/C3  (s + lam2)[(s + a)(s + lb2)(s + lb3) + (1 + B) s + a + B lb3]              trilinear
C4     (s + lam2)[(s + lam2)(d22 s + kd22)(J22 s + kd33) + k (Jr s + kd22 + kd33)] trilinear
=====  =========================================================================  ==========

(B = b for C3, B = kc b for C2 with kc = k / gain_scale.) The joint-1 loop is
``d11 s^2 + kd1 s + kp1`` (PD) or ``(d11 s + kd11)(s + lam1)`` (every other law).

How each structure becomes a convex problem (least squares on the target-normalised
coefficients ``c_j / t_j - 1`` of each monic factor, gain bounds as constraints; the lower
bounds are positive, which is the positivity constraint):

* affine (PD): one convex QP.
* factors (C1, joint 1): every factor's coefficients are affine in its own gains. The target
  poles are distributed over the factors in every distinct way (a factor of degree 1 gets a
  real pole, conjugate pairs stay together), one QP per assignment; the best wins.
* bilinear (SLI, SPB): the coefficients are affine in (gains, w) with the product
  w = lam2 kd22 as a new variable. The McCormick envelope of w over the gain box gives a
  convex relaxation whose optimum is a certified *lower bound* on the residual. Its
  solution need not be consistent (w != lam2 kd22), so the consistent optimum is found by
  a scan over lam2 (log grid, then bounded refinement of the best local minima): for fixed
  lam2 the problem is again an exact convex QP (a DPP cvxpy problem with lam2 a parameter).
  The report gives both numbers, so the gap of the relaxation is visible.
* trilinear (C2, C3, C4): not supported. Their coefficients contain a·lb2·lb3 (C2/C3) or
  lam2·kd22·kd33 (C4, where lam2 also appears in both factors); making them affine needs
  several product variables whose consistency conditions are non-convex, and no single
  scan variable leaves an affine problem. The paper's own gains are returned and their
  poles reported against the same targets.

Exact ties (several gain sets with the same residual, e.g. lam2 <-> kd22 / d22 in C1) are
broken by the smallest log-distance to the paper's trajectory-1 gains.

Targets: real poles ``-speed * r_i`` with ``r_i`` geometric over ``[1/spread, spread]``
(joint 2, four poles) and the same for joint 1 (two poles) at ``joint1_speed_ratio * speed``;
defaults in ``configs/poles.yaml``. Structural facts this exposes:

* PD/SLI joint 2 has no gains with four real poles at all: the monic polynomial is
  s^4 + A s^3 + (w^2 + B) s^2 + wz^2 A s + wz^2 B (wz^2 = k/d22, w^2 = k/d22 + k/J22), and
  Newton's inequalities for a real-rooted quartic then require w^2 >= 5 wz^2, i.e.
  d22/J22 >= 4; the Capri arm has 1.41.
* SPB cannot change its s^2 coefficient k Jr / (d22 J22) = (76 rad/s)^2.
* C1 places any real target exactly within the bounds.
"""

from tuning.poles.placement import LoopPlacement, PolePlacement, initial_gains
from tuning.poles.polynomials import (
    CONTROLLERS,
    LOOPS,
    SingleLink,
    closed_loop_poles,
    closed_loop_polynomials,
)
from tuning.poles.report import format_report, main

__all__ = [
    "CONTROLLERS", "LOOPS", "SingleLink", "LoopPlacement", "PolePlacement",
    "initial_gains", "closed_loop_polynomials", "closed_loop_poles", "format_report", "main",
]
