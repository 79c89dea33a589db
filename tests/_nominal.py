"""``rollout`` and ``rollout_batch`` on the nominal loop: the section 8-12 checks use exact state."""

from capri_gym import rollout as _rollout
from capri_gym import rollout_batch as _rollout_batch


def rollout(*args, **kwargs):
    """:func:`capri_gym.rollout` with ideal sensors unless the test names a profile."""
    kwargs.setdefault("artefacts", "ideal")
    return _rollout(*args, **kwargs)


def rollout_batch(*args, **kwargs):
    """:func:`capri_gym.rollout_batch` with ideal sensors unless the test names a profile."""
    kwargs.setdefault("artefacts", "ideal")
    return _rollout_batch(*args, **kwargs)
