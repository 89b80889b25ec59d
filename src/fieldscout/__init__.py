"""fieldscout: autonomous UAV weed mapping with MRF knowledge, expected-gain sampling and replanning."""

from . import experiments, fields, geo, mrf, planning, strategies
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
    "experiments",
    "fields",
    "geo",
    "mpm_map",
    "mrf",
    "planning",
    "run_mission",
    "strategies",
    "utility",
]

__version__ = "0.1.0"
