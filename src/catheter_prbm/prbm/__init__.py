"""Pseudo-Rigid-Body Models: chain description, URDF, Pinocchio and CasADi views, statics."""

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
from .model import PrbmModel, PrbmSolution
from .statics import LOAD_WIDTH, BatchResult, PrbmStatics, Stability, statics_for
from .urdf import chain_from_urdf, parse_urdf, read_urdf, urdf_from_chain

__all__ = [
    "LENGTH_SUM_TOLERANCE",
    "LOAD_WIDTH",
    "BatchResult",
    "PrbmChain",
    "PrbmModel",
    "PrbmParameters",
    "PrbmSolution",
    "PrbmStatics",
    "ReferencePoint",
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
