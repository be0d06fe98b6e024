"""Workspace of a catheter design: where the tip can go within the coils' current limits.

The reachable set is the image of the box of allowed currents (every coil of every coil set
within its ``max_current``) under the PRBM's equilibrium map. :func:`workspace` samples that box
(its 2^(3 n_coils) corners, points on its faces, where the extremes of the tip's range lie for
a map this smooth, and points inside), solves every sample at once with
:meth:`~catheter_prbm.actuation.Catheter.solve_batch`, and reports the figures a designer asks
for:

- ``max_bend_angle`` [rad]: the largest angle between the tip's tangent and the base axis;
- ``lateral_reach`` [m]: the largest distance of the tip from the base axis;
- ``volume`` [m^3]: the convex hull's volume of the reached tip positions (scipy's Qhull);
- ``deflection_per_ampere`` [m/A]: at the straight pose, the largest tip speed per ampere of
  any single coil (the column norms of the actuation Jacobian), and per coil set;
- ``lateral_stiffness`` [N/m]: at the straight pose, a small lateral tip force over the tip's
  displacement along it;
- ``rod_error_rms``, ``rod_error_max`` [m]: the PRBM's tip against the rod's (the reference
  model) on a subsample of the workspace that includes the extremes.

The package's frame throughout (tube along +z from the base at the origin). Gravity, when
configured, acts as in :meth:`Catheter.solve`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .actuation import Catheter
from .config import MAX_SEED, _integer
from .errors import ConfigError, ConvergenceError
from .loads import PointLoad

DEFAULT_SAMPLES = 4000
DEFAULT_ROD_SAMPLES = 12
# Lateral test force for the stiffness, as a multiple of E I / L^2 [unitless]: the tip moves
# ~3e-5 L, where the response is linear to ~1e-9 relative.
_PROBE_FORCE = 1e-4
_MAX_SAMPLES = 10**6


@dataclass(frozen=True)
class Workspace:
    """The sampled workspace of one design (:func:`workspace`).

    Attributes
    ----------
    currents : ndarray, shape (N, 3 n_coils)
        The sampled currents [A] (x, y, z of each coil set, config order).
    tips : ndarray, shape (N, 3)
        Tip positions [m] (NaN where no stable equilibrium was found).
    directions : ndarray, shape (N, 3)
        Unit tip tangents [unitless].
    converged : ndarray of bool, shape (N,)
    figures : dict of str to float
        See the module (SI units); also ``samples``, ``converged``, ``rod_samples``.
    per_coil_set : dict of str to float
        ``deflection_per_ampere`` of each coil set's most effective coil [m/A].
    rod_cases : ndarray, shape (M,)
        Indices of the samples compared with the rod.
    rod_errors : ndarray, shape (M,)
        |PRBM tip - rod tip| there [m].
    """

    currents: np.ndarray
    tips: np.ndarray
    directions: np.ndarray
    converged: np.ndarray
    figures: dict[str, float]
    per_coil_set: dict[str, float]
    rod_cases: np.ndarray = field(repr=False)
    rod_errors: np.ndarray = field(repr=False)

    def extreme(self, figure: str) -> int:
        """Index of the sample at the extreme of ``"lateral_reach"`` or ``"max_bend_angle"``."""
        return _extreme(figure, self.tips, self.directions, self.converged)


def _extreme(figure: str, tips: np.ndarray, directions: np.ndarray, converged: np.ndarray) -> int:
    if figure == "lateral_reach":
        values = np.hypot(tips[:, 0], tips[:, 1])
    elif figure == "max_bend_angle":
        values = np.arccos(np.clip(directions[:, 2], -1.0, 1.0))
    else:
        raise ConfigError(f"figure = {figure!r}: expected lateral_reach or max_bend_angle")
    return int(np.nanargmax(np.where(converged, values, np.nan)))


def current_samples(limits: np.ndarray, samples: int, seed: int = 0) -> np.ndarray:
    """Currents sampling the box ``|I_c| <= limits_c``, shape (samples, len(limits)) [A].

    Up to a third of them are the box's corners (all of them when the budget allows), then
    points on its faces (one coil at +-its limit, the others uniform), then uniform points
    inside, in equal shares; seeded, so the same call gives the same samples.
    """
    limits = np.asarray(limits, dtype=float)
    width = len(limits)
    rng = np.random.default_rng(seed)
    corners = np.array(np.meshgrid(*[[-1.0, 1.0]] * width, indexing="ij")).reshape(width, -1).T
    if len(corners) > samples // 3:
        corners = corners[rng.choice(len(corners), samples // 3, replace=False)]
    rest = samples - len(corners)
    faces = rng.uniform(-1.0, 1.0, (rest // 2, width))
    which = rng.integers(0, width, len(faces))
    faces[np.arange(len(faces)), which] = rng.choice([-1.0, 1.0], len(faces))
    inside = rng.uniform(-1.0, 1.0, (rest - len(faces), width))
    return np.vstack([corners, faces, inside]) * limits


def workspace(
    catheter: Catheter,
    samples: int = DEFAULT_SAMPLES,
    rod_samples: int = DEFAULT_ROD_SAMPLES,
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
) -> Workspace:
    """Sample the workspace of ``catheter`` within its coils' current limits.

    Parameters
    ----------
    catheter : Catheter
        The design (``model="prbm"``); its configuration gives the limits and the field.
    samples : int
        Current vectors to solve, >= 10 (default 4000).
    rod_samples : int
        Of those, how many to solve with the rod too for the PRBM's error, >= 0 (default 12;
        the extremes of reach and bend first).
    seed : int
        Seed of the sampling, 0 .. 2**32 - 1.
    progress : callable of str, optional
        Receives a line before each phase (the rod comparison takes seconds).

    Raises
    ------
    ConfigError
        Bad ``samples``, ``rod_samples`` or ``seed``, or a catheter that is not a PRBM.
    ConvergenceError
        Fewer than half of the samples reached a stable equilibrium.
    """
    if catheter.model != "prbm":
        raise ConfigError("workspace: needs a PRBM catheter (model = 'prbm')")
    samples = _count("samples", samples, 10, _MAX_SAMPLES)
    rod_samples = _count("rod_samples", rod_samples, 0, samples)
    seed = _count("seed", seed, 0, MAX_SEED)
    say = progress or (lambda _line: None)
    config = catheter.config
    limits = np.repeat([coil.max_current for coil in config.coils], 3)
    currents = current_samples(limits, samples, seed)
    say(f"solving {samples} current samples (PRBM, batched)")
    batch = catheter.solve_batch(currents, on_failure="mask")
    converged = batch.converged
    if converged.sum() < 0.5 * samples:
        raise ConvergenceError(
            "workspace: fewer than half of the current samples have a stable equilibrium",
            {"samples": samples, "converged": int(converged.sum())},
        )
    tips = batch.tip_position
    directions = batch.rotations[:, batch.points.index("tip"), :, 2]
    reached = tips[converged]
    radial = np.hypot(reached[:, 0], reached[:, 1])
    bend = np.arccos(np.clip(directions[converged, 2], -1.0, 1.0))
    from scipy.spatial import ConvexHull, QhullError

    try:
        volume = float(ConvexHull(reached).volume)
    except QhullError:  # a flat set (one coil axis only, a planar design): no volume
        volume = 0.0
    straight = catheter.solve()
    jacobian = catheter.actuation_jacobian(straight)[:3]
    column_norms = np.linalg.norm(jacobian, axis=0)
    per_coil_set = {
        name: float(column_norms[3 * c : 3 * c + 3].max()) for c, name in enumerate(catheter.coils)
    }
    stiffness = _lateral_stiffness(catheter, straight)
    cases = _rod_cases(tips, directions, converged, rod_samples, seed)
    errors = np.zeros(len(cases))
    if len(cases):
        say(f"comparing {len(cases)} samples with the rod")
        rod = Catheter(config, model="rod")
        for i, case in enumerate(cases):
            errors[i] = np.linalg.norm(rod.solve(currents[case]).tip_position - tips[case])
    figures = {
        "samples": float(samples),
        "converged": float(converged.sum()),
        "max_bend_angle": float(bend.max()),
        "lateral_reach": float(radial.max()),
        "volume": volume,
        "deflection_per_ampere": float(column_norms.max()),
        "lateral_stiffness": stiffness,
        "rod_samples": float(len(cases)),
        "rod_error_rms": float(math.sqrt(np.mean(errors**2))) if len(cases) else math.nan,
        "rod_error_max": float(errors.max()) if len(cases) else math.nan,
    }
    return Workspace(
        currents=currents,
        tips=tips,
        directions=directions,
        converged=converged,
        figures=figures,
        per_coil_set=per_coil_set,
        rod_cases=cases,
        rod_errors=errors,
    )


def _lateral_stiffness(catheter: Catheter, straight: Any) -> float:
    """Tip force over tip displacement along it at the unactuated pose [N/m] (the mean of the
    x and y directions)."""
    config = catheter.config
    force = _PROBE_FORCE * config.tube.bending_stiffness / config.tube.length**2
    values = []
    for axis in (0, 1):
        vector = np.zeros(3)
        vector[axis] = force
        loaded = catheter.solve(loads=[PointLoad.at(config, "tip", force=vector)])
        values.append(force / (loaded.tip_position[axis] - straight.tip_position[axis]))
    return float(np.mean(values))


def _rod_cases(
    tips: np.ndarray, directions: np.ndarray, converged: np.ndarray, count: int, seed: int
) -> np.ndarray:
    """The samples compared with the rod: the extremes of reach and bend, then random ones."""
    if count == 0:
        return np.zeros(0, dtype=int)
    chosen = [
        _extreme(figure, tips, directions, converged)
        for figure in ("lateral_reach", "max_bend_angle")
    ][:count]
    pool = np.setdiff1d(np.flatnonzero(converged), chosen)
    rng = np.random.default_rng([seed, 1])  # a stream apart from the sampling's
    extra = rng.choice(pool, min(count - len(set(chosen)), len(pool)), replace=False)
    return np.array(sorted(set(chosen)) + sorted(extra.tolist()), dtype=int)


def _count(name: str, value: Any, low: int, high: int) -> int:
    """``value`` if an integer (NumPy's too) in [low, high], else the configuration's error."""
    return _integer(name, int(value) if isinstance(value, np.integer) else value, low, high)
