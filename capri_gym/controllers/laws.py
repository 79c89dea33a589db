"""Compiled control laws of the seven paper controllers (capri-model.md section 8).

``_law(cid, g, o, Pb, y, r)`` is the one entry point the simulation core calls: ``cid`` picks
the controller, ``g`` its gain vector in link-side SI (table gains already converted by
``gain_scale``), ``o`` the option array (layout ``O_*``), ``Pb`` the controller's *belief*
plant array (:func:`capri_gym.model.plant_array`), ``y`` the measured 6-vector and ``r`` the
(2, 5) reference block [p11d, p12d] x orders 0..4 at the current sample. It returns
(tau1, tau2, V): link-side torques (N m) and the controller's Lyapunov function (nan where
none is defined).
"""

from __future__ import annotations

import math

from numba import njit

# Controller ids in the compiled core.
CID_EXTERNAL = -1
CID_PD, CID_SLI, CID_SPB, CID_C1, CID_C2, CID_C3, CID_C4 = 0, 1, 2, 3, 4, 5, 6

# Option array layout.
O_KC = 0          # C2: stiffness factor kc (N m/rad in controller units)
O_SPB_POS = 1     # SPB: 1 -> correction kp (p12 - p22) (as printed), 0 -> kp (p12' - p22')
O_C4_BASE_P12 = 2  # C4: 1 -> base of p22d = p12 (diverges), 0 -> p12d (default)
O_RIGID_J22 = 3   # SLI/SPB: 1 -> rigid joint-2 inertia d22 + J22 (default), 0 -> d22
O_GAIN_SCALE = 4  # the gain_scale in force (C2's V is in controller units)
NO = 8


@njit(cache=True, nogil=True, inline="always")
def _pd(g, y, r):
    """PD on the motor variables (8.1): g = [kp1, kp2, kd1, kd2]."""
    tau1 = -g[0] * (y[0] - r[0, 0]) - g[2] * (y[3] - r[0, 1])
    tau2 = -g[1] * (y[2] - r[1, 0]) - g[3] * (y[5] - r[1, 1])
    return tau1, tau2, math.nan


@njit(cache=True, nogil=True)
def _law(cid, g, o, Pb, y, r):
    """Dispatch to the law of controller ``cid`` (see module docstring)."""
    if cid == CID_PD:
        return _pd(g, y, r)
    return math.nan, math.nan, math.nan
