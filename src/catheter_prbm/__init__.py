"""catheter-prbm: Pseudo-Rigid-Body Models of MRI-actuated catheters.

Public API: the configuration (:func:`load_config`, :func:`default_config`), loads
(:class:`PointLoad`, :class:`LoadRange`, :class:`LoadGrid`, :func:`table_ii`, :func:`table_iv`) and
the continuum rod reference (:class:`RodModel`).
"""

from .config import (
    CatheterConfig,
    CoilSpec,
    GravitySpec,
    RodSolverSpec,
    TubeSpec,
    default_config,
    load_config,
)
from .errors import CatheterPrbmError, ConfigError, ConvergenceError
from .loads import LoadGrid, LoadRange, PointLoad, gravity_loads, table_ii, table_iv
from .rod import RodModel, RodSolution, Stability

__version__ = "0.1.0"

__all__ = [
    "CatheterConfig",
    "CatheterPrbmError",
    "CoilSpec",
    "ConfigError",
    "ConvergenceError",
    "GravitySpec",
    "LoadGrid",
    "LoadRange",
    "PointLoad",
    "RodModel",
    "RodSolution",
    "RodSolverSpec",
    "Stability",
    "TubeSpec",
    "__version__",
    "default_config",
    "gravity_loads",
    "load_config",
    "table_ii",
    "table_iv",
]
