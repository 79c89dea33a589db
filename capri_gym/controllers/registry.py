"""Registry of the seven paper controllers: name -> configured :class:`Controller`."""

from __future__ import annotations

from typing import Any

from capri_gym.controllers.base import CONTROLLER_NAMES, OPTIONS, Controller

__all__ = ["get_controller", "controller_names"]


def controller_names() -> tuple[str, ...]:
    """The registry names: pd, sli, spb, c1, c2, c3, c4."""
    return CONTROLLER_NAMES


def get_controller(name: str | Controller, **options: Any) -> Controller:
    """A controller by registry name, configured with ``options``.

    Parameters
    ----------
    name
        ``pd``, ``sli``, ``spb``, ``c1``, ``c2``, ``c3``, ``c4`` (case-insensitive), or a
        :class:`Controller` (returned with ``options`` applied).
    **options
        ``belief`` (PlantParams), ``gain_scale`` (all); ``kc`` (c2); ``spb_correction``
        (spb); ``c4_base`` (c4); ``rigid_joint2`` (sli, spb). See :class:`Controller`.

    Raises
    ------
    ValueError
        Unknown name (the message lists the seven), an option that does not exist or does
        not apply to this controller, or a bad option value.
    """
    if isinstance(name, Controller):
        return name.replace(**options) if options else name
    key = name.strip().lower() if isinstance(name, str) else name
    if key not in CONTROLLER_NAMES:
        raise ValueError(f"unknown controller {name!r}; allowed: {', '.join(CONTROLLER_NAMES)}")
    for option in options:
        if option not in OPTIONS:
            raise ValueError(f"unknown option {option!r} for controller {key}; allowed: "
                             f"{sorted(o for o, users in OPTIONS.items() if key in users)}")
        if key not in OPTIONS[option]:
            raise ValueError(f"option {option} applies to controller(s) {', '.join(OPTIONS[option])}, "
                             f"not {key}")
    return Controller(key, **options)
