"""fieldscout: autonomous UAV weed mapping with MRF knowledge, expected-gain sampling and replanning."""

from . import mrf
from .errors import FieldscoutError, InputError
from .grid import FieldGrid
from .mission import run_mission
from .quality import ces, eps_per_plot, expected_gain, mpm_map, utility

__all__ = [
    "FieldGrid",
    "FieldscoutError",
    "InputError",
    "ces",
    "eps_per_plot",
    "expected_gain",
    "mpm_map",
    "mrf",
    "run_mission",
    "utility",
]

__version__ = "0.1.0"
