"""Magnetic actuation and the control-code API: currents in, deflection out, and back.

Each coil set carries three orthogonal coils (x, y: side coils; z: the axial coil, along the
tube) with ``turns`` N and one-turn ``area`` A; with currents I [A] its magnetic moment in the
coil frame is ``m = sum_axis N A I e_axis`` [A m^2]. In the scanner's uniform field B the coil
feels the torque ``(R m) x B``, with R the coil frame's rotation: the moment turns with the coil
as the tube bends, a configuration-dependent (and conservative) load.

:class:`Catheter` is the one entry point for control code::

    catheter = Catheter.from_params("params.json")        # or Catheter() for the default
    state = catheter.solve(currents={"coil1": [0.1, 0, 0]})
    state.tip_position, state.tip_direction, state.angles
    catheter.actuation_jacobian(state)                    # d(tip pose) / d(currents)
    reach = catheter.currents_for(target_tip_position=[0.01, 0.0, 0.055])

``Catheter(model="rod")`` answers :meth:`Catheter.solve` with the rod reference, for comparison.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from dataclasses import field as dataclass_field
from functools import cached_property
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from ._currents import check_limits, current_vector, real_numbers
from ._signals import check_interrupt
from .config import MAX_MAGNITUDE, CatheterConfig, default_config
from .errors import ConfigError, ConvergenceError
from .loads import AnyLoad, DipoleLoad, PointLoad, coil_dipoles, gravity_loads
from .prbm import PrbmModel, PrbmParameters
from .prbm._compile import CASADI_LOCK
from .prbm.casadi_view import ChainKinematics
from .prbm.chain import default_parameters, parameters_for
from .prbm.joints import JointModel, RotationVector, resolve_joint
from .prbm.statics import DIPOLE_BODY, FIELD, LOAD_WIDTH, residual_expression

__all__ = ["ActuatedState", "Catheter", "Reach", "default_parameters", "world_wrenches"]

MODELS = ("prbm", "rod")
# The actuated catheter's joints unless told otherwise: axisymmetric, twisting under coil torques.
DEFAULT_JOINT = RotationVector(torsion=True)
# currents_for: a target counts as reached when the forward solve of the returned currents puts
# the tip within this of it [m] (IPOPT's own tolerance is far tighter; the forward solve is the
# honest check, since it re-derives the equilibrium from the currents alone).
REACH_TOLERANCE = 1e-8
# ... and its tangent within this of a target direction [rad].
DIRECTION_TOLERANCE = 1e-6
# Gauss-Newton iterations of currents_for before it hands over to IPOPT: from the previous
# Reach of a target ~0.1 mm away (previous=), 2 to 4 reach REACH_TOLERANCE; from zero currents,
# 4 to 6 for the reachable targets of benchmarks/actuation_speed.py.
TRACKING_ITERATIONS = 6
GAUSS_NEWTON_ITERATIONS = 20

Currents = Mapping[str, Sequence[float] | np.ndarray] | np.ndarray


def _real_vector(name: str, value: object, unit: str) -> np.ndarray:
    """``value`` as 3 finite real numbers, or a :class:`ConfigError` naming ``name``."""
    vector = real_numbers(value)
    if vector is None or vector.size != 3 or not np.isfinite(vector).all():
        raise ConfigError(f"{name} = {value!r}: expected 3 finite real numbers [{unit}]")
    return vector.reshape(3)


def world_wrenches(solution: Any, applied: Sequence[AnyLoad]) -> list[dict[str, Any]]:
    """Every applied load as its world wrench at an equilibrium: ``{"s", "name", "force",
    "moment"}`` [m, -, N, N m]; body-fixed loads and coil torques use the solved frame.

    Parameters
    ----------
    solution : PrbmSolution or RodSolution
        Anything with ``rotation(s)`` at the loads' arc lengths.
    applied : sequence of PointLoad and DipoleLoad
    """
    entries: list[dict[str, Any]] = []
    for load in applied:
        rotation = np.asarray(solution.rotation(load.s))
        if isinstance(load, DipoleLoad):
            force = np.zeros(3)
            moment = load.world_moment(rotation)
        elif load.frame == "body":
            force = rotation @ np.asarray(load.force)
            moment = rotation @ np.asarray(load.moment)
        else:
            force, moment = np.asarray(load.force), np.asarray(load.moment)
        entries.append(
            {"s": load.s, "name": load.name, "force": force.tolist(), "moment": moment.tolist()}
        )
    return entries


@dataclass(eq=False)
class ActuatedState:
    """An equilibrium under coil currents (and any other loads).

    Attributes
    ----------
    model : {"prbm", "rod"}
    currents : dict of str to ndarray (3,)
        Currents of the x, y, z coils of each coil set [A] (all coil sets, zero if not given;
        :attr:`current_vector`: as one array).
    field : ndarray, shape (3,)
        The scanner field, world frame [T].
    positions, rotations : dict of str to ndarray
        Pose of every reference point (coils, tip): position (3,) [m], rotation (3, 3).
    angles : ndarray or None
        PRBM joint angles [rad] (None for the rod).
    applied : tuple of PointLoad and DipoleLoad
        Every load applied (computed on first access).
    loads : list of dict
        Every wrench applied at the solution, world frame: ``{"s", "name", "force",
        "moment"}`` [m, -, N, N m] (coil torques evaluated at the coils' solved orientations).
    solution : PrbmSolution or RodSolution
        The underlying solution.
    """

    model: str
    currents: dict[str, np.ndarray]
    field: np.ndarray
    positions: dict[str, np.ndarray]
    rotations: dict[str, np.ndarray]
    angles: np.ndarray | None
    applied_loads: Any = dataclass_field(repr=False, default=None)  # callable -> loads
    solution: Any = dataclass_field(repr=False, default=None)
    load_columns: np.ndarray | None = dataclass_field(repr=False, default=None)  # PRBM load array

    @property
    def current_vector(self) -> np.ndarray:
        """The currents as one array, shape (3 n_coils,) [A]: x, y, z of each coil set in
        config order (the layout ``Catheter.solve`` and ``solve_batch`` take)."""
        return np.concatenate([self.currents[name] for name in self.currents])

    @property
    def tip_position(self) -> np.ndarray:
        """Tip position [m], shape (3,)."""
        return self.positions["tip"]

    @property
    def tip_direction(self) -> np.ndarray:
        """Unit tip tangent [unitless], shape (3,)."""
        return self.rotations["tip"][:, 2]

    @cached_property
    def applied(self) -> tuple[AnyLoad, ...]:
        """Every load applied: the coil dipoles, the given point loads, the coil weights."""
        if callable(self.applied_loads):
            return tuple(self.applied_loads())
        return tuple(self.applied_loads or ())

    @cached_property
    def loads(self) -> list[dict[str, Any]]:
        """World wrenches of every applied load at the solution (see the class)."""
        return world_wrenches(self.solution, self.applied)


@dataclass(frozen=True)
class Reach:
    """Result of :meth:`Catheter.currents_for`.

    Attributes
    ----------
    currents : dict of str to ndarray (3,)
        The currents found [A], by coil set (:attr:`current_vector`: as one array).
    state : ActuatedState
        Forward solve of those currents (from the unloaded state, as any solve).
    error : float
        |tip - target| of that forward solve [m]: the remaining error, zero only if reachable.
    direction_error : float or None
        Angle between the tip tangent and ``target_direction`` [rad], if one was given.
    reached : bool
        ``error <= REACH_TOLERANCE`` (and, with a direction, its error below 1e-6 rad).
    diagnostics : dict
        ``method``: ``"gauss-newton"``, ``"tracking"`` (``previous=``) or ``"ipopt"``.
        Gauss-Newton's: ``iterations``, ``forward_solves``, ``jacobians``. IPOPT's: status and
        iterations of the run returned, ``starts`` (how many runs were made) and ``runs``
        (status, iterations, forward error of each); zero currents are the first start, on a
        miss four symmetry-breaking starts follow and the closest forward solve is returned. A
        miss is the closest of these local solutions, not a proven global optimum.
    """

    currents: dict[str, np.ndarray]
    state: ActuatedState
    error: float
    direction_error: float | None
    reached: bool
    diagnostics: dict[str, object] = dataclass_field(default_factory=dict)

    @property
    def current_vector(self) -> np.ndarray:
        """The currents found as one array, shape (3 n_coils,) [A]: x, y, z of each coil set in
        config order (what ``Catheter.solve`` takes)."""
        return np.concatenate([self.currents[name] for name in self.currents])


@dataclass(frozen=True, eq=False)
class ActuatedBatch:
    """Equilibria of many current vectors (:meth:`Catheter.solve_batch`), case first.

    Attributes
    ----------
    currents : ndarray, shape (N, 3 n_coils)
        Currents of every coil, coil sets in config order, x, y, z each [A].
    angles : ndarray, shape (N, n_dofs)
        PRBM joint angles [rad]; NaN where the case failed.
    positions : ndarray, shape (N, n_points, 3)
        Reference point positions [m] (NaN where failed).
    rotations : ndarray, shape (N, n_points, 3, 3)
        Reference frame rotations, world <- point.
    converged : ndarray of bool, shape (N,)
        A stable equilibrium was found.
    margin : ndarray, shape (N,)
        Stability margin (smallest tangent eigenvalue or pivot, normalised) [unitless].
    residual : ndarray, shape (N,)
        |rho|_inf at the returned angles [unitless].
    points : tuple of str
        Reference point names, in the order of ``positions``.
    """

    currents: np.ndarray
    angles: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray
    converged: np.ndarray
    margin: np.ndarray
    residual: np.ndarray
    points: tuple[str, ...]

    def position(self, name: str) -> np.ndarray:
        """Positions of reference point ``name`` in every case, shape (N, 3) [m]."""
        return self.positions[:, self.points.index(name)]

    @property
    def tip_position(self) -> np.ndarray:
        """Tip positions, shape (N, 3) [m]."""
        return self.position("tip")


class Catheter:
    """A catheter with magnetically actuated coils: the API for control code.

    Parameters
    ----------
    config : CatheterConfig, optional
        Tube, coils (windings, current limits), field. Default: the embedded catheter.
    parameters : PrbmParameters, optional
        PRBM parameters; default: the default catheter's identified PRBM when ``config`` is the
        default one, else required.
    topology : mapping, optional
        Joints before each reference point (default from the parameters).
    model : {"prbm", "rod"}
        Which model :meth:`solve` uses.
    torsion : bool, optional
        Deprecated (use ``joint``).
    extra_points : sequence of float
        More arc lengths [m] for PRBM frames (loads or reports away from the coils and tip).
    joint_type : {"rotation-vector", "gimbal"}, optional
        Deprecated (use ``joint``).
    joint : JointModel, optional
        The PRBM's spatial joints (:mod:`catheter_prbm.prbm.joints`); default
        ``RotationVector(torsion=True)``: axisymmetric, with a twist coordinate per joint (coil
        torques about the tube axis twist it, as they twist the rod). ``Gimbal(...)`` gives the
        earlier, non-axisymmetric joints; a planar chain cannot carry coil torques.

    Thread safety: a Catheter may be shared between threads and every method called from any
    of them (the statics give each thread its own buffers, Pinocchio its own data; IPOPT in
    :meth:`currents_for` runs one solve at a time, since its linear solver MUMPS is not
    thread-safe). The states and results it returns are the caller's own.
    """

    def __init__(
        self,
        config: CatheterConfig | None = None,
        parameters: PrbmParameters | None = None,
        topology: Mapping[str, int] | None = None,
        model: str = "prbm",
        torsion: bool | None = None,
        extra_points: Sequence[float] = (),
        joint_type: str | None = None,
        *,
        joint: JointModel | None = None,
    ) -> None:
        if model not in MODELS:
            raise ConfigError(f"model = {model!r}: expected one of {', '.join(MODELS)}")
        joint = resolve_joint("Catheter", joint, DEFAULT_JOINT, None, torsion, joint_type)
        if not joint.spatial:
            raise ConfigError(
                f"Catheter: joint = {joint!r}: coil torques turn the tube out of any plane; "
                "expected a spatial joint model (RotationVector(...) or Gimbal(...))"
            )
        self.config = config or default_config()
        if parameters is None and model == "rod" and config is not None:
            # The rod needs no PRBM; a placeholder chain that fits this catheter keeps the API
            # (coil indexing) whole.
            from .identify.plan import initial_parameters, topology_for

            topology = topology_for(self.config, self.config.identify.joints)
            parameters = initial_parameters(self.config, topology, self.config.identify.joints)
        if parameters is None or isinstance(parameters, str):
            parameters, default_topology = parameters_for(self.config, parameters)
            topology = topology or default_topology or None
        self.model = model
        self.prbm = PrbmModel(
            self.config,
            parameters,
            topology=topology or None,
            extra_points=extra_points,
            joint=joint,
        )
        self.coils = [coil.name for coil in self.config.coils]
        if not self.coils:
            raise ConfigError("coils: the catheter has no coil sets to actuate")
        self.field = np.asarray(self.config.magnetic_field.vector)
        self.field.setflags(write=False)
        chain = self.prbm.chain
        # Combined load columns (PrbmStatics.combined_loads: point columns, then the tube's
        # weight per unit length) without currents, and per ampere: the dipole column of each
        # coil's point, per coil axis.
        statics = self.prbm.statics
        points = np.zeros((len(chain.points), LOAD_WIDTH))
        points[:, FIELD] = self.field
        if self.config.gravity.enabled:
            weights = self.prbm.loads_array(gravity_loads(self.config, force_enabled=True), False)
            points[:, :12] += weights[:, :12]
        self._base_loads = statics.combined_loads(points, self.prbm.distributed())[0]
        self._per_ampere = np.zeros((3 * len(self.coils), statics.n_loads))
        for c, coil in enumerate(self.config.coils):
            index = chain.point_index(coil.position)
            for axis in range(3):
                column = index * LOAD_WIDTH + DIPOLE_BODY.start + axis
                self._per_ampere[3 * c + axis, column] = coil.moment_per_ampere[axis]
        self._limits = np.repeat([coil.max_current for coil in self.config.coils], 3)
        self._parameter_vector = self.prbm.parameters.to_vector()
        self._point_names = [point.name for point in chain.points]
        self._build_lock = threading.Lock()
        self._inverse: tuple[ca.Function, int, int] | None = None

    @classmethod
    def from_params(
        cls,
        path: str | Path,
        config: CatheterConfig | None = None,
        model: str = "prbm",
        torsion: bool | None = None,
        joint_type: str | None = None,
        *,
        joint: JointModel | None = None,
    ) -> Catheter:
        """The catheter of a ``params.json`` (from ``catheter-prbm identify``); the other
        arguments as the class's."""
        from .prbm import load_params

        joint = resolve_joint(
            "Catheter.from_params", joint, DEFAULT_JOINT, None, torsion, joint_type
        )
        parameters, topology = load_params(path)
        return cls(config or default_config(), parameters, topology or None, model, joint=joint)

    # ------------------------------------------------------------------------------------------
    # currents
    # ------------------------------------------------------------------------------------------

    def current_vector(
        self, currents: Currents | None, limits: np.ndarray | None = None
    ) -> np.ndarray:
        """Currents as one vector (3 per coil set, in config order) [A], validated.

        Raises
        ------
        ConfigError
            Unknown coil set, not three finite numbers, or beyond the limit.
        """
        limits = self._limits if limits is None else limits
        return current_vector(currents, self.coils, limits)

    def dipoles(self, currents: Currents | None) -> list[DipoleLoad]:
        """The coil sets' dipoles for ``currents`` [A]: m = sum N A I e_axis (coil frame)."""
        return coil_dipoles(self.config, self._as_dict(self.current_vector(currents)))

    def _as_dict(self, vector: np.ndarray) -> dict[str, np.ndarray]:
        return {name: vector[3 * c : 3 * c + 3].copy() for c, name in enumerate(self.coils)}

    # ------------------------------------------------------------------------------------------
    # forward
    # ------------------------------------------------------------------------------------------

    def solve(
        self,
        currents: Currents | None = None,
        loads: Sequence[PointLoad] = (),
        warm_start: np.ndarray | None = None,
    ) -> ActuatedState:
        """The stable equilibrium under coil currents (plus ``loads`` and, if configured, the
        coil weights).

        Parameters
        ----------
        currents : mapping of coil set name to 3 floats, or ndarray (3 n_coils,), optional
            Currents of its x, y, z coils [A]; unnamed sets carry none. An array gives all of
            them in config order (the fast path for control loops).
        loads : sequence of PointLoad
            Further point loads (PRBM: at reference points).
        warm_start : ndarray, shape (n_dofs,), optional
            PRBM joint angles to start Newton from [rad] (e.g. the previous control step's).
        """
        vector = self.current_vector(currents)
        if self.model == "rod":
            return self._solve_rod(vector, loads)
        statics = self.prbm.statics
        array = self._base_loads + vector @ self._per_ampere
        if loads:
            array = array + statics.combined_loads(self.prbm.loads_array(loads, gravity=False))[0]
        angles, residual, stability, diagnostics, positions, rotations = statics.solve(
            array, self._parameter_vector, warm_start, None if loads else "magnetic"
        )
        return self._state(
            vector, angles, positions, rotations, stability, residual, diagnostics, loads, array
        )

    def solve_batch(
        self,
        currents: np.ndarray,
        warm_start: np.ndarray | None = None,
        on_failure: str = "raise",
    ) -> ActuatedBatch:
        """Equilibria of N current vectors at once, on the batched statics (the PRBM only).

        Each case is solved as :meth:`solve` solves it (Newton from its warm start, load
        continuation from the unloaded state where that is not accepted), with the coil weights
        if configured; the answers are those of N calls.

        Parameters
        ----------
        currents : ndarray, shape (N, 3 n_coils)
            Currents of every coil, coil sets in config order, x, y, z each [A].
        warm_start : ndarray, shape (N, n_dofs), optional
            Joint angles to start Newton from [rad]; default the unloaded state.
        on_failure : {"raise", "mask"}
            ``"raise"``: :class:`ConvergenceError` naming the failed cases; ``"mask"``: return
            them with ``converged`` False and NaN angles and poses.

        Raises
        ------
        ConfigError
            Not the PRBM, a bad shape, non-finite currents or currents beyond a limit.
        """
        if self.model != "prbm":
            raise ConfigError("solve_batch: needs model = 'prbm' (the rod solves one case a time)")
        if on_failure not in ("raise", "mask"):
            raise ConfigError(f"on_failure = {on_failure!r}: expected 'raise' or 'mask'")
        array = real_numbers(currents)
        width = 3 * len(self.coils)
        if array is None or array.ndim != 2 or array.shape[1] != width:
            shape = None if array is None else array.shape
            raise ConfigError(
                f"currents of shape {shape}: expected (N, {width}) real numbers, x, y, z of each "
                "coil set in config order [A]"
            )
        for row in array:
            check_limits(row, self.coils, self._limits)
        statics = self.prbm.statics
        loads = self._base_loads + array @ self._per_ampere
        result = statics.solve_batch(loads, self._parameter_vector, warm_start)
        if on_failure == "raise" and len(result.failed):
            raise ConvergenceError(
                f"solve_batch: {len(result.failed)} of {len(array)} current vectors without a "
                "stable equilibrium",
                {"failed_cases": result.failed.tolist()[:20]},
            )
        return ActuatedBatch(
            currents=array.copy(),
            angles=result.angles,
            positions=result.positions,
            rotations=result.rotations,
            converged=result.converged,
            margin=result.margin,
            residual=result.residual,
            points=tuple(self._point_names),
        )

    def _state(  # type: ignore[no-untyped-def]
        self,
        vector,
        angles,
        positions,
        rotations,
        stability,
        residual,
        diagnostics,
        loads,
        array,
    ) -> ActuatedState:
        from .prbm.model import PrbmSolution

        chain = self.prbm.chain
        solution = PrbmSolution(
            chain, angles, positions, rotations, stability, residual, diagnostics
        )

        def applied() -> tuple[AnyLoad, ...]:
            return (*self.dipoles(self._as_dict(vector)), *loads, *gravity_loads(self.config))

        return ActuatedState(
            model="prbm",
            currents=self._as_dict(vector),
            field=self.field,
            positions=dict(zip(self._point_names, positions, strict=True)),
            rotations=dict(zip(self._point_names, rotations, strict=True)),
            angles=angles,
            applied_loads=applied,
            solution=solution,
            load_columns=array,
        )

    @cached_property
    def rod(self):  # type: ignore[no-untyped-def]
        """The rod reference of this catheter."""
        from .rod import RodModel

        return RodModel(self.config)

    def _solve_rod(self, vector: np.ndarray, loads: Sequence[PointLoad]) -> ActuatedState:
        dipoles = self.dipoles(self._as_dict(vector))
        solution = self.rod.solve([*dipoles, *loads], gravity=self.config.gravity.enabled)
        points = self.config.named_points
        return ActuatedState(
            model="rod",
            currents=self._as_dict(vector),
            field=self.field.copy(),
            positions={name: solution.position(s) for name, s in points.items()},
            rotations={name: solution.rotation(s) for name, s in points.items()},
            angles=None,
            applied_loads=tuple(solution.loads),
            solution=solution,
        )

    def frame_jacobians(self, state: ActuatedState) -> dict[str, np.ndarray]:
        """Frame Jacobians of the coils and the tip at ``state`` (Pinocchio,
        LOCAL_WORLD_ALIGNED), each (6, n_dofs): rows velocity [m/rad], angular velocity."""
        self._require_prbm(state, "frame_jacobians")
        assert state.angles is not None
        return dict(self.prbm.pinocchio.jacobians(state.angles))

    def actuation_jacobian(self, state: ActuatedState) -> np.ndarray:
        """d(tip pose) / d(currents) at ``state`` by implicit differentiation, shape
        (6, 3 n_coils): rows tip velocity [m/A] and tip angular velocity (world frame)
        [rad/A]; columns the x, y, z coils of each coil set in config order.

        ``J_tip(theta) dtheta/dI`` with ``dtheta/dI = -(dR/dtheta)^-1 dR/dI`` (the equilibrium's
        implicit function), all from the CasADi residual.
        """
        self._require_prbm(state, "actuation_jacobian")
        assert state.angles is not None and state.load_columns is not None
        p = self._parameter_vector
        dtheta_dp = self.prbm.statics.implicit_jacobian(state.angles, p, state.load_columns)
        dtheta_di = dtheta_dp[:, len(p) :] @ self._per_ampere.T
        tip = self.prbm.pinocchio.jacobians(state.angles, ("tip",))["tip"]
        jacobian: np.ndarray = tip @ dtheta_di
        return jacobian

    @staticmethod
    def _require_prbm(state: ActuatedState, what: str) -> None:
        if state.model != "prbm" or state.angles is None:
            raise ConfigError(f"{what}: needs a PRBM state (the rod has no joint angles)")

    # ------------------------------------------------------------------------------------------
    # inverse
    # ------------------------------------------------------------------------------------------

    @property
    def _inverse_solver(self) -> tuple[ca.Function, int, int]:
        """IPOPT over (theta, I) with the equilibrium as an equality constraint (built once,
        by whichever thread first asks)."""
        if self._inverse is None:
            with self._build_lock:
                if self._inverse is None:
                    self._inverse = self._build_inverse_solver()
        return self._inverse

    def _build_inverse_solver(self) -> tuple[ca.Function, int, int]:
        chain = self.prbm.chain
        kin = ChainKinematics(chain)
        k = ca.DM(self.prbm.parameters.stiffness)
        r = ca.DM(self.prbm.parameters.link_lengths)
        currents = ca.SX.sym("I", 3 * len(self.coils))
        # fixed loads (weights, ...), combined (point columns, then the distributed force)
        extra = ca.SX.sym("extra", self.prbm.statics.n_loads)
        loads = ca.mtimes(ca.DM(self._per_ampere).T, currents) + extra
        q = kin.q
        rho = residual_expression(kin, ca.SX(k), loads)
        residual = ca.substitute(rho, kin.r, r)
        tip = chain.points.index(chain.point("tip"))
        tip_position = ca.substitute(kin.points[tip].position, kin.r, r)
        tip_direction = kin.points[tip].rotation[:, 2]
        target = ca.SX.sym("target", 3)
        direction = ca.SX.sym("direction", 3)
        weight = ca.SX.sym("weight")
        scale = chain.length
        limits = ca.DM(self._limits)
        objective = (
            ca.sumsqr((tip_position - target) / scale)
            + weight * ca.sumsqr(tip_direction - direction)
            # a tiny preference for small currents picks one of the redundant solutions
            + 1e-12 * ca.sumsqr(currents / limits)
        )
        x = ca.vertcat(q, currents)
        parameters = ca.vertcat(target, direction, weight, extra)
        nlp = {"x": x, "p": parameters, "f": objective, "g": residual}
        options: dict[str, Any] = {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.tol": 1e-12,
            "ipopt.acceptable_tol": 1e-12,
            "ipopt.max_iter": 200,
        }
        from .prbm._compile import compile_nlp

        symbolic = ca.nlpsol("currents_for", "ipopt", nlp, options)
        return compile_nlp("currents_for", symbolic, options), chain.n_dofs, len(self.coils) * 3

    def currents_for(
        self,
        target_tip_position: Sequence[float],
        target_direction: Sequence[float] | None = None,
        limits: Mapping[str, float] | None = None,
        initial: Currents | None = None,
        direction_weight: float = 1.0,
        previous: Reach | None = None,
    ) -> Reach:
        """Coil currents that bring the tip to a target; reports the remaining error of a forward
        solve of the result from the unloaded state.

        First Gauss-Newton on the currents (see :meth:`_gauss_newton`; from ``previous`` when
        tracking); if that does not reach, IPOPT over joint angles and currents with the PRBM
        equilibrium as a constraint, from zero currents (or ``initial``) and, on a miss, four
        symmetry-breaking starts (``docs/actuation.md``).

        Parameters
        ----------
        target_tip_position : 3 floats
            Target [m], world frame.
        target_direction : 3 floats, optional
            Target tip tangent (normalised here) [unitless].
        limits : mapping of coil set name to float, optional
            Current limit per coil of each set [A] (default and upper bound: ``max_current``).
        initial : mapping, optional
            Initial currents [A] (default zero).
        direction_weight : float
            Weight of the direction error against the position error / L [unitless].
        previous : Reach, optional
            The result for a nearby target (tracking a moving target): Gauss-Newton from its
            currents (minimum-norm steps on the tip's actuation Jacobian, clipped to the
            limits, forward solves warm-started from its joint angles; at most
            :data:`TRACKING_ITERATIONS`), confirmed by a forward solve from the unloaded state.
            If that does not reach, the usual IPOPT starts follow. ``diagnostics["method"]``
            says which answered.

        Raises
        ------
        ConfigError
            Bad target, direction, limits or ``previous``.
        """
        if self.model != "prbm":
            raise ConfigError("currents_for: uses the PRBM; create Catheter(model='prbm')")
        target = _real_vector("target_tip_position", target_tip_position, "m")
        distance = math.hypot(*target.tolist()) / self.config.length  # no overflow
        if not distance <= MAX_MAGNITUDE:
            # the tip error |target - tip|^2 / L^2 would overflow; any target beyond L from the
            # base is out of reach, and the closest tip is the answer
            raise ConfigError(
                f"target_tip_position = {target.tolist()!r} [m]: |target| / L = {distance:.3g}; "
                f"expected at most {MAX_MAGNITUDE:g}, the range the solvers represent"
            )
        if target_direction is None:
            direction, weight = np.array([0.0, 0.0, 1.0]), 0.0
        else:
            direction = _real_vector("target_direction", target_direction, "unitless")
            largest = float(np.abs(direction).max())  # scaled first: the squares may overflow
            if largest == 0.0:
                raise ConfigError(
                    f"target_direction = {target_direction!r}: expected a nonzero 3-vector"
                )
            direction = direction / largest
            norm = float(np.linalg.norm(direction))
            if (
                isinstance(direction_weight, bool)
                or not isinstance(direction_weight, (int, float, np.floating, np.integer))
                or not math.isfinite(float(direction_weight))
                or direction_weight < 0
            ):
                raise ConfigError(
                    f"direction_weight = {direction_weight!r}: expected a finite number >= 0"
                )
            direction, weight = direction / norm, float(direction_weight)
        bound = self._limits.copy()
        if limits is not None and not isinstance(limits, Mapping):
            raise ConfigError(f"limits = {limits!r}: expected a mapping of coil set to a current")
        for name, value in dict(limits or {}).items():
            if name not in self.coils:
                raise ConfigError(
                    f"limits: unknown coil set {name!r}; expected one of {', '.join(self.coils)}"
                )
            c = self.coils.index(name)
            number = isinstance(value, (int, float, np.floating, np.integer))
            if isinstance(value, bool) or not number or not math.isfinite(value) or value < 0:
                raise ConfigError(
                    f"limits[{name!r}] = {value!r}: expected a finite current >= 0 [A]"
                )
            bound[3 * c : 3 * c + 3] = np.minimum(bound[3 * c : 3 * c + 3], value)
        if previous is not None and not isinstance(previous, Reach):
            raise ConfigError(f"previous = {previous!r}: expected a Reach from currents_for")
        if previous is not None and (
            previous.state.angles is None
            or previous.state.angles.shape != (self.prbm.chain.n_dofs,)
            or set(previous.currents) != set(self.coils)
        ):
            raise ConfigError(
                "previous: expected a Reach of this PRBM catheter (its coil sets "
                f"{', '.join(self.coils)} and {self.prbm.chain.n_dofs} joint coordinates)"
            )
        start = self.current_vector(initial, bound)
        # Gauss-Newton first: from the previous Reach when tracking, else from the start
        if previous is not None:
            vector = np.concatenate([previous.currents[name] for name in self.coils])
            first = (previous.state, np.clip(vector, -bound, bound))
            budget, method = TRACKING_ITERATIONS, "tracking"
        else:
            try:
                first = (self.solve(start), start)
            except ConvergenceError:
                first = None
            budget, method = GAUSS_NEWTON_ITERATIONS, "gauss-newton"
        if first is not None:
            state0, vector0 = first
            found = self._gauss_newton(
                vector0, state0, bound, target, direction, weight, target_direction, budget
            )
            if found is not None:
                found.diagnostics["method"] = method
                return found
        starts = [start]
        if not np.any(start):
            # Zero currents are a stationary point of the objective for targets on the tube's
            # axis (every side-coil direction is alike there), where IPOPT stops at once; the
            # extra starts break that symmetry, each coil set's side coils at half the limit in
            # one of four directions. They are tried only if the first start does not reach.
            for angle in (0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi):
                other = np.zeros_like(start)
                for c in range(len(self.coils)):
                    turn = angle + c * 0.5 * math.pi  # coil sets bent crosswise
                    other[3 * c] = 0.5 * bound[3 * c] * math.cos(turn)
                    other[3 * c + 1] = 0.5 * bound[3 * c + 1] * math.sin(turn)
                starts.append(other)
        best: Reach | None = None
        runs = []
        for index, currents in enumerate(starts):
            reach, info = self._currents_from(
                currents, bound, target, direction, weight, target_direction
            )
            runs.append({"start": index, **info, "error": None if reach is None else reach.error})
            if reach is not None and (best is None or reach.error < best.error):
                best = reach
            if best is not None and best.reached:
                break
        if best is None:
            raise ConvergenceError(
                "currents_for: the currents found have no stable equilibrium", {"runs": runs}
            )
        diagnostics = {**best.diagnostics, "method": "ipopt", "starts": len(runs), "runs": runs}
        return dataclasses.replace(best, diagnostics=diagnostics)

    def _gauss_newton(
        self,
        vector: np.ndarray,
        state: ActuatedState,
        bound: np.ndarray,
        target: np.ndarray,
        direction: np.ndarray,
        weight: float,
        target_direction: Sequence[float] | None,
        iterations: int,
    ) -> Reach | None:
        """Gauss-Newton on the currents from ``vector`` [A] with its equilibrium ``state`` (see
        :meth:`currents_for`); None if it does not reach within ``iterations`` or its currents'
        cold solve misses.

        Steps are the minimum-norm least-squares steps ``-J^+ r`` on the tip's actuation
        Jacobian (rows: position / L, and ``sqrt(w) (u - u_target)`` with ``du = omega x u``),
        clipped to the limits, halved (at most 10 times) until the error decreases; the
        Jacobian is reused while the error contracts 10x per step (chord steps). Forward solves
        start from the last equilibrium's joint angles.
        """
        length = self.config.tube.length
        solves = jacobians = 0
        jacobian: np.ndarray | None = None
        last_error = math.inf

        def residual_of(current: ActuatedState) -> tuple[np.ndarray, float, bool]:
            tip, tangent = current.tip_position, current.tip_direction
            rows = [(tip - target) / length]
            if weight > 0.0:
                rows.append(math.sqrt(weight) * (tangent - direction))
            cosine = float(np.clip(tangent @ direction, -1.0, 1.0))
            aligned = target_direction is None or math.acos(cosine) < DIRECTION_TOLERANCE
            return np.concatenate(rows), float(np.linalg.norm(tip - target)), aligned

        residual, error, aligned = residual_of(state)
        iteration = 0
        while not (error <= REACH_TOLERANCE and aligned):
            if iteration == iterations:
                return None
            iteration += 1
            if jacobian is None or error > 0.1 * last_error:
                full = self.actuation_jacobian(state)
                blocks = [full[:3] / length]
                if weight > 0.0:
                    u = state.tip_direction
                    cross = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
                    blocks.append(-math.sqrt(weight) * cross @ full[3:])
                jacobian = np.vstack(blocks)
                jacobians += 1
            last_error = error
            step = np.linalg.lstsq(jacobian, -residual, rcond=None)[0]  # minimum norm
            objective = float(residual @ residual)
            for _ in range(11):  # backtracking on |r|^2
                trial = np.clip(vector + step, -bound, bound)
                try:
                    candidate = self.solve(trial, warm_start=state.angles)
                except ConvergenceError:
                    candidate = None
                solves += 1
                if candidate is not None:
                    trial_residual, trial_error, trial_aligned = residual_of(candidate)
                    if float(trial_residual @ trial_residual) < objective:
                        break
                step = 0.5 * step
            else:
                return None
            assert candidate is not None
            vector, state = trial, candidate
            residual, error, aligned = trial_residual, trial_error, trial_aligned
        diagnostics: dict[str, object] = {
            "iterations": iteration,
            "forward_solves": solves + 1,
            "jacobians": jacobians,
        }
        # from the unloaded state, as every Reach's state (the warm solves could sit elsewhere)
        reach = self._confirmed(vector, target, direction, target_direction, diagnostics)
        return reach if reach is not None and reach.reached else None

    def _currents_from(
        self,
        start: np.ndarray,
        bound: np.ndarray,
        target: np.ndarray,
        direction: np.ndarray,
        weight: float,
        target_direction: Sequence[float] | None,
    ) -> tuple[Reach | None, dict[str, object]]:
        """One IPOPT run of :meth:`currents_for` from ``start`` [A] and the forward solve of
        its result (None when that has no stable equilibrium), with IPOPT's status."""
        solver, n_dofs, _ = self._inverse_solver
        extra = self._base_loads
        try:
            warm = self.solve(start) if np.any(start) else None
        except ConvergenceError:
            warm = None
        x0 = np.concatenate([warm.angles if warm is not None else np.zeros(n_dofs), start])
        lbx = np.concatenate([np.full(n_dofs, -np.inf), -bound])
        ubx = np.concatenate([np.full(n_dofs, np.inf), bound])
        with CASADI_LOCK:  # IPOPT (MUMPS) is not thread-safe; its stats are per solver
            result = solver(
                x0=x0,
                p=np.concatenate([target, direction, [weight], extra]),
                lbx=lbx,
                ubx=ubx,
                lbg=0.0,
                ubg=0.0,
            )
            stats = solver.stats()
        check_interrupt()
        x = np.asarray(result["x"]).ravel()
        found = np.clip(x[n_dofs:], -bound, bound)
        diagnostics: dict[str, object] = {
            "return_status": stats.get("return_status"),
            "iterations": int(stats.get("iter_count", 0)),
        }
        return self._confirmed(found, target, direction, target_direction, diagnostics), diagnostics

    def _confirmed(
        self,
        vector: np.ndarray,
        target: np.ndarray,
        direction: np.ndarray,
        target_direction: Sequence[float] | None,
        diagnostics: dict[str, object],
    ) -> Reach | None:
        """The Reach of currents ``vector`` [A]: a forward solve from the unloaded state and
        its remaining errors; None if it has no stable equilibrium."""
        try:
            state = self.solve(vector)
        except ConvergenceError:
            return None
        remaining = float(np.linalg.norm(state.tip_position - target))
        direction_error = None
        if target_direction is not None:
            cosine = float(np.clip(state.tip_direction @ direction, -1.0, 1.0))
            direction_error = math.acos(cosine)
        reached = remaining <= REACH_TOLERANCE and (
            direction_error is None or direction_error < DIRECTION_TOLERANCE
        )
        return Reach(self._as_dict(vector), state, remaining, direction_error, reached, diagnostics)
