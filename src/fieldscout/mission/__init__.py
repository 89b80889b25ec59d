"""The mission: the loop of Algorithms 1-2 (:mod:`.loop`), its configuration and result
(:mod:`.mission`), vehicles and sensors (:mod:`.vehicle`), what the mission knows
(:mod:`.knowledge`), observers (:mod:`.observers`), the journal and its replay."""

from ..costs import COST_MODELS, CostModel, energy_cost_model, get_cost_model, paper_cost_model
from ..errors import BudgetExceededError, LinkLostError
from .conformance import check_sensor, check_strategy, check_vehicle
from .journal import Journal, JournalContents, JournalWriter, read_journal
from .knowledge import MapKnowledge
from .loop import MissionState, fly
from .mission import Mission, MissionResult, default_launch, model_fingerprint, run_mission
from .observers import TRACE_COLUMNS, MissionObserver, ObservationEvent, PlanEvent, TraceRecorder
from .replay import Replay
from .vehicle import (
    CheckedSensor,
    NoisySensor,
    PlanFollower,
    Sensor,
    SimulatedUAV,
    TruthSensor,
    Vehicle,
    VehicleAccounts,
    symmetric_confusion,
)

__all__ = [
    "COST_MODELS",
    "TRACE_COLUMNS",
    "BudgetExceededError",
    "CheckedSensor",
    "CostModel",
    "Journal",
    "JournalContents",
    "JournalWriter",
    "LinkLostError",
    "MapKnowledge",
    "Mission",
    "MissionObserver",
    "MissionResult",
    "MissionState",
    "NoisySensor",
    "ObservationEvent",
    "PlanEvent",
    "PlanFollower",
    "Replay",
    "Sensor",
    "SimulatedUAV",
    "TraceRecorder",
    "TruthSensor",
    "Vehicle",
    "VehicleAccounts",
    "check_sensor",
    "check_strategy",
    "check_vehicle",
    "default_launch",
    "energy_cost_model",
    "fly",
    "get_cost_model",
    "model_fingerprint",
    "paper_cost_model",
    "read_journal",
    "run_mission",
    "symmetric_confusion",
]
