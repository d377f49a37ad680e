r"""``finite-axial-drag``: explicit FEM-LD step with finite axial drag (Appendix A).

For an extensible model whose bath has ``xi_axial > 0`` every DOF has drag, so the full
friction matrix ``C`` (transverse Hermite part ``xi int N^T N``, axial part
``xi_axial int psi^T psi``) is non-singular and both ``u`` and ``w`` take the explicit step

.. math:: q^{j+1} = q^j + \Delta t\, C^{-1}\big(f - \nabla U(q^j) + S z^j/\sqrt{\Delta t}\big),

with the random load including an axial part of variance ``2 xi_axial kT / (dx dt)`` per element
(``noise: element``) or the consistent covariance ``2 kT C / dt``.

Order: weak order 1.  Stability: ``dt < 2 / lambda_max(C^-1 K_t)`` at the initial state; the
axial modes contribute ``lambda ~ 4 EA / (xi_axial dx^2)``, so the limit shrinks with
``xi_axial / EA`` and the step is only practical for moderate ``EA / xi_axial``.
"""

from __future__ import annotations

from typing import ClassVar

from .. import registry
from ..errors import ModelError
from .euler_maruyama import EulerMaruyama

__all__ = ["FiniteAxialDrag"]


@registry.integrators.register("finite-axial-drag")
class FiniteAxialDrag(EulerMaruyama):
    """Explicit step of axial and transverse DOFs with finite axial drag (Appendix A)."""

    name: ClassVar[str] = "finite-axial-drag"

    @classmethod
    def dt_variants(cls, model):
        """Listed by ``femld validate`` only where it applies (axial drag given)."""
        bath = model.bath
        return [(cls.name, {})] if bath is not None and bath.xi_axial > 0 else []

    def __init__(self, model, dt: float, **options):
        if model.linear:
            raise ModelError(
                "integrator finite-axial-drag needs an extensible model: give material.EA"
            )
        if model.bath is None or model.bath.xi_axial <= 0.0:
            raise ModelError(
                "integrator finite-axial-drag needs model.bath.xi_axial > 0 (axial drag); with "
                "xi_axial = 0 use euler-maruyama, the paper's fast-axial scheme"
            )
        super().__init__(model, dt, **options)
