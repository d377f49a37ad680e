r"""``beam3d``: spatial Euler-Bernoulli beam, Hermite deflection in two planes, linear axial.

Node DOFs in the global frame: ``(u_x, u_y, u_z, r_x, r_y, r_z)``, the displacement and the
small rotation vector (components about the global axes).

Element frame, fixed at the reference configuration (the paper's fixed frame, Eqs. B7-B8 in 3D):

* ``e1`` -- the unit tangent ``(X2 - X1)/dx``;
* ``e2`` -- ``normalise(z_hat x e1)``, or ``normalise(x_hat x e1)`` when ``|e1 . z_hat| > 0.9``
  (the tangent is nearly vertical).  For a filament in the xy plane ``e2 = (-t_y, t_x, 0)``,
  the normal of ``beam2d``, and ``e3 = z_hat``, so such a filament reproduces ``beam2d``;
* ``e3 = e1 x e2``.

The choice of ``e2`` around ``e1`` is arbitrary and changes no result: both bending planes have
the same ``EI`` (and the same drag), so the element is invariant to a twist of its frame about
``e1``.  With ``R`` the 3x3 matrix whose rows are ``e1, e2, e3``, the local DOFs per node are
``(u, v, w, phi, theta_2, theta_3) = (R u_node, R r_node)`` -- ``u`` along ``e1``, ``v`` along
``e2``, ``w`` along ``e3``, ``phi`` the twist about ``e1`` and ``theta_2, theta_3`` the
rotations about ``e2, e3`` -- i.e. ``chi = T chi_hat`` with ``T = diag(R, R, R, R)`` (12x12).

Bending kinematics (right-hand rule): a rotation ``theta_3`` about ``e3`` turns ``e1`` towards
``+e2``, a rotation ``theta_2`` about ``e2`` turns ``e1`` towards ``-e3``, so

.. math::  v' = \theta_3, \qquad w' = -\theta_2 .

``v`` is the cubic Hermite interpolant of ``(v_1, theta_3_1, v_2, theta_3_2)`` and ``w`` that of
``(w_1, -theta_2_1, w_2, -theta_2_2)``: the w-plane uses the ``beam2d`` Hermite matrices with
the sign flip ``S = diag(1, -1, 1, -1)``, in stiffness, friction and loads alike.

Energy of one element (Eq. 12 with both bending planes)

.. math::
    U_e = \int_0^{\Delta x} \Big[\tfrac{EA}{2}\big(u' + \tfrac12 (v'^2 + w'^2)\big)^2
          + \tfrac{EI}{2} (v''^2 + w''^2)\Big]\,dx .

Without ``EA`` only the bending term is kept (the linear, inextensible path).  The element option
``membrane`` is that of ``beam2d``: ``averaged`` (default) uses the element-averaged strain
``eps_e = (u_2 - u_1)/dx + (1/dx) int (v'^2 + w'^2)/2 dx`` and ``U_s = EA dx eps_e^2/2``;
``full`` integrates the pointwise strain with 5-point Gauss quadrature (exact).

**Torsion is not modelled**: the twist ``phi`` carries neither stiffness nor drag (a straight
isotropic filament's twist decouples from its bending at this order).  The model keeps at each
node only the span of the adjacent elements' bending rotations
(:meth:`Beam3D.bending_rotation_directions`, ``e2`` and ``e3``), so the twist of a straight
filament is eliminated rather than left as a zero-drag, zero-energy mode.

Implementation: every quantity is computed on the 10 generalised coordinates
``q = (u_1, u_2, v_1, theta_3_1, v_2, theta_3_2, w_1, -theta_2_1, w_2, -theta_2_2)``
obtained from the global element DOFs by ``q = L chi_hat``, ``L = P T`` (``P`` a constant
selection with the signs of ``S``); forces are ``L^T dU/dq`` and tangents ``L^T H_q L``.
The membrane strain at a point ``g`` is ``eps_g = a . q + q^T M_g q / 2`` for both options
(``M_g`` constant), which gives force and tangent in closed form.

Units: ``EI`` [energy length], ``EA`` [force], ``xi`` [force time / length^2].
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from .. import registry
from .base import ElementBatch, gauss_legendre
from .beam2d import hermite_matrices, hermite_slopes

__all__ = ["Beam3D", "frame"]

#: |e1 . z_hat| above which e2 is built from x_hat instead of z_hat
_VERTICAL = 0.9
# generalised coordinate slices
_U = slice(0, 2)
_V = slice(2, 6)
_W = slice(6, 10)
_S = np.array([1.0, -1.0, 1.0, -1.0])


def frame(tangent: np.ndarray) -> np.ndarray:
    """Element frames for unit tangents (n_el, 3): shape (n_el, 3, 3), rows ``e1, e2, e3``.

    ``e2 = normalise(z_hat x e1)``, or ``normalise(x_hat x e1)`` when ``|e1 . z_hat| > 0.9``;
    ``e3 = e1 x e2``.
    """
    e1 = np.asarray(tangent, float)
    ref = np.zeros_like(e1)
    vertical = np.abs(e1[:, 2]) > _VERTICAL
    ref[~vertical, 2] = 1.0
    ref[vertical, 0] = 1.0
    e2 = np.cross(ref, e1)
    e2 /= np.linalg.norm(e2, axis=1, keepdims=True)
    return np.stack([e1, e2, np.cross(e1, e2)], axis=1)


def _selection() -> np.ndarray:
    """Constant P (10, 12): local element DOFs -> generalised coordinates ``q``."""
    P = np.zeros((10, 12))
    P[0, 0] = P[1, 6] = 1.0  # u1, u2
    for k, col in enumerate((1, 5, 7, 11)):  # v1, theta3_1, v2, theta3_2
        P[2 + k, col] = 1.0
    for k, col in enumerate((2, 4, 8, 10)):  # w1, theta2_1, w2, theta2_2 with S
        P[6 + k, col] = _S[k]
    return P


_P = _selection()


@registry.elements.register("beam3d")
class Beam3D(ElementBatch):
    """Spatial Hermite beam without torsion (see module docstring for the equations)."""

    name: ClassVar[str] = "beam3d"
    dimension: ClassVar[int] = 3
    node_dofs: ClassVar[int] = 6
    translation_dofs: ClassVar[tuple[int, ...]] = (0, 1, 2)
    rotation_dofs: ClassVar[tuple[int, ...]] = (3, 4, 5)
    option_names: ClassVar[tuple[str, ...]] = ("membrane",)

    def __init__(self, X1, X2, EI, EA, options=None, material=None):
        super().__init__(X1, X2, EI, EA, options, material)
        membrane = self.options.get("membrane", "averaged")
        if membrane not in ("averaged", "full"):
            raise ValueError(f"element_options.membrane = {membrane!r}; use 'averaged' or 'full'")
        self.membrane = membrane
        h = self.length
        self._h = hermite_matrices(h)
        n = self.n_el
        # membrane strain eps_g = a.q + q^T M_g q / 2 at the points g with weights w_g
        self._a = np.zeros((n, 10))
        self._a[:, 0], self._a[:, 1] = -1.0 / h, 1.0 / h
        G = self._h["geom"] / h[:, None, None]
        self._Mavg = np.zeros((n, 1, 10, 10))
        self._Mavg[:, 0, _V, _V] = self._Mavg[:, 0, _W, _W] = G
        if membrane == "averaged":
            self._M, self._w = self._Mavg, np.ones(1)
        else:
            sg, self._w = gauss_legendre(5)
            B = hermite_slopes(h, sg)  # (n_el, 5, 4)
            BB = np.einsum("egi,egj->egij", B, B)
            self._M = np.zeros((n, sg.size, 10, 10))
            self._M[:, :, _V, _V] = self._M[:, :, _W, _W] = BB
        self._Kb = np.zeros((n, 10, 10))
        self._Kb[:, _V, _V] = self._Kb[:, _W, _W] = self.EI[:, None, None] * self._h["bend"]
        self._set_frame(frame(self.tangent)[:, 1])

    def _set_frame(self, e2: np.ndarray) -> None:
        """Build ``R``, ``T`` and ``L`` for unit normals ``e2`` (n_el, 3) orthogonal to ``e1``.

        The constructor uses :func:`frame`; any other choice of ``e2`` gives the same element
        (tests use this to check the invariance to a twist of the frame about ``e1``).
        """
        e1 = self.tangent
        e2 = np.asarray(e2, float)
        self.R = np.stack([e1, e2, np.cross(e1, e2)], axis=1)
        T = np.zeros((self.n_el, 12, 12))
        for o in range(0, 12, 3):
            T[:, o : o + 3, o : o + 3] = self.R
        self.T = T
        self.L = np.einsum("qi,eij->eqj", _P, T)  # (n_el, 10, 12)

    # -- helpers ---------------------------------------------------------------------------------
    def _q(self, xe: np.ndarray) -> np.ndarray:
        return np.einsum("eqi,...ei->...eq", self.L, xe)

    def _vec(self, fq: np.ndarray) -> np.ndarray:
        return np.einsum("eqi,...eq->...ei", self.L, fq)

    def _mat(self, Kq: np.ndarray) -> np.ndarray:
        return np.einsum("eqi,...eqr,erj->...eij", self.L, Kq, self.L, optimize=True)

    def _strain(self, q: np.ndarray, M: np.ndarray):
        """Strains ``eps`` (..., n_el, n_g) and their gradients ``J`` (..., n_el, n_g, 10)."""
        Mq = np.einsum("egij,...ej->...egi", M, q)
        lin = np.einsum("ei,...ei->...e", self._a, q)
        eps = lin[..., None] + 0.5 * np.einsum("...egi,...ei->...eg", Mq, q)
        return eps, self._a[:, None, :] + Mq

    # -- geometry --------------------------------------------------------------------------------
    def transverse_directions(self) -> np.ndarray:
        return self.R[:, 1:].copy()

    def bending_rotation_directions(self) -> np.ndarray:
        return self.R[:, 1:].copy()

    # -- constant matrices -------------------------------------------------------------------------
    def bending_stiffness(self) -> np.ndarray:
        return self._mat(self._Kb)

    def axial_stiffness(self) -> np.ndarray:
        Kq = np.zeros((self.n_el, 10, 10))
        if self.EA is not None:
            Kq[:, _U, _U] = (self.EA / self.length)[:, None, None] * np.array(
                [[1.0, -1.0], [-1.0, 1.0]]
            )
        return self._mat(Kq)

    def friction(self, xi: float, xi_axial: float) -> np.ndarray:
        Cq = np.zeros((self.n_el, 10, 10))
        Cq[:, _U, _U] = (xi_axial * self.length / 6.0)[:, None, None] * np.array(
            [[2.0, 1.0], [1.0, 2.0]]
        )
        Cq[:, _V, _V] = Cq[:, _W, _W] = xi * self._h["mass"]
        return self._mat(Cq)

    def _unit_loads(self) -> np.ndarray:
        """Generalised nodal loads of unit uniform loads along e1, e2, e3: (n_el, 3, 10)."""
        fq = np.zeros((self.n_el, 3, 10))
        fq[:, 0, _U] = (0.5 * self.length)[:, None]
        fq[:, 1, _V] = self._h["load"]
        fq[:, 2, _W] = self._h["load"]
        return fq

    def distributed_load(self, q: np.ndarray) -> np.ndarray:
        q = np.broadcast_to(np.asarray(q, float), (self.n_el, 3))
        ql = np.einsum("eij,ej->ei", self.R, q)  # (q_axial, q_e2, q_e3)
        return self._vec(np.einsum("ek,ekq->eq", ql, self._unit_loads()))

    def uniform_transverse_unit_loads(self) -> np.ndarray:
        return np.einsum("eqi,ekq->eki", self.L, self._unit_loads()[:, 1:])

    def uniform_axial_unit_loads(self) -> np.ndarray:
        """Nodal loads of a unit uniform axial load (along ``e1``), shape (n_el, 1, 12)."""
        return np.einsum("eqi,ekq->eki", self.L, self._unit_loads()[:, :1])

    # -- finite deflection -------------------------------------------------------------------------
    def axial_strain(self, xe: np.ndarray) -> np.ndarray:
        eps, _ = self._strain(self._q(xe), self._Mavg)
        return eps[..., 0]

    def energy(self, xe: np.ndarray) -> np.ndarray:
        q = self._q(xe)
        U = 0.5 * np.einsum("...ei,eij,...ej->...e", q, self._Kb, q)
        if self.EA is None:
            return U
        eps, _ = self._strain(q, self._M)
        return U + 0.5 * self.EA * self.length * np.einsum("g,...eg->...e", self._w, eps**2)

    def internal_force(self, xe: np.ndarray) -> np.ndarray:
        q = self._q(xe)
        fq = np.einsum("eij,...ej->...ei", self._Kb, q)
        if self.EA is not None:
            eps, J = self._strain(q, self._M)
            Ng = (self.EA * self.length)[:, None] * self._w * eps  # weighted axial force x dx
            fq = fq + np.einsum("...eg,...egi->...ei", Ng, J)
        return self._vec(fq)

    def tangent_stiffness(self, xe: np.ndarray) -> np.ndarray:
        q = self._q(xe)
        Kq = np.broadcast_to(self._Kb, q.shape + (10,))
        if self.EA is not None:
            eps, J = self._strain(q, self._M)
            c = (self.EA * self.length)[:, None] * self._w  # (n_el, n_g)
            Kq = (
                Kq
                + np.einsum("eg,...egi,...egj->...eij", c, J, J, optimize=True)
                + np.einsum("...eg,egij->...eij", c * eps, self._M, optimize=True)
            )
        return self._mat(Kq)
