"""catheter-prbm: Pseudo-Rigid-Body Models of MRI-actuated catheters.

Public API: the actuated catheter for control code (:class:`Catheter`), the configuration
(:func:`load_config`, :func:`default_config`), loads (:class:`PointLoad`, :class:`DipoleLoad`,
:class:`LoadRange`, :class:`LoadGrid`, :func:`table_ii`, :func:`table_iv`) and the continuum rod
reference (:class:`RodModel`); PRBMs in :mod:`catheter_prbm.prbm`, identification in
:mod:`catheter_prbm.identify`.
"""

from typing import Any

from ._version import __version__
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
from .loads import (
    DipoleLoad,
    LoadGrid,
    LoadRange,
    PointLoad,
    gravity_loads,
    table_ii,
    table_iv,
    tube_weight,
)
from .rod import RodModel, RodSolution, Stability


def __getattr__(name: str) -> Any:
    """The actuation API is imported on first use (it loads CasADi; the rod does not)."""
    if name in ("ActuatedBatch", "ActuatedState", "Catheter", "Reach"):
        from . import actuation

        return getattr(actuation, name)
    raise AttributeError(f"module 'catheter_prbm' has no attribute {name!r}")


__all__ = [
    "ActuatedBatch",
    "ActuatedState",
    "Catheter",
    "CatheterConfig",
    "CatheterPrbmError",
    "CoilSpec",
    "ConfigError",
    "ConvergenceError",
    "DipoleLoad",
    "GravitySpec",
    "LoadGrid",
    "LoadRange",
    "PointLoad",
    "Reach",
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
    "tube_weight",
]
