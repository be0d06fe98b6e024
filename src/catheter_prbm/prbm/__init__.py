"""Pseudo-Rigid-Body Models: chain description, joint models, URDF, Pinocchio and CasADi views,
statics."""

from .chain import (
    LENGTH_SUM_TOLERANCE,
    PrbmChain,
    PrbmParameters,
    ReferencePoint,
    load_params,
    params_from_dict,
    params_to_dict,
    write_text_atomic,
)
from .joints import Gimbal, JointModel, Planar, RotationVector
from .model import PrbmModel, PrbmSolution
from .statics import LOAD_WIDTH, BatchResult, CaseSolution, PrbmStatics, Stability, statics_for
from .urdf import chain_from_urdf, parse_urdf, read_urdf, urdf_from_chain

__all__ = [
    "LENGTH_SUM_TOLERANCE",
    "LOAD_WIDTH",
    "BatchResult",
    "CaseSolution",
    "Gimbal",
    "JointModel",
    "Planar",
    "PrbmChain",
    "PrbmModel",
    "PrbmParameters",
    "PrbmSolution",
    "PrbmStatics",
    "ReferencePoint",
    "RotationVector",
    "Stability",
    "chain_from_urdf",
    "load_params",
    "params_from_dict",
    "params_to_dict",
    "parse_urdf",
    "read_urdf",
    "statics_for",
    "urdf_from_chain",
    "write_text_atomic",
]
