"""Coil currents given by users: as a mapping of coil set to its three currents, or as one
vector (x, y, z of each coil set in configuration order), validated against the limits. Shared
by :class:`catheter_prbm.actuation.Catheter` and :class:`catheter_prbm.mujoco.CoilDrive`;
NumPy only."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from .errors import ConfigError

AXES = "xyz"


def real_numbers(value: object) -> np.ndarray | None:
    """``value`` as a float array if it holds real numbers (not text, complex, bool or
    objects), else None."""
    if isinstance(value, (str, bytes)):
        return None
    raw = np.asarray(value)
    return raw.astype(float) if raw.dtype.kind in "fiu" else None


def current_vector(currents: object, coils: Sequence[str], limits: np.ndarray) -> np.ndarray:
    """Currents as one vector (3 per coil set, in ``coils`` order) [A], validated.

    Parameters
    ----------
    currents : mapping of coil set name to 3 floats, or array (3 n_coils,), or None
        [A]; unnamed sets (and None) carry none.
    coils : sequence of str
        The coil sets' names, in order.
    limits : ndarray, shape (3 n_coils,)
        Largest current magnitude of each coil [A].

    Raises
    ------
    ConfigError
        Unknown coil set, not three finite real numbers, or beyond the limit.
    """
    width = 3 * len(coils)
    if currents is not None and not isinstance(currents, Mapping):
        # one vector (3 per coil set, config order): the fast path for control loops
        vector = real_numbers(currents)
        if vector is None:
            raise ConfigError(
                f"currents = {currents!r}: expected a mapping of coil set to 3 currents or "
                f"{width} real numbers [A] (complex, text or objects are not)"
            )
        if vector.shape != (width,):
            raise ConfigError(
                f"currents: array of shape {vector.shape}: expected ({width},)"
                " (x, y, z of each coil set in config order) [A]"
            )
        return check_limits(vector, coils, limits)
    vector = np.zeros(width)
    if not currents:
        return vector
    index = {name: c for c, name in enumerate(coils)}
    for name, values in currents.items():
        c = index.get(name)
        if c is None:
            raise ConfigError(
                f"currents: unknown coil set {name!r}; expected one of {', '.join(coils)}"
            )
        triple = real_numbers(values)
        if triple is None or triple.size != 3:
            raise ConfigError(
                f"currents[{name!r}] = {values!r}: expected 3 real numbers (x, y, z coils) [A]"
            )
        vector[3 * c : 3 * c + 3] = triple.reshape(3)
    return check_limits(vector, coils, limits)


def check_limits(vector: np.ndarray, coils: Sequence[str], limits: np.ndarray) -> np.ndarray:
    """``vector`` if every current is finite and within its limit, else a ConfigError naming
    the coil."""
    bad = ~np.isfinite(vector) | (np.abs(vector) > limits * (1 + 1e-12))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        name, axis, value = coils[i // 3], AXES[i % 3], float(vector[i])
        label = f"currents[{name!r}][{axis}] = {value!r}"
        if not math.isfinite(value):
            raise ConfigError(f"{label}: expected a finite current [A]")
        raise ConfigError(f"{label}: beyond the limit {limits[i]:g} A of coil set {name}")
    return vector
