"""Exceptions raised by catheter-prbm.

Every error a user can cause derives from :class:`CatheterPrbmError`; the command-line interface
prints such errors as one line and exits non-zero, without a traceback.
"""

from __future__ import annotations


class CatheterPrbmError(Exception):
    """Base class of every error this package raises on purpose."""


class ConfigError(CatheterPrbmError, ValueError):
    """A configuration field or a load has a value outside what is accepted.

    The message names the field, the value and what was expected.
    """


class CatheterPrbmDeprecationWarning(DeprecationWarning):
    """A name or argument that still works in this release and is removed in the next; the
    message names what replaces it."""


class ConvergenceError(CatheterPrbmError, RuntimeError):
    """A solver did not reach a (stable) solution.

    Parameters
    ----------
    message : str
        What failed.
    diagnostics : dict
        Solver state at failure (iterations, residual norm, load fraction reached, ...).
    """

    def __init__(self, message: str, diagnostics: dict[str, object] | None = None) -> None:
        self.diagnostics: dict[str, object] = dict(diagnostics or {})
        details = ", ".join(f"{key}={_short(value)}" for key, value in self.diagnostics.items())
        super().__init__(f"{message} ({details})" if details else message)


def _short(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.3g}"
    return str(value)
