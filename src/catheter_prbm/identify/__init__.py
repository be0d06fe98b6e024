"""PRBM identification: Algorithm 1 of the seed paper with PSO and IPOPT, and its validation."""

from .algorithm import Identification, StageResult, identify
from .objective import ReferenceData, objective_2a, pose_errors, rod_reference
from .plan import Stage, stages_for, topology_for, training_ranges, validation_ranges

__all__ = [
    "Identification",
    "ReferenceData",
    "Stage",
    "StageResult",
    "identify",
    "objective_2a",
    "pose_errors",
    "rod_reference",
    "stages_for",
    "topology_for",
    "training_ranges",
    "validation_ranges",
]
