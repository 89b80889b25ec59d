"""fieldscout: autonomous UAV weed mapping with MRF knowledge, expected-gain sampling and replanning.

Rooms, lowest first (each imports only rooms above it in this list): ``grid``, ``costs``,
``mrf``, ``quality``, ``planning``, ``strategies``, ``geo``, ``mission``, ``experiments``; ``cli``
uses them all.
"""

from ._numba_cache import configure_numba_cache

configure_numba_cache()  # before any kernel module imports numba

from . import costs, experiments, fields, geo, mission, mrf, planning, quality, strategies  # noqa: E402
from .costs import CostModel, get_cost_model  # noqa: E402
from .errors import ConvergenceError, ConvergenceWarning, FieldscoutError, InputError  # noqa: E402
from .grid import FieldGrid  # noqa: E402
from .mission import Mission, run_mission  # noqa: E402
from .quality import ces, eps_per_plot, expected_gain, mpm_map, utility  # noqa: E402

__all__ = [
    "ConvergenceError",
    "ConvergenceWarning",
    "CostModel",
    "FieldGrid",
    "FieldscoutError",
    "InputError",
    "Mission",
    "ces",
    "costs",
    "eps_per_plot",
    "expected_gain",
    "experiments",
    "fields",
    "geo",
    "get_cost_model",
    "mission",
    "mpm_map",
    "mrf",
    "planning",
    "quality",
    "run_mission",
    "strategies",
    "utility",
]

__version__ = "0.2.0"
