"""capri-gym: the Capri flexible-joint robot as a benchmark."""

__version__ = "0.1.0"

from capri_gym import _numba_cache  # noqa: E402

_numba_cache.configure()  # before any module with compiled kernels is imported

from capri_gym.controllers import get_controller  # noqa: E402
from capri_gym.env import ControllerPolicy, register_envs  # noqa: E402
from capri_gym.rollout import rollout, rollout_batch  # noqa: E402
from capri_gym.scenario import Scenario  # noqa: E402

register_envs()

__all__ = ["__version__", "get_controller", "rollout", "rollout_batch", "ControllerPolicy", "Scenario"]
