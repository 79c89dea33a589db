"""Reference trajectories with analytic derivatives (capri-model.md section 7).

``make_reference(spec, **options)`` returns a :class:`Reference`: ``ref(t)`` has shape
``(2, orders, *np.shape(t))`` ([p11d, p12d] x derivative orders, rad, rad/s, ...), and
``ref.sample(T, Ts)`` the ``(round(T/Ts) + 1, 2, 5)`` float64 array of orders 0..4 at
t_k = k Ts that the simulation core consumes. ``spec`` is 1, 2, 3, a user definition
(file or dict, see :mod:`capri_gym.trajectories.user`) or a Reference-like object.
Seeded families of random feasible references (``sines``, ``steps``) live in
:mod:`capri_gym.trajectories.families` (``make_family("sines").sample(seed, n)``); that module
is not imported here because its feasibility check builds on this package.
"""

from capri_gym.trajectories.base import BUILTIN_ORDERS, SAMPLE_ORDERS, Reference
from capri_gym.trajectories.builtin import Trajectory1, Trajectory2, Trajectory3
from capri_gym.trajectories.reference import (
    BUILTINS,
    builtin_defaults,
    make_reference,
    paper_trajectory,
    validate_reference,
)
from capri_gym.trajectories.user import (
    CallableReference,
    SinesReference,
    SineTerm,
    from_definition,
    wrap_callable,
)

__all__ = [
    "Reference",
    "make_reference",
    "paper_trajectory",
    "builtin_defaults",
    "validate_reference",
    "BUILTINS",
    "Trajectory1",
    "Trajectory2",
    "Trajectory3",
    "SinesReference",
    "SineTerm",
    "CallableReference",
    "from_definition",
    "wrap_callable",
    "SAMPLE_ORDERS",
    "BUILTIN_ORDERS",
]
