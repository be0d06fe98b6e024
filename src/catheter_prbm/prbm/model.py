"""The PRBM of a configured catheter: the object control code and the CLI use."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from functools import cached_property
from pathlib import Path

import numpy as np

from ..config import CatheterConfig
from ..errors import ConfigError, ConvergenceError
from ..loads import AnyLoad, gravity_loads, tube_weight
from ._driver import pose_slices
from .chain import PrbmChain, PrbmParameters, load_params
from .joints import JointModel, Planar, resolve_joint
from .statics import (
    DISTRIBUTED_WIDTH,
    LOAD_WIDTH,
    BatchResult,
    PrbmStatics,
    Stability,
    fill_loads,
    loads_array,
    output_diagnostics,
    output_stability,
    statics_for,
)


class PrbmSolution:
    """A stable PRBM equilibrium (read-only).

    Attributes
    ----------
    chain : PrbmChain
        The chain solved.
    angles : ndarray, shape (n_dofs,)
        Joint angles in the chain's revolute order [rad].
    positions : ndarray, shape (n_points, 3)
        Reference point positions in the base frame [m].
    rotations : ndarray, shape (n_points, 3, 3)
        Reference frame rotations, world <- point.
    stability : Stability
        Tangent-stiffness test at the solution.
    residual : float
        |rho|_inf, the normalised equilibrium residual [unitless].
    diagnostics : dict
        How it was reached (``method``: newton or continuation, steps, ...).

    A solution made by :meth:`PrbmModel.solve` from the compiled driver keeps the driver's
    output array and builds each attribute from it when first read (views of it, or small
    objects), so a caller who reads the angles alone does not pay for the poses' views, the
    stability and the diagnostics. Each is built whole before it is stored, so a
    solution read from several threads at once gives every thread the same values.
    """

    __slots__ = (
        "_angles",
        "_chain",
        "_diagnostics",
        "_output",
        "_positions",
        "_residual",
        "_rotations",
        "_sizes",
        "_stability",
    )

    def __init__(
        self,
        chain: PrbmChain,
        angles: np.ndarray,
        positions: np.ndarray,
        rotations: np.ndarray,
        stability: Stability,
        residual: float,
        diagnostics: dict[str, object] | None = None,
    ) -> None:
        self._chain = chain
        self._angles: np.ndarray | None = angles
        self._positions: np.ndarray | None = positions
        self._rotations: np.ndarray | None = rotations
        self._stability: Stability | None = stability
        self._residual: float | None = residual
        self._diagnostics: dict[str, object] | None = {} if diagnostics is None else diagnostics
        self._output: np.ndarray | None = None
        self._sizes = (0, 0)

    @classmethod
    def _from_output(
        cls, chain: PrbmChain, output: np.ndarray, n_dofs: int, n_points: int
    ) -> PrbmSolution:
        """A solution read from the C driver's ``output`` of one converged case (layout in
        :mod:`._driver`) as its attributes are first read."""
        self = cls.__new__(cls)
        self._chain = chain
        self._output = output
        self._sizes = (n_dofs, n_points)
        self._angles = self._positions = self._rotations = None
        self._stability = self._residual = self._diagnostics = None
        return self

    @property
    def chain(self) -> PrbmChain:
        return self._chain

    @property
    def angles(self) -> np.ndarray:
        angles = self._angles
        if angles is None:
            assert self._output is not None
            angles = self._angles = self._output[pose_slices(*self._sizes)[0]]
        return angles

    @property
    def positions(self) -> np.ndarray:
        positions = self._positions
        if positions is None:
            assert self._output is not None
            n = self._sizes[1]
            positions = self._output[pose_slices(*self._sizes)[1]].reshape(n, 3)
            self._positions = positions
        return positions

    @property
    def rotations(self) -> np.ndarray:
        rotations = self._rotations
        if rotations is None:
            assert self._output is not None
            n = self._sizes[1]
            block = self._output[pose_slices(*self._sizes)[2]].reshape(n, 3, 3)
            rotations = self._rotations = block.transpose(0, 2, 1)  # column-major blocks
        return rotations

    @property
    def stability(self) -> Stability:
        stability = self._stability
        if stability is None:
            stability = self._stability = output_stability(self._checked())
        return stability

    @property
    def residual(self) -> float:
        residual = self._residual
        if residual is None:
            residual = self._residual = float(self._checked()[1])
        return residual

    @property
    def diagnostics(self) -> dict[str, object]:
        diagnostics = self._diagnostics
        if diagnostics is None:
            diagnostics = self._diagnostics = output_diagnostics(self._checked())
        return diagnostics

    def _checked(self) -> np.ndarray:
        assert self._output is not None
        return self._output

    def __repr__(self) -> str:
        return (
            f"PrbmSolution(angles={self.angles!r}, residual={self.residual!r}, "
            f"stability={self.stability!r}, diagnostics={self.diagnostics!r})"
        )

    def _index(self, at: str | float) -> int:
        if isinstance(at, str):
            return self.chain.points.index(self.chain.point(at))
        return self.chain.point_index(float(at))

    def position(self, at: str | float) -> np.ndarray:
        """Position [m], shape (3,), of a reference point (name or arc length [m])."""
        return self.positions[self._index(at)].copy()

    def rotation(self, at: str | float) -> np.ndarray:
        """Rotation world <- point, shape (3, 3), of a reference point."""
        return self.rotations[self._index(at)].copy()

    def tangent(self, at: str | float) -> np.ndarray:
        """Unit tangent (the frame's z axis) [unitless], shape (3,)."""
        return self.rotation(at)[:, 2]


class PrbmModel:
    """A catheter's PRBM: chain, URDF, Pinocchio view and compiled statics.

    Parameters
    ----------
    config : CatheterConfig
        The catheter.
    parameters : PrbmParameters or "table-iii", optional
        Default: the default catheter's identified PRBM (with its topology), the one default
        everywhere; ``"table-iii"`` the paper's Table III.
    spatial, torsion : bool, optional
        Deprecated (use ``joint``).
    topology : mapping of str to int, optional
        Joints preceding each named point; default from the parameters.
    extra_points : iterable of float
        More arc lengths [m] to carry frames (for loads or reports away from coils and tip).
    joint_type : {"rotation-vector", "gimbal"}, optional
        Deprecated (use ``joint``).
    joint : JointModel, optional
        The joints' kinematics (:mod:`~catheter_prbm.prbm.joints`): ``Planar()`` (default:
        bending in the xz-plane), ``RotationVector(torsion=...)`` (axisymmetric, the spatial
        model to use) or ``Gimbal(torsion=...)`` (revolutes x, y (, z)).

    Thread safety: a model may be shared between threads; it holds no per-call state (the
    compiled statics give each thread its own buffers, Pinocchio its own data).
    """

    def __init__(
        self,
        config: CatheterConfig,
        parameters: PrbmParameters | str | None = None,
        spatial: bool | None = None,
        torsion: bool | None = None,
        topology: Mapping[str, int] | None = None,
        extra_points: Iterable[float] = (),
        joint_type: str | None = None,
        *,
        joint: JointModel | None = None,
    ) -> None:
        self.config = config
        joint = resolve_joint("PrbmModel", joint, Planar(), spatial, torsion, joint_type)
        self.chain = PrbmChain.from_config(
            config, parameters, topology=topology, extra_points=extra_points, joint=joint
        )

    @classmethod
    def from_params(
        cls,
        path: str | Path,
        config: CatheterConfig,
        spatial: bool | None = None,
        torsion: bool | None = None,
        extra_points: Iterable[float] = (),
        joint_type: str | None = None,
        *,
        joint: JointModel | None = None,
    ) -> PrbmModel:
        """The model of a ``params.json`` file (see :func:`~catheter_prbm.prbm.load_params`);
        the other arguments as the class's."""
        joint = resolve_joint(
            "PrbmModel.from_params", joint, Planar(), spatial, torsion, joint_type
        )
        parameters, topology = load_params(path)
        return cls(
            config, parameters, topology=topology or None, extra_points=extra_points, joint=joint
        )

    @property
    def parameters(self) -> PrbmParameters:
        """The chain's normalised parameters."""
        return self.chain.parameters

    @cached_property
    def _parameter_vector(self) -> np.ndarray:
        """``[r, k]`` (read-only: shared by every call)."""
        vector = self.parameters.to_vector()
        vector.setflags(write=False)
        return vector

    @cached_property
    def statics(self) -> PrbmStatics:
        """Compiled equilibrium functions of this chain's structure (shared between models)."""
        return statics_for(self.chain)

    @cached_property
    def pinocchio(self):  # type: ignore[no-untyped-def]  # pinocchio is untyped
        """:class:`~catheter_prbm.prbm.pinocchio_view.PinocchioChain` built from the URDF."""
        from .pinocchio_view import PinocchioChain

        return PinocchioChain(self.chain)

    def urdf(self) -> str:
        """The URDF text of the chain."""
        from .urdf import urdf_from_chain

        return urdf_from_chain(self.chain)

    def loads_array(self, loads: Sequence[AnyLoad], gravity: bool | None = None) -> np.ndarray:
        """Load columns (n_points, LOAD_WIDTH) of point loads and dipoles (plus coil weights if
        ``gravity``)."""
        if gravity or (gravity is None and self.config.gravity.enabled):
            loads = [*loads, *gravity_loads(self.config, force_enabled=True)]
        return loads_array(self.chain, loads)

    def distributed(self, gravity: bool | None = None) -> np.ndarray | None:
        """The tube's weight per unit length, world frame [N/m] (3,), if ``gravity`` (default
        from the config) and ``gravity.tube`` are on; else None (no distributed load)."""
        if gravity or (gravity is None and self.config.gravity.enabled):
            if self.config.gravity.tube:
                return tube_weight(self.config, force_enabled=True)
        return None

    def solve(
        self,
        loads: Sequence[AnyLoad] = (),
        gravity: bool | None = None,
        warm_start: np.ndarray | None = None,
    ) -> PrbmSolution:
        """The stable equilibrium under point loads.

        Parameters
        ----------
        loads : sequence of PointLoad
            At reference points of the chain (coils, tip, or ``extra_points``).
        gravity : bool, optional
            Add the coil weights and (with ``gravity.tube``) each link's weight at its
            midpoint; default from the config.
        warm_start : ndarray, shape (n_dofs,), optional
            Initial joint angles [rad]; default the unloaded state. If Newton from there fails
            or finds an unstable equilibrium, load continuation from the unloaded state is used.

        Raises
        ------
        ConvergenceError
            No stable equilibrium reached.
        """
        statics = self.statics
        heavy = gravity or (gravity is None and self.config.gravity.enabled)
        if heavy:
            loads = [*loads, *gravity_loads(self.config, force_enabled=True)]
        combined = np.zeros(statics.n_loads)  # point columns, then the distributed force
        points = combined[: statics.n_point_loads].reshape(statics.n_points, LOAD_WIDTH)
        layout = fill_loads(self.chain, loads, points)
        if heavy and self.config.gravity.tube:
            combined[statics.n_point_loads :] = tube_weight(self.config, force_enabled=True)
        if warm_start is None:  # the compiled driver's output, unpacked when read
            output = statics._solve_output(combined, self._parameter_vector, layout)
            if output is not None:
                return PrbmSolution._from_output(
                    self.chain, output, statics.n_dofs, statics.n_points
                )
        angles, residual, stability, diagnostics, positions, rotations = statics.solve(
            combined, self._parameter_vector, warm_start, layout
        )
        return PrbmSolution(
            self.chain, angles, positions, rotations, stability, residual, diagnostics
        )

    def solve_batch(
        self,
        cases: Sequence[Sequence[AnyLoad]],
        gravity: bool | None = None,
        on_failure: str = "raise",
    ) -> BatchResult:
        """Equilibria of many load cases at once (compiled, mapped).

        Parameters
        ----------
        cases : sequence of sequences of PointLoad
            The load cases.
        gravity : bool, optional
            Add the weights (as :meth:`solve`) to every case; default from the config.
        on_failure : {"raise", "mask"}
            ``"raise"``: :class:`ConvergenceError` naming the failed cases. ``"mask"``: return
            with ``converged`` False (and NaN angles) for them.
        """
        if on_failure not in ("raise", "mask"):
            raise ConfigError(f"on_failure = {on_failure!r}: expected 'raise' or 'mask'")
        arrays = np.array([self.loads_array(case, gravity) for case in cases]).reshape(
            len(cases), -1
        )
        result = self.statics.solve_batch(
            arrays, self.parameters.to_vector(), distributed=self.distributed(gravity)
        )
        if on_failure == "raise" and len(result.failed):
            raise ConvergenceError(
                f"PRBM statics: {len(result.failed)} of {len(cases)} load cases without a stable "
                "equilibrium",
                {"failed_cases": result.failed.tolist()[:20]},
            )
        return result

    def derivatives(
        self, solution: PrbmSolution, loads: Sequence[AnyLoad] = (), gravity: bool | None = None
    ) -> dict[str, np.ndarray]:
        """Derivatives of the joint angles at ``solution`` (implicit differentiation).

        Returns
        -------
        dict
            ``"link_lengths"`` (n_dofs, n + 1) [rad], ``"stiffness"`` (n_dofs, n) [rad],
            ``"loads"`` (n_dofs, n_points, LOAD_WIDTH) [rad per unit of each column] and
            ``"distributed"`` (n_dofs, 3) [rad m/N], for the loads of the solve.
        """
        array = self.loads_array(loads, gravity)
        jac = self.statics.derivatives(
            solution.angles, self.parameters.to_vector(), array, self.distributed(gravity)
        )
        n = self.chain.n_joints
        if not np.isfinite(jac).all():
            raise ConvergenceError("derivatives: singular tangent stiffness at the solution")
        return {
            "link_lengths": jac[:, : n + 1],
            "stiffness": jac[:, n + 1 : 2 * n + 1],
            "loads": jac[:, 2 * n + 1 : -DISTRIBUTED_WIDTH].reshape(
                self.chain.n_dofs, len(self.chain.points), -1
            ),
            "distributed": jac[:, -DISTRIBUTED_WIDTH:],
        }
