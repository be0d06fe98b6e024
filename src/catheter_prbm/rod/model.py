"""Static rod reference: Kirchhoff or Cosserat rod of the tube, clamped at the base, free tip.

Solved by shooting on the base wrench with fixed-step RK4 and jump conditions at the load points
(kernels in C, :mod:`catheter_prbm.rod._native`, built when the package is installed),
Newton's method with the exact Jacobian of the
discrete flow, continuation in load from the unloaded state, and a conjugate-point stability
check so that only stable equilibria are returned. See ``docs/rod.md`` for the equations.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal, overload

import numpy as np

from ..config import MAX_ROD_STEPS, CatheterConfig
from ..errors import ConfigError, ConvergenceError
from ..loads import (
    AnyLoad,
    DipoleLoad,
    PointLoad,
    check_distributed_number,
    check_load_number,
    gravity_loads,
    merge_loads,
    tube_weight,
)
from . import _native

_NEWTON_STATUS = {
    0: "converged",
    1: "iteration limit",
    2: "singular Jacobian",
    3: "non-finite residual",
    4: "spurious root (segment frames half a turn apart)",
}

# Critical margin: an eigenvalue of the Cayley matrix within this of -1 at the base (energy
# criterion), or det Y(0) below it (divergence criterion), counts as critical, not stable.
_CRITICAL_MARGIN = 1e-12
# Largest change of arg det(Omega) between two nodes that the crossing count trusts [rad].
_MAX_PHASE_STEP = 2.0
# Largest cross-section rotation accepted in one continuation step (or from a warm start)
# [rad]: a longer step may land on a stable branch not connected to the loading path (seen:
# a coil torque with a strong compression, solved in one step, 95 mm from the path's
# solution). The PRBM statics use the same bound on joint angles.
_MAX_STEP_ROTATION = 0.5
# Grid refinements of the stability test when the phase moves too fast between nodes.
_REFINEMENTS = (1, 4, 16, 64)
# Scales of Z (times L / (E I)) tried by the stability test, see RodModel.stability.
_Z_SCALES = (1.0, 1e-1, 1e-2, 1e-3, 1e-4)
# Multiple shooting. A perturbation of the base wrench grows along the rod up to about
# exp(g), g = L sqrt(F / (E I)) with F the sum of the applied forces' magnitudes, and single
# shooting loses ~g / ln 10 digits to it (at a 0.34 N lateral tip force, g = 14, Newton stalls
# at 1e-9, above tolerance; at 1 N, g = 25). Above _SINGLE_SHOOTING_GROWTH (F > 0.1 N on the
# default tube; Tables II and IV stay below 16 mN) the rod is split into segments of growth
# _SEGMENT_GROWTH (exp(4) ~ 55 each), at most _MAX_SEGMENTS.
_SINGLE_SHOOTING_GROWTH = 8.0
# rod.accuracy's first step count: _ACCURACY_STEPS (_ACCURACY_AT / accuracy)^(1/4), from the
# largest error over Tables II and IV at 16 steps, 1.1e-4 L (docs/rod.md).
_ACCURACY_STEPS = 16
_ACCURACY_AT = 1.1e-4
_SEGMENT_GROWTH = 4.0
_MAX_SEGMENTS = 32


@dataclass(frozen=True)
class Stability:
    """Result of the conjugate-point test of an equilibrium.

    Attributes
    ----------
    stable : bool
        No conjugate point on [0, L].
    conjugate_points : int
        Number of conjugate points counted (with multiplicity) on [0, L].
    first_conjugate_point : float or None
        Largest arc length at which one was found [m], if any.
    margin : float
        Energy criterion: smallest distance of an eigenvalue of the Cayley matrix to -1 over
        all nodes. Divergence criterion: det Y(0). [unitless]; small means close to critical.
    criterion : {"energy", "divergence"}
        ``"energy"`` for conservative loads (world-fixed forces only): the second variation of
        the energy is positive definite (Jacobi's test with conjugate points). ``"divergence"``
        otherwise (moments, body-fixed loads): no adjacent equilibrium, det Y(0) > 0, the sign
        it has in the unloaded state.
    eigenvalues : tuple of complex
        Divergence criterion: the eigenvalues of Y(0) (all 1 unloaded), with which the
        continuation checks that none passed zero in a step (see :func:`_passes_zero`);
        empty for the energy criterion.
    """

    stable: bool
    conjugate_points: int
    first_conjugate_point: float | None
    margin: float
    criterion: str = "energy"
    eigenvalues: tuple[complex, ...] = ()


@dataclass(frozen=True)
class _Layout:
    nodes: np.ndarray  # (N+1,) [m]
    load_index: np.ndarray  # (N+1,) int64
    Fw: np.ndarray  # (n_loads, 3) [N]
    Mw: np.ndarray  # (n_loads, 3) [N m]
    Fb: np.ndarray
    Mb: np.ndarray
    Db: np.ndarray  # (n_loads, 3) magnetic dipole, cross-section frame [A m^2]
    Bf: np.ndarray  # (3,) uniform field, world frame [T]
    fd: np.ndarray  # (3,) distributed force per unit length, world frame [N/m]

    def loads(
        self, factor: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The load arrays (Fw, Mw, Fb, Mb, Db, Bf, fd), all but the field scaled by the load
        factor [unitless] (the dipoles scale like the currents that make them)."""
        return (
            factor * self.Fw,
            factor * self.Mw,
            factor * self.Fb,
            factor * self.Mb,
            factor * self.Db,
            self.Bf,
            factor * self.fd,
        )


@dataclass(frozen=True)
class _Unknowns:
    """Shooting unknowns: the state at the start of every segment (see
    :func:`~catheter_prbm.rod._native.newton_segments`); one segment is single shooting on
    the base wrench ``wrenches[0]``."""

    bounds: np.ndarray  # (S+1,) int64 node indices of the segment starts, and the last node
    rotations: np.ndarray  # (S, 9) start rotations, row-major (row 0: the clamp, I)
    wrenches: np.ndarray  # (S, 6) start internal force [N] and moment [N m], world frame

    @classmethod
    def from_states(cls, bounds: np.ndarray, states: np.ndarray) -> _Unknowns:
        """Unknowns read from states (S, 18) at the segment starts (after a jump there)."""
        rotations = states[:, 3:12].copy()
        rotations[0] = np.eye(3).ravel()
        return cls(bounds, rotations, states[:, 12:18].copy())

    def copy(self) -> _Unknowns:
        return _Unknowns(self.bounds, self.rotations.copy(), self.wrenches.copy())

    def extrapolated(self, previous: _Unknowns, ratio: float) -> _Unknowns:
        """The secant prediction ``self + ratio (self - previous)``, rotations projected on
        SO(3)."""
        wrenches = self.wrenches.copy()
        wrenches += ratio * (self.wrenches - previous.wrenches)
        rotations = self.rotations.copy()
        for i in range(1, len(rotations)):
            guess = rotations[i] + ratio * (rotations[i] - previous.rotations[i])
            rotations[i] = _nearest_rotation(guess.reshape(3, 3)).ravel()
        return _Unknowns(self.bounds, rotations, wrenches)


@dataclass(frozen=True)
class RodSolution:
    """A stable static equilibrium of the rod.

    Attributes
    ----------
    config : CatheterConfig
        The catheter.
    loads : tuple of PointLoad
        All point loads applied (including coil weights when gravity was on).
    nodes : ndarray, shape (N+1,)
        Integration nodes [m].
    states : ndarray, shape (N+1, 18)
        State at each node (position, rotation row-major, internal force, internal moment;
        world frame, SI), after the jump of a load at that node.
    stability : Stability
        The conjugate-point test of this equilibrium.
    diagnostics : dict
        Continuation steps, Newton iterations, final scaled residual.
    distributed : ndarray, shape (3,)
        Distributed force per unit length along the body, world frame [N/m]: the tube's weight
        when gravity (with ``gravity.tube``) was on, else zero.
    """

    config: CatheterConfig
    loads: tuple[AnyLoad, ...]
    nodes: np.ndarray
    states: np.ndarray
    stability: Stability
    diagnostics: dict[str, object] = field(default_factory=dict)
    distributed: np.ndarray = field(default_factory=lambda: np.zeros(3))
    _model: str = "kirchhoff"
    _binv: np.ndarray = field(default_factory=lambda: np.zeros(3))
    _cinv: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def state(self, at: str | float) -> np.ndarray:
        """Full state at a named point or arc length (see ``states``), shape (18,)."""
        s = self.config.arc_length(at)
        k = int(np.searchsorted(self.nodes, s, side="right")) - 1
        k = min(max(k, 0), len(self.nodes) - 1)
        if s == self.nodes[k]:
            return self.states[k].copy()
        return _native.backend().advance(
            self.states[k],
            s - self.nodes[k],
            self.distributed,
            self._binv,
            self._cinv,
            self._model == "cosserat",
        )

    def position(self, at: str | float) -> np.ndarray:
        """Centreline position at a named point or arc length [m], shape (3,)."""
        return self.state(at)[0:3]

    def rotation(self, at: str | float) -> np.ndarray:
        """Rotation of the cross-section frame (columns: d1, d2, tangent d3), shape (3, 3).

        The integrated matrix is orthonormal to the integrator's accuracy; it is returned as its
        nearest rotation (polar decomposition).
        """
        return _nearest_rotation(self.state(at)[3:12].reshape(3, 3))

    def tangent(self, at: str | float) -> np.ndarray:
        """Unit tangent d3 (third column of the rotation) [unitless], shape (3,)."""
        return self.rotation(at)[:, 2]

    def internal_wrench(self, at: str | float) -> np.ndarray:
        """Internal force [N] and moment [N m] that the distal part exerts on the proximal
        part at ``at`` (just distal of a load there), world frame, shape (6,)."""
        return self.state(at)[12:18]

    @property
    def base_wrench(self) -> np.ndarray:
        """Reaction of the clamp on the tube: force [N] and moment about the base [N m],
        world frame, shape (6,). It balances the applied loads."""
        return -self.states[0, 12:18].copy()

    def positions(self, s: np.ndarray | Sequence[float]) -> np.ndarray:
        """Centreline positions at many arc lengths [m], shape (len(s), 3)."""
        return np.array([self.position(float(value)) for value in s])


def _nearest_rotation(matrix: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(matrix)
    rotation = u @ vt
    if np.linalg.det(rotation) < 0.0:  # pragma: no cover - impossible for an integrated frame
        u[:, -1] *= -1.0
        rotation = u @ vt
    return rotation


class RodModel:
    """Static Kirchhoff or Cosserat rod of a catheter tube.

    Parameters
    ----------
    config : CatheterConfig
        Catheter (tube geometry and material, coils, gravity, solver settings ``config.rod``).
    model : {"kirchhoff", "cosserat"} or None
        Overrides ``config.rod.model``.
    steps : int or None
        Overrides ``config.rod.steps`` (RK4 steps over the length).

    Examples
    --------
    >>> from catheter_prbm import default_config, PointLoad, RodModel
    >>> config = default_config()
    >>> rod = RodModel(config)
    >>> sol = rod.solve([PointLoad.at(config, "tip", force=(5e-3, 0.0, 0.0))])
    >>> sol.position("tip")  # doctest: +SKIP
    """

    def __init__(
        self, config: CatheterConfig, model: str | None = None, steps: int | None = None
    ) -> None:
        self.config = config
        self.model = config.rod.model if model is None else model
        if self.model not in ("kirchhoff", "cosserat"):
            raise ConfigError(f"rod model {self.model!r}: expected 'kirchhoff' or 'cosserat'")
        self.steps = config.rod.steps if steps is None else steps
        # rod.accuracy chooses the steps per solve, unless they are given here
        self.accuracy = config.rod.accuracy if steps is None else None
        self._grids: dict[int, RodModel] = {}
        self._grids_lock = threading.Lock()
        if isinstance(self.steps, bool) or not isinstance(self.steps, int) or self.steps < 1:
            raise ConfigError(f"rod steps = {self.steps!r}: expected an integer >= 1")
        tube = config.tube
        self.length = tube.length
        self.bending_stiffness = tube.bending_stiffness
        self._binv = 1.0 / np.array(
            [tube.bending_stiffness, tube.bending_stiffness, tube.torsional_stiffness]
        )
        if self.model == "cosserat":
            self._cinv = 1.0 / np.array(
                [tube.shear_stiffness, tube.shear_stiffness, tube.axial_stiffness]
            )
        else:
            self._cinv = np.zeros(3)
        L, EI = self.length, self.bending_stiffness
        self._scale = np.array([L * L / EI] * 3 + [L / EI] * 3)
        self._nodes: dict[tuple[float, ...], np.ndarray] = {}  # node grids by load points

    # ------------------------------------------------------------------------------------------

    def _layout(self, loads: Sequence[AnyLoad], distributed: np.ndarray | None = None) -> _Layout:
        for load in loads:
            check_load_number(load, self.length, self.bending_stiffness)
        if distributed is not None:
            check_distributed_number(distributed, self.length, self.bending_stiffness)
        merged = merge_loads([load for load in loads if isinstance(load, PointLoad)])
        dipoles = [load for load in loads if isinstance(load, DipoleLoad)]
        fields = {load.field for load in dipoles}
        if len(fields) > 1:
            raise ConfigError(
                f"dipole loads in fields {sorted(fields)!r}: expected one uniform field"
            )
        for s in [s for s, _frame in merged] + [load.s for load in dipoles]:
            if s > self.length * (1.0 + 1e-12):
                raise ConfigError(
                    f"load s = {s!r}: expected an arc length in (0, {self.length:g}] m"
                )
        load_points = sorted(
            {min(s, self.length) for s, _ in merged} | {min(d.s, self.length) for d in dipoles}
        )
        node_array = self._nodes.get(tuple(load_points))
        if node_array is None:
            # every load point and named point is a node; each segment gets its share of steps
            breaks = sorted({*load_points, *self.config.named_points.values(), self.length} - {0.0})
            nodes = [0.0]
            for a, b in zip([0.0, *breaks[:-1]], breaks, strict=True):
                count = max(1, math.ceil(self.steps * (b - a) / self.length - 1e-9))
                nodes.extend(np.linspace(a, b, count + 1)[1:].tolist())
                nodes[-1] = b
            node_array = np.array(nodes)
            self._nodes[tuple(load_points)] = node_array
        index = {s: i for i, s in enumerate(load_points)}
        load_index = np.full(len(node_array), -1, dtype=np.int64)
        for s, i in index.items():
            load_index[int(np.argmin(np.abs(node_array - s)))] = i
        arrays = np.zeros((4, len(load_points), 3))
        for (s, frame), wrench in merged.items():
            i = index[min(s, self.length)]
            offset = 0 if frame == "world" else 2
            arrays[offset, i] += wrench[:3]
            arrays[offset + 1, i] += wrench[3:]
        dipole = np.zeros((max(1, len(load_points)), 3))
        for load in dipoles:
            dipole[index[min(load.s, self.length)]] += load.dipole
        field = np.array(fields.pop() if fields else (0.0, 0.0, 0.0))
        if not load_points:
            arrays = np.zeros((4, 1, 3))
        fd = np.zeros(3) if distributed is None else np.asarray(distributed, dtype=float)
        return _Layout(
            node_array, load_index, arrays[0], arrays[1], arrays[2], arrays[3], dipole, field, fd
        )

    def _segment_bounds(self, layout: _Layout) -> np.ndarray:
        """Node indices (S+1,) of the shooting segments' starts and of the last node (see
        :data:`_SINGLE_SHOOTING_GROWTH`)."""
        last = len(layout.nodes) - 1
        force = float(
            np.linalg.norm(layout.Fw, axis=1).sum()
            + np.linalg.norm(layout.Fb, axis=1).sum()
            + np.linalg.norm(layout.fd) * self.length
        )
        growth = self.length * math.sqrt(force / self.bending_stiffness)
        if growth <= _SINGLE_SHOOTING_GROWTH:
            return np.array([0, last], dtype=np.int64)
        count = min(_MAX_SEGMENTS, math.ceil(growth / _SEGMENT_GROWTH), last)
        targets = np.linspace(0.0, self.length, count + 1)
        indices = np.searchsorted(layout.nodes, targets).clip(0, last)
        indices[0], indices[-1] = 0, last
        return np.unique(indices).astype(np.int64)

    def _unloaded(self, layout: _Layout) -> _Unknowns:
        bounds = self._segment_bounds(layout)
        count = len(bounds) - 1
        return _Unknowns(bounds, np.tile(np.eye(3).ravel(), (count, 1)), np.zeros((count, 6)))

    def _newton(
        self, unknowns: _Unknowns, layout: _Layout, factor: float
    ) -> tuple[int, int, float, np.ndarray]:
        """Newton from ``unknowns`` (updated in place); returns status, iterations, residual
        and the node states of the last evaluation."""
        spec = self.config.rod
        states = np.empty((len(layout.nodes), 18))
        problem = (
            layout.nodes,
            layout.load_index,
            *layout.loads(factor),
            self._binv,
            self._cinv,
            self.model == "cosserat",
        )
        settings = (self._scale, spec.tolerance, spec.max_iterations, states)
        if len(unknowns.bounds) > 2:
            status, iterations, residual = _native.backend().newton_segments(
                unknowns.bounds, unknowns.rotations, unknowns.wrenches, *problem, *settings
            )
        else:
            status, iterations, residual = _native.backend().newton(
                unknowns.wrenches[0], *problem, *settings
            )
        return int(status), int(iterations), float(residual), states

    def stability(self, states: np.ndarray, layout: _Layout, factor: float = 1.0) -> Stability:
        """Conjugate-point test of the equilibrium whose node states are ``states``.

        Three Jacobi fields start at the free tip with the natural boundary condition and are
        integrated to the clamp. Under conservative loads (world-fixed forces) their rotation
        parts Y and conjugates Z form a Lagrangian frame; a conjugate point (det Y = 0) is an
        eigenvalue -1 of the unitary Cayley matrix Omega = (Y + iZ)(Y - iZ)^-1, and crossings
        are counted from the winding of arg det Omega (exact also for the double crossings of
        an isotropic tube). Other loads are not conservative: an equilibrium then counts as
        stable while det Y(0) keeps the sign it has unloaded (no divergence).

        Parameters
        ----------
        states : ndarray, shape (N+1, 18)
            Node states of an equilibrium.
        layout : _Layout
            Its load layout.
        factor : float
            Load factor the equilibrium was solved for [unitless].
        """
        y_tip = states[-1].copy()  # n(L-), m(L-): no jump is applied at the tip node
        conservative = not (
            np.any(layout.Mw) or np.any(layout.Mb) or np.any(layout.Fb) or np.any(layout.Db)
        )
        # Large benign loads (tension, strong lateral forces) turn the Cayley phase fast; a step
        # over _MAX_PHASE_STEP cannot be read as (no) crossing, so the Jacobi fields are
        # integrated again on a grid refined by 4, 16, 64 before the test gives up.
        for refine in _REFINEMENTS:
            grid = layout if refine == 1 else _refined(layout, refine)
            ys = np.empty((len(grid.nodes), 3, 3))
            zs = np.empty((len(grid.nodes), 3, 3))
            overflowed = _native.backend().jacobi_fields(
                y_tip,
                grid.nodes,
                grid.load_index,
                *grid.loads(factor),
                self._binv,
                self._cinv,
                self.model == "cosserat",
                ys,
                zs,
            )
            if overflowed:  # no test to read
                raise ConvergenceError(
                    "rod stability test: the Jacobi fields overflowed (the loads bend the tube "
                    "further than the shooting grid resolves; more rod.steps or smaller loads)",
                    {"load_fraction": factor, "refinement": refine},
                )
            if not conservative:
                det = float(np.linalg.det(ys[0]))
                return Stability(
                    det > _CRITICAL_MARGIN,
                    0 if det > 0.0 else 1,
                    None,
                    det,
                    "divergence",
                    tuple(complex(value) for value in np.linalg.eigvals(ys[0])),
                )
            # Any positive scale c of Z gives a Lagrangian frame with the same conjugate
            # points; under tension Z dominates Y and Omega's eigenvalues crowd at -1 for
            # c = L / (E I), where the wrapped phase is ill-conditioned. Smaller c move them
            # away; the first well-separated reading (base margin >= 1e-3) is taken.
            readings = []
            for c in _Z_SCALES:
                scale = c * self.length / self.bending_stiffness
                result = cayley_crossings(ys, zs * scale, grid.nodes, resolved_only=True)
                if result is None:  # too coarse at this scale
                    continue
                if result.margin >= 1e-3:
                    return result
                readings.append(result)
            if readings:  # resolved, but close to critical at every scale
                return readings[0]
        # still too coarse: report as not shown stable
        return cayley_crossings(ys, zs * (self.length / self.bending_stiffness), grid.nodes)

    # ------------------------------------------------------------------------------------------

    def solve(
        self,
        loads: Sequence[AnyLoad],
        gravity: bool | None = None,
        warm_start: RodSolution | None = None,
    ) -> RodSolution:
        """Stable static equilibrium under point loads.

        Parameters
        ----------
        loads : sequence of PointLoad or DipoleLoad
            Applied point loads (world- or body-fixed) and magnetic dipoles (torque
            (R m) x B), each at s in (0, L].
        gravity : bool or None
            Add the coil weights and, with ``gravity.tube``, the tube's weight along the body;
            ``None`` follows ``config.gravity.enabled``.
        warm_start : RodSolution or None
            A solution for nearby loads: its base wrench is tried first as the initial guess.

        Returns
        -------
        RodSolution

        Raises
        ------
        ConvergenceError
            If continuation cannot reach the full load on a stable branch, with diagnostics;
            with ``rod.accuracy``, also if the target needs more than ``MAX_ROD_STEPS`` steps.

        Notes
        -----
        With ``rod.accuracy`` (and no ``steps`` given to the model), the steps are chosen per
        solve (:meth:`_solve_to_accuracy`); ``diagnostics`` then has ``rod_steps`` and
        ``error_estimate`` [fraction of L].
        """
        if self.accuracy is not None:
            return self._solve_to_accuracy(loads, gravity, warm_start, self.accuracy)
        return self._solve_fixed(loads, gravity, warm_start)

    def _grid(self, steps: int) -> RodModel:
        """The same rod on ``steps`` fixed RK4 steps (made once per count)."""
        with self._grids_lock:
            model = self._grids.get(steps)
            if model is None:
                model = self._grids[steps] = RodModel(self.config, self.model, steps)
            return model

    def _solve_to_accuracy(
        self,
        loads: Sequence[AnyLoad],
        gravity: bool | None,
        warm_start: RodSolution | None,
        accuracy: float,
    ) -> RodSolution:
        """Solve on N steps and estimate that solution's position error from the same
        equilibrium on 2N steps (Newton from the N-step solution, no continuation, no stability
        test): RK4's error falls as N^-4, so the N-step error is about 16/15 max |p_N - p_2N|
        over the named points and the load points (Richardson). If it exceeds ``accuracy`` L,
        solve again (from the last solution) on the steps the estimate predicts, with a 10 %
        margin. The first N is what the default catheter's largest measured error over Tables
        II and IV (``docs/rod.md``: 1.1e-4 L at 16 steps) predicts for the target."""
        steps = max(8, math.ceil(_ACCURACY_STEPS * (_ACCURACY_AT / accuracy) ** 0.25))
        solution = self._grid(steps)._solve_fixed(loads, gravity, warm_start)
        points: list[str | float] = [*self.config.named_points]
        points += [float(load.s) for load in solution.loads]
        while True:
            if 2 * steps > MAX_ROD_STEPS:
                raise ConvergenceError(
                    f"rod equilibrium: rod.accuracy = {accuracy:g} L needs more than "
                    f"{MAX_ROD_STEPS // 2} RK4 steps",
                    {"rod_steps": steps, "accuracy": accuracy},
                )
            finer = self._grid(2 * steps)._refined(solution, loads, gravity)
            difference = max(
                float(np.linalg.norm(solution.position(at) - finer.position(at))) for at in points
            )
            estimate = 16.0 / 15.0 * difference / self.length
            if estimate <= accuracy:
                solution.diagnostics.update({"rod_steps": steps, "error_estimate": estimate})
                return solution
            steps = math.ceil(1.1 * steps * (estimate / accuracy) ** 0.25)
            solution = self._grid(steps)._solve_fixed(loads, gravity, solution)

    def _refined(
        self, solution: RodSolution, loads: Sequence[AnyLoad], gravity: bool | None
    ) -> RodSolution:
        """The equilibrium of ``solution`` (solved on other steps for ``loads`` and ``gravity``)
        on this model's steps: Newton from it, falling back to a full solve if Newton does not
        converge there. Its stability is ``solution``'s (the two differ by the discretisation
        error only)."""
        layout = self._layout(solution.loads, solution.distributed)
        unknowns = self._unknowns_from(solution, layout)
        status, _, _, states = self._newton(unknowns, layout, 1.0)
        if status != 0:
            return self._solve_fixed(loads, gravity, solution)
        return self._solution(solution.loads, layout, states, solution.stability, {})

    def _unknowns_from(self, solution: RodSolution, layout: _Layout) -> _Unknowns:
        """Shooting unknowns for ``layout`` read from a solution (of nearby loads or on other
        steps): its states at the segment starts and its base wrench."""
        bounds = self._segment_bounds(layout)
        starts = np.array([solution.state(float(layout.nodes[b])) for b in bounds[:-1]])
        starts[0, 12:18] = -solution.base_wrench
        return _Unknowns.from_states(bounds, starts)

    def _solve_fixed(
        self,
        loads: Sequence[AnyLoad],
        gravity: bool | None,
        warm_start: RodSolution | None,
    ) -> RodSolution:
        """:meth:`solve` on this model's fixed steps."""
        with_gravity = self.config.gravity.enabled if gravity is None else gravity
        all_loads = tuple(loads)
        distributed = tube_weight(self.config, force_enabled=True) if with_gravity else None
        if with_gravity:
            all_loads += gravity_loads(self.config, force_enabled=True)
        layout = self._layout(all_loads, distributed)
        spec = self.config.rod
        bounded = _may_branch(layout)

        unloaded = self._unloaded(layout)
        if warm_start is not None:
            warm = self._unknowns_from(warm_start, layout)
            status, iterations, residual, warm_states = self._newton(warm, layout, 1.0)
            near = not bounded or (
                _max_rotation_change(
                    warm_states, np.array([warm_start.rotation(x) for x in layout.nodes])
                )
                <= _MAX_STEP_ROTATION
            )
            if status == 0 and near:
                warm_stability = self.stability(warm_states, layout)
                if warm_stability.stable and not _passes_zero(warm_start.stability, warm_stability):
                    return self._solution(
                        all_loads,
                        layout,
                        warm_states,
                        warm_stability,
                        {
                            "continuation_steps": 1,
                            "newton_iterations": iterations,
                            "residual": residual,
                            "warm_start": True,
                            "segments": len(unloaded.bounds) - 1,
                        },
                    )

        lam = 0.0
        unknowns = unloaded
        # cross-section rotations of the last accepted state (the unloaded tube: identity)
        reference = np.broadcast_to(np.eye(3), (len(layout.nodes), 3, 3))
        previous: tuple[float, _Unknowns] | None = None
        dlam = 1.0
        steps = 0
        total_iterations = 0
        last_failure = "none"
        last_residual = 0.0
        stab: Stability | None = None
        path_stability = _UNLOADED  # of the last accepted equilibrium (the unloaded tube first)
        states = np.empty((0, 18))
        while lam < 1.0:
            if steps >= spec.max_continuation_steps:
                raise ConvergenceError(
                    "rod equilibrium: continuation step limit reached",
                    _failure(lam, steps, last_failure, last_residual, stab),
                )
            steps += 1
            target = min(1.0, lam + dlam)
            if previous is None:
                guess = unknowns.copy()
            else:
                lam_prev, unknowns_prev = previous
                guess = unknowns.extrapolated(unknowns_prev, (target - lam) / (lam - lam_prev))
            status, iterations, residual, trial_states = self._newton(guess, layout, target)
            total_iterations += iterations
            accepted = False
            change = (
                _max_rotation_change(trial_states, reference)
                if status == 0 and bounded
                else (0.0 if status == 0 else np.inf)
            )
            if status == 0 and change > _MAX_STEP_ROTATION:
                # a step this long may have left the loading path for a remote branch
                last_failure = (
                    f"step to load fraction {target:.6g} turned a cross-section by "
                    f"{change:.3g} rad (> {_MAX_STEP_ROTATION})"
                )
            elif status == 0:
                trial_stab = self.stability(trial_states, layout, target)
                if trial_stab.stable and _passes_zero(path_stability, trial_stab):
                    last_failure = (
                        f"an eigenvalue of Y(0) moved close to zero in the step to load "
                        f"fraction {target:.6g} (it could have passed it: a divergence)"
                    )
                elif trial_stab.stable:
                    accepted = True
                    previous = (lam, unknowns)
                    lam, unknowns = target, guess
                    states, stab = trial_states, trial_stab
                    path_stability = trial_stab
                    reference = _rotations(trial_states)
                    # next step: double, but aim at ~0.8 of the rotation bound (rotations grow
                    # about in proportion to the load step)
                    aim = 0.8 * _MAX_STEP_ROTATION / max(change, 1e-12)
                    dlam = min(2.0 * dlam, aim * dlam, 1.0)
                else:
                    last_failure = (
                        f"unstable equilibrium at load fraction {target:.6g} "
                        f"({trial_stab.conjugate_points} conjugate point(s))"
                    )
            else:
                last_failure = f"Newton {_NEWTON_STATUS[status]} at load fraction {target:.6g}"
            last_residual = residual
            if not accepted:
                if status == 0 and math.isfinite(change) and change > _MAX_STEP_ROTATION:
                    # too long a step: shorten it to aim at ~0.8 of the bound at once
                    dlam *= min(0.5, max(0.05, 0.8 * _MAX_STEP_ROTATION / change))
                else:
                    dlam *= 0.5
                if dlam < 1e-9:
                    message = "rod equilibrium: no stable solution reached by continuation"
                    if stab is not None and stab.margin < _FOLD_MARGIN:
                        message += (
                            f"; the stable branch ends near load fraction {lam:.6g} (a fold: "
                            "beyond it the tube snaps through to a remote equilibrium)"
                        )
                    raise ConvergenceError(
                        message, _failure(lam, steps, last_failure, last_residual, stab)
                    )
        if stab is None:  # no load at all: lam starts below 1, so this cannot happen
            raise ConvergenceError("rod equilibrium: continuation made no step")
        return self._solution(
            all_loads,
            layout,
            states,
            stab,
            {
                "continuation_steps": steps,
                "newton_iterations": total_iterations,
                "residual": last_residual,
                "warm_start": False,
                "segments": len(unloaded.bounds) - 1,
            },
        )

    def _solution(
        self,
        loads: tuple[AnyLoad, ...],
        layout: _Layout,
        states: np.ndarray,
        stab: Stability,
        diagnostics: dict[str, object],
    ) -> RodSolution:
        return RodSolution(
            config=self.config,
            loads=loads,
            nodes=layout.nodes,
            states=states,
            stability=stab,
            diagnostics=diagnostics,
            distributed=layout.fd,
            _model=self.model,
            _binv=self._binv,
            _cinv=self._cinv,
        )

    def solve_many(self, cases: Sequence[Sequence[PointLoad]]) -> list[RodSolution]:
        """Solve many load cases, each independently from the unloaded state.

        Parameters
        ----------
        cases : sequence of sequences of PointLoad
            Load cases.
        """
        return [self.solve(case) for case in cases]


def _may_branch(layout: _Layout) -> bool:
    """Whether the loads can have stable equilibria off the loading path: a world force with a
    compressive (-z) component, a follower force, or a coil dipole (which can flip against the
    field). Steps are then limited to :data:`_MAX_STEP_ROTATION`; moments, tension and forces
    across the base axis alone solve in one step as before (the tip-moment arc and the
    perpendicular-load elastica have one stable solution)."""
    return bool(
        np.any(layout.Fw[:, 2] < 0.0)
        or layout.fd[2] < 0.0
        or np.any(layout.Fb)
        or np.any(layout.Db)
    )


# A last accepted equilibrium with a stability margin below this (1 unloaded, for both criteria)
# when continuation stops marks the end of the stable branch: a fold.
_FOLD_MARGIN = 1e-2


def _failure(
    lam: float, steps: int, last_failure: str, residual: float, stab: Stability | None
) -> dict[str, object]:
    """Diagnostics of a failed continuation; ``last_margin`` is the stability margin of the
    last accepted equilibrium (small near a fold)."""
    return {
        "load_fraction": lam,
        "steps": steps,
        "last_failure": last_failure,
        "residual": residual,
        "last_margin": None if stab is None else stab.margin,
    }


_UNLOADED = Stability(True, 0, None, 1.0, "divergence", (1.0, 1.0, 1.0))


def _passes_zero(before: Stability, after: Stability) -> bool:
    """Whether a step between two divergence-tested equilibria may have passed an eigenvalue
    of Y(0) through zero (an adjacent equilibrium on the way: a divergence).

    det Y(0) > 0 at both ends misses two eigenvalues passing zero together, and an isotropic
    tube buckles with a double root: under a coil torque with 3.5 P_E compression, a step
    along the straight branch beyond buckling ended at det Y(0) = 0.87, eigenvalues 0.96 and
    -0.91 +- 0.26i, two real ones having passed zero and met. Counting eigenvalues on either
    side cannot tell that from a complex pair crossing the imaginary axis (no adjacent
    equilibrium), so each eigenvalue's move is looked at: matched to minimise the total move,
    a move whose straight segment passes closer to zero than a quarter of its length might
    have gone through zero, and the continuation halves the step. A segment through zero always
    counts, so no step can pass it, and near zero (an imperfect bifurcation, a fold) steps
    shrink geometrically; moves far from zero, as under moments alone, are not limited.
    Energy-tested equilibria (no eigenvalues) never count.
    """
    if not before.eigenvalues or not after.eigenvalues:
        return False
    old = np.array(before.eigenvalues)
    new = min(
        (np.array(after.eigenvalues)[list(order)] for order in itertools.permutations(range(3))),
        key=lambda values: float(np.abs(values - old).sum()),
    )
    move = new - old
    length = np.abs(move)
    # closest point of the segment old + t move, t in [0, 1], to zero
    t = np.clip(-(old * move.conjugate()).real / np.maximum(length**2, 1e-300), 0.0, 1.0)
    distance = np.abs(old + t * move)
    return bool(np.any(distance < 0.25 * length))


def _rotations(states: np.ndarray) -> np.ndarray:
    """Cross-section rotations R (N+1, 3, 3) of node states (as :meth:`RodSolution.rotation`
    reads them, before the polar correction)."""
    return states[:, 3:12].reshape(-1, 3, 3)


def _max_rotation_change(states: np.ndarray, rotations: np.ndarray) -> float:
    """Largest rotation angle between the cross-sections of ``states`` and ``rotations``
    (N+1, 3, 3) over the nodes [rad]."""
    trace = np.einsum("nij,nij->n", _rotations(states), rotations)
    return float(np.arccos(np.clip(0.5 * (trace - 1.0), -1.0, 1.0)).max())


def _refined(layout: _Layout, factor: int) -> _Layout:
    """The layout on a grid with every step split into ``factor`` (loads at the same nodes)."""
    nodes = layout.nodes
    fine = np.concatenate(
        [np.linspace(a, b, factor + 1)[:-1] for a, b in itertools.pairwise(nodes)] + [nodes[-1:]]
    )
    load_index = np.full(len(fine), -1, dtype=np.int64)
    load_index[::factor] = layout.load_index
    return dataclasses.replace(layout, nodes=fine, load_index=load_index)


@overload
def cayley_crossings(
    ys: np.ndarray, zs: np.ndarray, nodes: np.ndarray, resolved_only: Literal[False] = ...
) -> Stability: ...


@overload
def cayley_crossings(
    ys: np.ndarray, zs: np.ndarray, nodes: np.ndarray, resolved_only: bool
) -> Stability | None: ...


def cayley_crossings(
    ys: np.ndarray, zs: np.ndarray, nodes: np.ndarray, resolved_only: bool = False
) -> Stability | None:
    """Count conjugate points of a Lagrangian frame (Y, Z) sampled at nodes.

    Parameters
    ----------
    ys, zs : ndarray, shape (N+1, 3, 3)
        Frame at each node, node index increasing with arc length, Z dimensionless; the frame
        is (I, 0) at the last node (the free end).
    nodes : ndarray, shape (N+1,)
        Arc lengths of the nodes [m].

    Returns
    -------
    Stability
        Conjugate points are where an eigenvalue of Omega = (Y + iZ)(Y - iZ)^-1 passes -1.
        Each such passage moves the wrapped sum of the eigenphases by 2 pi against the
        continuous (unwrapped) arg det Omega, always in the same sense (Legendre condition
        E I > 0), so their number is |unwrapped - wrapped| / (2 pi) at the base.
    """
    phase, max_step = _native.backend().cayley_phase(ys, zs, 1.0)

    def wrapped_at(k: int) -> tuple[float, float]:
        omega = np.linalg.solve((ys[k] - 1j * zs[k]).T, (ys[k] + 1j * zs[k]).T).T
        eig = np.linalg.eigvals(omega)
        return float(np.angle(eig).sum()), float(np.min(np.abs(eig + 1.0)))

    unresolved = not max_step <= _MAX_PHASE_STEP  # also inf: Y + iZ singular at a node
    if unresolved and resolved_only:
        return None  # the caller refines the grid
    if not np.isfinite(phase[0]):  # a singular frame: no crossing count to read
        return Stability(False, 1, None, 0.0)
    wrapped, margin = wrapped_at(0)
    total = round(abs(phase[0] - wrapped) / (2.0 * np.pi))
    if unresolved:
        # too coarse to count reliably: report as not shown stable
        return Stability(False, max(total, 1), None, margin)
    first = None
    if total > 0:
        for k in range(len(nodes) - 1, -1, -1):
            if round(abs(phase[k] - wrapped_at(k)[0]) / (2.0 * np.pi)) > 0:
                first = float(nodes[k])
                break
    return Stability(total == 0 and margin > _CRITICAL_MARGIN, total, first, margin)
