"""The controller registry: one row per controller, from which everything else derives.

A row (:class:`ControllerEntry`) holds the registry name, the id of the compiled law, the law
itself, its gain specification (names in the law's order, units, bounds, paper values), the
controller-specific options of :class:`~capri_gym.controllers.Controller` that apply to it,
its structure for pole placement and whether the paper reports runs of it. The law dispatch
of the compiled core (:mod:`capri_gym.controllers.dispatch`), the command-line choices,
``reproduce``'s and ``rl compare``'s default controllers and stage 1 of ``tune``
(:mod:`tuning.poles`) all read this table.

The seven paper controllers are registered at import; their gain names, declared beside each
law (:func:`capri_gym.controllers.laws.law`), are checked against ``configs/controllers.yaml``
there. :func:`register_controller` adds another one: a new law touches its own file and one
call, nothing else::

    from numba import njit
    from capri_gym.controllers import register_controller
    from capri_gym.controllers.laws import law

    @law("kp1", "kp2", "kd1", "kd2")
    @njit(nogil=True, forceinline=True, error_model="numpy")  # as the paper's laws (capri_gym._jit)
    def my_law(g, o, Pb, y, r):
        ...  # return the NSIG signals (laws.SIG_* layout), nan where undefined

    register_controller("mine", my_law, gains={...})  # the controllers.yaml form
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from capri_gym.controllers import laws, structure
from capri_gym.controllers.spec import GainSpec, spec_from_config
from capri_gym.controllers.structure import PoleStructure

__all__ = [
    "ControllerEntry", "register_controller", "unregister_controller", "controller_names",
    "controller_entry", "entry_of_id", "gain_spec", "reported_controllers", "SPECIFIC_OPTIONS",
    "RESERVED_NAMES",
]

SPECIFIC_OPTIONS = ("kc", "spb_correction", "c4_base", "rigid_joint2")
"""Options of :class:`~capri_gym.controllers.Controller` that apply to some controllers only
(``belief`` and ``gain_scale`` apply to every one)."""

RESERVED_NAMES = ("all",)
"""Names a controller cannot take (``tune --controller all``)."""


@dataclass(frozen=True)
class ControllerEntry:
    """One registered controller.

    Attributes
    ----------
    name
        Registry name (lower case).
    cid
        Id of its compiled law in the simulation core (0, 1, ... in registration order; ids
        are never reused within a process).
    law
        The compiled law ``law(g, o, Pb, y, r) -> signals`` (:mod:`capri_gym.controllers.laws`),
        with its declared ``gain_names``.
    spec
        Its gain specification; ``spec.names`` equals ``law.gain_names``.
    options
        The :data:`SPECIFIC_OPTIONS` that apply to it.
    poles
        Its single-link structure for stage 1 of ``tune``, or ``None`` (``tune`` then starts
        from the given paper gains).
    reported
        The paper reports runs of it (Tables 1-2, figures): the default controllers of
        ``capri reproduce`` and ``capri rl compare``.
    """

    name: str
    cid: int
    law: Callable[..., Any]
    spec: GainSpec
    options: tuple[str, ...] = ()
    poles: PoleStructure | None = None
    reported: bool = False

    @property
    def cacheable(self) -> bool:
        """Whether kernels that inline this law may be cached on disk: only laws whose source
        is part of the cache key (the package's own files, :mod:`capri_gym._numba_cache`)."""
        module = getattr(getattr(self.law, "py_func", self.law), "__module__", "")
        return module.split(".")[0] == "capri_gym"


_TABLE: dict[str, ControllerEntry] = {}
_BY_ID: dict[int, ControllerEntry] = {}
_NEXT_ID = [0]


def _check_law(name: str, law: Any, spec: GainSpec) -> None:
    declared = getattr(law, "gain_names", None)
    if declared is None:
        raise ValueError(f"the law of controller {name!r} declares no gain names; decorate it with "
                         f"@capri_gym.controllers.laws.law(...names of g[0], g[1], ...)")
    if tuple(declared) != spec.names:
        raise ValueError(f"controller {name!r}: its law reads gains {list(declared)} but its gain "
                         f"specification lists {list(spec.names)}; they must agree in name and order")


def register_controller(
    name: str,
    law: Callable[..., Any],
    gains: GainSpec | Mapping[str, Any] | None = None,
    *,
    options: Sequence[str] = (),
    poles: PoleStructure | None = None,
    reported: bool = False,
) -> ControllerEntry:
    """Add a controller to the registry; it is then known everywhere by ``name``.

    ``get_controller``, ``rollout``, the env's ``ControllerPolicy``, ``capri simulate``,
    ``tune`` and ``capri transfer`` accept it (commands see the controllers registered in
    their process).

    Parameters
    ----------
    name
        Registry name: a lower-case identifier not yet registered and not ``all``.
    law
        The compiled law, ``@law(...)``-decorated (:func:`capri_gym.controllers.laws.law`),
        ``@njit(forceinline=True, error_model="numpy")`` (:mod:`capri_gym._jit`; ``inline="always"``
        works too, and compiles slower), returning the ``NSIG`` signals. Kernels inlining a law
        defined outside the package compile without the disk cache.
    gains
        Its gain specification: a :class:`GainSpec`, or a mapping in the form of one
        controller of ``configs/controllers.yaml`` (``table``, ``gains: {name: {unit, torque,
        paper, bounds, log, doc}}``); ``None``: the entry ``name`` of that file.
    options
        The :data:`SPECIFIC_OPTIONS` that apply to it.
    poles
        Its :class:`~capri_gym.controllers.structure.PoleStructure` for stage 1 of ``tune``.
    reported
        Whether the paper reports it (the default set of ``reproduce`` and ``rl compare``).

    Returns
    -------
    ControllerEntry

    Raises
    ------
    ValueError
        A taken or malformed name, gain names that disagree with the law's declaration, an
        unknown option (each message names the value and what is allowed).
    """
    if not (isinstance(name, str) and name.isidentifier() and name == name.lower()):
        raise ValueError(f"controller name must be a lower-case identifier, got {name!r}")
    if name in _TABLE or name in RESERVED_NAMES:
        raise ValueError(f"controller name {name!r} is taken; taken: {', '.join([*_TABLE, *RESERVED_NAMES])}")
    unknown = [o for o in options if o not in SPECIFIC_OPTIONS]
    if unknown:
        raise ValueError(f"unknown option(s) {unknown} of controller {name!r}; "
                         f"allowed: {list(SPECIFIC_OPTIONS)}")
    if poles is not None and not isinstance(poles, PoleStructure):
        raise ValueError(f"poles of controller {name!r} must be a PoleStructure, got {type(poles).__name__}")
    spec = gains if isinstance(gains, GainSpec) else spec_from_config(name, gains)
    if spec.controller != name:
        raise ValueError(f"the gain specification is for controller {spec.controller!r}, not {name!r}")
    _check_law(name, law, spec)
    entry = ControllerEntry(name, _NEXT_ID[0], law, spec, tuple(options), poles, bool(reported))
    _NEXT_ID[0] += 1
    _TABLE[name] = _BY_ID[entry.cid] = entry
    return entry


def unregister_controller(name: str) -> None:
    """Remove a controller added by :func:`register_controller` (its id is not reused).

    Raises
    ------
    ValueError
        ``name`` is not registered, or is one of the seven paper controllers.
    """
    if name in _BUILTIN_NAMES:
        raise ValueError(f"controller {name!r} is one of the paper's and cannot be removed")
    entry = controller_entry(name)
    del _TABLE[name], _BY_ID[entry.cid]


def controller_names() -> tuple[str, ...]:
    """The registered names, in registration order (the paper's seven first)."""
    return tuple(_TABLE)


def reported_controllers() -> tuple[str, ...]:
    """The controllers the paper reports runs of (pd, sli, spb, c1, c3, c4; not c2)."""
    return tuple(n for n, e in _TABLE.items() if e.reported)


def controller_entry(name: str) -> ControllerEntry:
    """The row of a registered controller.

    Raises
    ------
    ValueError
        Unknown name (the message lists the registered ones).
    """
    if name not in _TABLE:
        raise ValueError(f"unknown controller {name!r}; allowed: {', '.join(_TABLE)}")
    return _TABLE[name]


def entry_of_id(cid: int) -> ControllerEntry:
    """The row of a compiled-law id."""
    if cid not in _BY_ID:
        raise ValueError(f"no controller has law id {cid!r}; registered ids: {sorted(_BY_ID)}")
    return _BY_ID[cid]


def gain_spec(controller: str) -> GainSpec:
    """The :class:`GainSpec` of a registered controller (``pd`` ... ``c4``, or a registered one)."""
    if controller not in _TABLE:
        raise ValueError(f"no gain specification for {controller!r}; allowed: {list(_TABLE)}")
    return _TABLE[controller].spec


# ---- the seven paper controllers (capri-model.md section 8), ids 0-6 ------------------------------
_BUILTIN: tuple[tuple[str, Callable[..., Any], tuple[str, ...], PoleStructure, bool], ...] = (
    ("pd", laws.pd_law, (), structure.PD, True),
    ("sli", laws.sli_law, ("rigid_joint2",), structure.SLI, True),
    ("spb", laws.spb_law, ("spb_correction", "rigid_joint2"), structure.SPB, True),
    ("c1", laws.c1_law, (), structure.C1, True),
    ("c2", laws.c2_law, ("kc",), structure.C2, False),
    ("c3", laws.c3_law, (), structure.C3, True),
    ("c4", laws.c4_law, ("c4_base",), structure.C4, True),
)
_BUILTIN_NAMES = tuple(row[0] for row in _BUILTIN)
for _name, _law, _options, _poles, _reported in _BUILTIN:
    register_controller(_name, _law, options=_options, poles=_poles, reported=_reported)
