r"""``beam3d-twistbend``: spatial beam with torsion and twist-bend coupling (Eq. 20).

The elastic energy per length of F-actin (De la Cruz et al. 2010, Eq. 20) is

.. math::
    \frac{2U}{k_BT} = L_B(\kappa_1^2 + \kappa_2^2) + L_T\,\kappa_3^2
                      + 2 L_{TB}\,\kappa_1\kappa_3 .

Here ``kappa_1`` and ``kappa_2`` are the bending curvatures about the material axes ``d1`` and
``d2``, and ``kappa_3`` is the twist rate.  The rigidities are ``EI = kT L_B``
(``material.EI``), ``GJ = kT L_T`` (``material.GJ``) and ``g = kT L_TB``
(``material.twist_bend``), all in energy x length.  The energy is positive definite iff
``g^2 < EI GJ``.

Node DOFs, element frame, bending and stretching are those of ``beam3d``: ``(u_x, u_y, u_z,
r_x, r_y, r_z)`` per node, and the fixed reference frame ``e1`` (tangent), ``e2``, ``e3``.  The
local rotations are ``(phi, theta_2, theta_3) = R r``, the components about ``e1, e2, e3``.
``beam3d``'s bending has ``v' = theta_3`` (deflection ``v`` along ``e2``) and
``w' = -theta_2`` (deflection ``w`` along ``e3``).  So the curvature **about e2** is
``theta_2' = -w''``, the ``w`` plane, and the curvature about ``e3`` is ``theta_3' = v''``,
the ``v`` plane.

This element adds to ``beam3d``:

* **torsion** -- the twist angle ``phi = e1 . r`` is interpolated linearly along the element,
  so ``kappa_3 = (phi_2 - phi_1)/dx`` is constant.  The energy is ``GJ dx kappa_3^2 / 2``;
* **coupling** -- ``g int kappa_1 kappa_3 dx`` with ``d1`` the element's first local normal
  ``e2`` (default, element option ``coupling_axis: e2``).  Then
  ``kappa_1 = theta_2'`` is linear in the element (Hermite bending) and ``kappa_3`` constant,
  so the integral is exactly ``kappa_3 (theta_2,2 - theta_2,1)``.  ``coupling_axis: e3``
  couples the ``v`` plane instead.  For a filament in the xy plane that is the in-plane
  bending about ``z``, the case that ``beam2d-twistbend`` reduces.

``d1`` is carried along the filament with the frame: on a straight filament every element has
the same ``e2``.  Orient it with the frame's choice of ``e2`` (``beam3d``'s rule, or the
frame option where ``beam3d`` offers one).  The material frame does not wind with the actin
helix.  The coupling makes the element depend on the choice of ``e2`` about ``e1``, unlike
``beam3d``.

In the element coordinates ``z = (phi_1, phi_2, theta_1, theta_2)``, where ``theta`` is the
rotation about ``d1``, the torsion and coupling energy is ``z^T K_z z / 2`` with the
constant matrix

.. math::
    K_z = \frac{1}{\Delta x}\begin{pmatrix} GJ\,s s^T & g\,s s^T \\ g\,s s^T & 0\end{pmatrix},
    \qquad s = (-1, 1)^T .

It is added to the bending stiffness, so :meth:`bending_stiffness`, :meth:`energy`,
:meth:`internal_force` and :meth:`tangent_stiffness` carry it on both paths.  The linear path
(no ``EA``) eliminates only the axial translations, so the twist rotation stays.  The energy
remains quadratic in the twist DOFs with a constant Hessian, so eliminating them exactly by
static condensation is valid.  Restricted to bending about ``d1`` plus twist, the stiffness is
positive semi-definite iff ``g^2 <= EI GJ``.  The Hermite bending energy is at least
``EI (Delta theta)^2 / (2 dx)``, with equality for uniform curvature.  Rigid motions, all
three rotations included, cost no energy.

**Twist is fast**: :meth:`friction` has no twist part, because the rotational drag of a
filament is tiny next to its translational drag.  On a straight filament the twist DOFs are
therefore drag-free (``Model.frictionless_dofs``) and solved in equilibrium at every step,
together with the fast axial DOFs.  No thermal noise acts on them, and their equilibrium
given the deflection is exactly the twist-integrated (``EI_eff``) statistics.
:meth:`bending_rotation_directions` returns all three directions ``e1, e2, e3``, so the model
keeps the torsion rotation at every node.

**Effective rigidity.**  Relaxing ``kappa_3`` element by element gives
``kappa_3 = -g <kappa_1>/GJ``, where ``<kappa_1>`` is the element's mean curvature.  The mean
curvature then bends with ``EI_eff = EI - g^2/GJ``, and the curvature's variation inside the
element with ``EI``.  So the free-twist model reproduces ``beam2d-twistbend`` exactly for
uniform curvature (an end moment, any mesh), and approaches it under mesh refinement
otherwise.  Holding the twist (``theta . e1`` fixed at every node) gives the bare ``EI``.

Geometry: as in ``beam3d`` with ``frame: fixed``, rotations are small vectors in the fixed
reference frame.  The torsion is the small-rotation (fixed-frame) twist, not a geometrically
exact one, on the nonlinear path too.  ``frame: corotational`` is rejected: it has no
co-rotational twist measure.

Units: ``EI``, ``GJ`` and ``twist_bend`` in energy x length, ``EA`` in force.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from .. import registry
from .beam2d_twistbend import twist_bend_fields
from .beam3d import Beam3D

__all__ = ["Beam3DTwistBend"]

#: local element DOFs (per 12-vector chi = T chi_hat) of the twist and the two bending rotations
_PHI = (3, 9)
_ROT = {"e2": (4, 10), "e3": (5, 11)}


@registry.elements.register("beam3d-twistbend")
class Beam3DTwistBend(Beam3D):
    """Spatial Hermite beam with torsion and Eq. 20 twist-bend coupling (module docstring).

    Attributes
    ----------
    GJ, twist_bend : ndarray
        Torsional and coupling rigidities per element.
    coupling_axis : str
        ``'e2'`` (default) or ``'e3'``: the local normal taken as ``d1``.
    """

    name: ClassVar[str] = "beam3d-twistbend"
    option_names: ClassVar[tuple[str, ...]] = Beam3D.option_names + ("coupling_axis",)
    #: torsional rigidity and twist-bend coupling of the scene's material (Eq. 20)
    material_fields: ClassVar[tuple[str, ...]] = ("GJ", "twist_bend")

    def __init__(self, X1, X2, EI, EA, options=None, material=None):
        n = np.asarray(X1).shape[0]
        EI_arr = np.broadcast_to(np.asarray(EI, float), (n,))
        axis = dict(options or {}).get("coupling_axis", "e2")
        if axis not in _ROT:
            raise ValueError(f"element_options.coupling_axis = {axis!r}; use 'e2' or 'e3'")
        self.coupling_axis = axis
        self.GJ, self.twist_bend = twist_bend_fields(self.name, EI_arr, material)
        super().__init__(X1, X2, EI, EA, options, material)
        if getattr(self, "frame", "fixed") != "fixed":
            raise ValueError(
                f"element {self.name!r} models torsion and twist-bend coupling in the fixed "
                f"reference frame; element_options.frame = {self.frame!r} is not supported "
                "(no co-rotational twist measure); use frame: fixed, or beam3d for a "
                "co-rotational element without torsion"
            )
        self._build_torsion()

    def _set_frame(self, e2: np.ndarray) -> None:
        super()._set_frame(e2)
        if hasattr(self, "_Kz"):  # the constructor builds it once the frame exists
            self._build_torsion()

    def _build_torsion(self) -> None:
        """Constant torsion + coupling matrices: ``_Kz`` (n_el, 4, 4) on ``z = L_z chi_hat``."""
        h = self.length
        ss = np.array([[1.0, -1.0], [-1.0, 1.0]])
        Kz = np.zeros((self.n_el, 4, 4))
        Kz[:, :2, :2] = (self.GJ / h)[:, None, None] * ss
        Kz[:, :2, 2:] = Kz[:, 2:, :2] = (self.twist_bend / h)[:, None, None] * ss
        self._Kz = Kz
        self._Lz = self.T[:, list(_PHI + _ROT[self.coupling_axis]), :]  # (n_el, 4, 12)
        self._Kt = np.einsum("eqi,eqr,erj->eij", self._Lz, Kz, self._Lz, optimize=True)

    # -- twist observables ---------------------------------------------------------------------
    def twist_rate(self, xe: np.ndarray) -> np.ndarray:
        """``kappa_3 = (phi_2 - phi_1)/dx`` per element, shape (..., n_el)."""
        z = np.einsum("eqi,...ei->...eq", self._Lz, xe)
        return (z[..., 1] - z[..., 0]) / self.length

    def coupled_curvature(self, xe: np.ndarray) -> np.ndarray:
        """Element-mean curvature about ``d1``, ``(theta_2 - theta_1)/dx``, shape (..., n_el)."""
        z = np.einsum("eqi,...ei->...eq", self._Lz, xe)
        return (z[..., 3] - z[..., 2]) / self.length

    # -- geometry --------------------------------------------------------------------------------
    def bending_rotation_directions(self) -> np.ndarray:
        """All three rotation directions ``e1, e2, e3``: torsion is resisted."""
        return self.R.copy()

    # -- constant and finite-deflection matrices ---------------------------------------------
    def torsion_stiffness(self) -> np.ndarray:
        """Torsion + coupling stiffness in global element DOFs, shape (n_el, 12, 12)."""
        return self._Kt.copy()

    def bending_stiffness(self) -> np.ndarray:
        return super().bending_stiffness() + self._Kt

    def energy(self, xe: np.ndarray) -> np.ndarray:
        return super().energy(xe) + 0.5 * np.einsum("...ei,eij,...ej->...e", xe, self._Kt, xe)

    def internal_force(self, xe: np.ndarray) -> np.ndarray:
        return super().internal_force(xe) + np.einsum("eij,...ej->...ei", self._Kt, xe)

    def tangent_stiffness(self, xe: np.ndarray) -> np.ndarray:
        return super().tangent_stiffness(xe) + self._Kt
