"""Every error type femld raises on purpose, and the one formatter of pydantic validation
errors.

This is the bottom layer: it imports nothing from femld, so that the scene, the model, the
assembly, the solvers, the integrators and the command line can all raise and catch the same
types without importing each other.  The types are re-exported from the modules that first
defined them (``femld.scene.SceneError``, ``femld.model.ModelError``,
``femld.static.ConvergenceError``, ``femld.integrators.base.StabilityError``), so old imports
keep working.
"""

from __future__ import annotations

import re

__all__ = [
    "SceneError",
    "ModelError",
    "StabilityError",
    "ConvergenceError",
    "RunWarning",
    "format_validation_error",
]


class SceneError(ValueError):
    """A scene that is valid field by field but cannot be simulated (names the cause and fix)."""


class ModelError(SceneError):
    """The scene is well formed but describes a model that cannot be simulated."""


class StabilityError(ModelError):
    """The requested time step is above the integrator's stability limit."""


class ConvergenceError(RuntimeError):
    """Newton's method did not reach the requested tolerance."""


class RunWarning(str):
    """A caution about a run's results: its text (a ``str``, as the summary stores it) with a
    stable ``code`` that callers match instead of the wording.

    ``known_at`` is ``"start"`` for what the set-up knows (time scales, a biased estimator) and
    ``"end"`` for what only the samples show (low acceptance, chains that have not mixed).
    """

    code: str
    known_at: str

    #: the codes femld emits, and when each is known
    CODES = {
        "zero-variance-biased": "start",
        "short-run": "start",
        "short-burn-in": "start",
        "not-mixed": "end",
        "low-acceptance": "end",
    }

    def __new__(cls, code: str, text: str) -> RunWarning:
        if code not in cls.CODES:
            raise ValueError(f"unknown warning code {code!r}; known: {sorted(cls.CODES)}")
        obj = super().__new__(cls, text)
        obj.code = code
        obj.known_at = cls.CODES[code]
        return obj

    def __reduce__(self):  # pickles (Dask workers, process pools) keep the code
        return (RunWarning, (self.code, str(self)))


_HINTS = {
    "greater_than": "give a positive value",
    "greater_than_equal": "give a value >= the bound",
    "missing": "add this key",
    "extra_forbidden": "remove it or check its spelling",
    "literal_error": "use one of the listed values",
    "union_tag_invalid": "use one of the listed types",
    "int_parsing": "give an integer",
    "float_parsing": "give a number",
    "finite_number": "give a finite number; .inf and .nan are not accepted",
    "too_short": "give more entries",
}


_SUBFIELD = re.compile(r"^(filaments|bath|drag|supports|loads)\b[\[.\s]")


def _path(loc) -> str:
    """A pydantic error location in the notation of femld's own messages:
    ``model.filaments[0].material.EI`` (an index in brackets, not ``filaments.0``)."""
    out = ""
    for p in loc:
        if isinstance(p, int):
            out += f"[{p}]"
        elif not str(p).startswith("function-"):
            out += f".{p}" if out else str(p)
    return out


def format_validation_error(err) -> str:
    """One readable paragraph per pydantic error: ``field.path: message (fix)``."""
    parts = []
    for e in err.errors():
        loc = _path(e["loc"])
        msg = e["msg"].removeprefix("Value error, ")
        hint = _HINTS.get(e["type"])
        # a message that starts with the field below ``loc`` continues its path
        sep = "." if loc and _SUBFIELD.match(msg) else ": "
        parts.append(f"{loc or 'scene'}{sep}{msg}" + (f" ({hint})" if hint else ""))
    return "invalid scene: " + "; ".join(parts)
