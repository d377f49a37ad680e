r"""``beam2d-twistbend``: planar beam whose bending rigidity includes twist-bend coupling.

F-actin couples bending to twist.  The elastic energy per length of the filament is Eq. 20 of
De la Cruz et al. (2010)

.. math::
    \frac{2U}{k_BT} = L_B\,\kappa_1^2 + L_T\,\kappa_3^2 + 2 L_{TB}\,\kappa_1\kappa_3 ,

where :math:`\kappa_1` is the bending curvature about the material axis ``d1``,
:math:`\kappa_3` the twist rate, and the rigidities are ``EI = kT L_B``, ``GJ = kT L_T`` and
``g = kT L_TB``.  These are the scene's ``material.EI``, ``material.GJ`` and
``material.twist_bend``, all in units of energy x length.  For F-ATP-actin,
``L_B ~ 12 um``, ``L_T ~ 1.4 um`` and ``L_TB ~ 0.4 um`` (:mod:`femld.materials`).  The energy is
positive definite when ``g^2 < EI GJ``, which :class:`femld.scene.Material` checks.

**The 2D reduction.**  A planar filament bends about the out-of-plane axis, which this element
takes as ``d1``.  The energy completes to a square,

.. math::
    U = \tfrac12\big(EI - g^2/GJ\big)\kappa_1^2
        + \tfrac12 GJ\big(\kappa_3 + g\kappa_1/GJ\big)^2 ,

so the element keeps only the deflection and uses one effective bending rigidity.  The element
option ``twist`` picks it:

``free`` (default)
    the twist relaxes, ``kappa_3 = -g kappa_1 / GJ`` at every point, and
    ``EI_eff = EI - g^2/GJ = kT (L_B - L_TB^2/L_T)``.
``locked``
    crosslinks or supports hold ``kappa_3 = 0``, and the rigidity is the bare ``EI = kT L_B``.

For F-ATP-actin the locked/free ratio is ``L_B / (L_B - L_TB^2/L_T) = 12/11.886 ~ 1.0096``.  This
is the paper's Fig. 10 comparison of ``EI/(kT L) = 100`` with 101.

**Where the reduction is exact.**  With ``twist: free``, minimising the energy pointwise over
``kappa_3`` is exact for any curvature profile, provided the twist angle is not held anywhere
along the filament: it is then free to take any rate ``kappa_3(x)``.  For the same reason the
thermal statistics of the deflection are exact too.  Integrating the Gaussian twist out leaves
a bending energy with ``EI_eff`` exactly, since the twist part is independent of
``kappa_1`` after the shift.  When the twist angle is held at both ends of a span (for example
by crosslinks that lock rotation), the twist must integrate to zero over the span, and the
relaxed twist rate is ``kappa_3 = -g (kappa_1 - <kappa_1>)/GJ``.  The span is then locked for
its mean curvature and relaxed for the variation about it.  Under uniform curvature such a
span is exactly ``twist: locked``, and in general it lies between ``locked`` and ``free``.
``beam3d-twistbend`` models the twist explicitly.

**What it neglects.**  The element leaves out:

* out-of-plane bending, since the curvature is taken about the out-of-plane ``d1``;
* the winding of the material frame with the actin helix, as ``d1`` does not rotate along the
  filament (as in Eq. 20);
* twist dynamics, because the twist is taken to relax instantly, the fast limit;
* partial twist constraints, which lie between the ``free`` and ``locked`` limits.

Everything else (``EA``, the ``membrane`` option and the frame options) is that of ``beam2d``.
Units: ``EI``, ``GJ`` and ``twist_bend`` in energy x length, ``EA`` in force.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from .. import registry
from .beam2d import Beam2D

__all__ = ["Beam2DTwistBend", "effective_rigidity", "twist_bend_fields"]

_TWIST = ("free", "locked")


def twist_bend_fields(name: str, EI: np.ndarray, material: dict | None) -> tuple[np.ndarray, ...]:
    """``(GJ, g)`` per element from the element's ``material`` dict, validated.

    Raises ``ValueError`` naming ``material.GJ`` / ``material.twist_bend`` when a field is
    missing, ``GJ`` is not positive or ``g^2 >= EI GJ`` (indefinite energy).
    """
    material = material or {}
    missing = [k for k in ("GJ", "twist_bend") if k not in material]
    if missing:
        raise ValueError(
            f"element {name!r} needs the twist-bend material fields "
            + " and ".join(f"material.{k}" for k in missing)
            + " on every filament: give material.GJ (torsional rigidity kT L_T) and "
            "material.twist_bend (coupling kT L_TB, Eq. 20), e.g. from "
            "femld.materials.twist_bend_material('F-ATP-actin', L), or use element "
            f"{name.replace('-twistbend', '')!r} without twist-bend coupling"
        )
    n = len(EI)
    GJ = np.broadcast_to(np.asarray(material["GJ"], float), (n,)).copy()
    g = np.broadcast_to(np.asarray(material["twist_bend"], float), (n,)).copy()
    if np.any(~(GJ > 0)):
        raise ValueError(f"element {name!r}: material.GJ must be positive on every filament")
    if np.any(g**2 >= EI * GJ):
        raise ValueError(
            f"element {name!r}: material.twist_bend^2 >= EI * GJ on some filament, which makes "
            "the twist-bend energy indefinite; give |twist_bend| < sqrt(EI GJ)"
        )
    return GJ, g


def effective_rigidity(EI, GJ, twist_bend, twist: str = "free"):
    """Bending rigidity with the twist ``free`` (``EI - g^2/GJ``) or ``locked`` (``EI``)."""
    if twist not in _TWIST:
        raise ValueError(f"element_options.twist = {twist!r}; use 'free' or 'locked'")
    EI = np.asarray(EI, float)
    if twist == "locked":
        return EI.copy()
    return EI - np.asarray(twist_bend, float) ** 2 / np.asarray(GJ, float)


@registry.elements.register("beam2d-twistbend")
class Beam2DTwistBend(Beam2D):
    """Planar Hermite beam with the twist-relaxed (or locked) rigidity of Eq. 20.

    Attributes
    ----------
    EI : ndarray
        The effective bending rigidity used by every ``beam2d`` method.
    EI_bare : ndarray
        ``material.EI`` (= ``kT L_B``), the locked-twist rigidity.
    GJ, twist_bend : ndarray
        The material's torsional and coupling rigidities per element.
    twist : str
        ``'free'`` or ``'locked'``.
    """

    name: ClassVar[str] = "beam2d-twistbend"
    option_names: ClassVar[tuple[str, ...]] = Beam2D.option_names + ("twist",)
    #: torsional rigidity and twist-bend coupling of the scene's material (Eq. 20)
    material_fields: ClassVar[tuple[str, ...]] = ("GJ", "twist_bend")

    def __init__(self, X1, X2, EI, EA, options=None, material=None):
        n = np.asarray(X1).shape[0]
        EI_bare = np.broadcast_to(np.asarray(EI, float), (n,)).copy()
        twist = dict(options or {}).get("twist", "free")
        GJ, g = twist_bend_fields(self.name, EI_bare, material)
        EI_eff = effective_rigidity(EI_bare, GJ, g, twist)
        super().__init__(X1, X2, EI_eff, EA, options, material)
        self.EI_bare, self.GJ, self.twist_bend, self.twist = EI_bare, GJ, g, twist
