"""The mission loop (Algorithms 1-2), vehicles and sensors, cost models, the journal."""

from .costs import COST_MODELS, CostModel, energy_cost_model, get_cost_model, paper_cost_model
from .journal import Journal, read_journal
from .loop import TRACE_COLUMNS, MissionResult, default_launch, run_mission
from .vehicle import (
    BudgetExceededError,
    NoisySensor,
    Sensor,
    SimulatedUAV,
    TruthSensor,
    Vehicle,
    check_vehicle,
)

__all__ = [
    "COST_MODELS",
    "TRACE_COLUMNS",
    "BudgetExceededError",
    "CostModel",
    "Journal",
    "MissionResult",
    "NoisySensor",
    "Sensor",
    "SimulatedUAV",
    "TruthSensor",
    "Vehicle",
    "check_vehicle",
    "default_launch",
    "energy_cost_model",
    "get_cost_model",
    "paper_cost_model",
    "read_journal",
    "run_mission",
]
