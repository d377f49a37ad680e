r"""``beam2d``: planar Euler-Bernoulli beam, cubic Hermite deflection, linear axial displacement.

Node DOFs in the global frame: ``(u_x, u_y, theta)`` with ``theta`` the counter-clockwise
rotation, so that in the element frame ``theta = dw/dx`` (the paper uses ``theta = -dw/dx``; the
sign is a convention and changes no result).  Local element DOFs
``chi = (u_1, w_1, theta_1, u_2, w_2, theta_2)`` follow from the global ones by
``chi = T chi_hat`` (Eqs. B7-B8) with the element angle ``alpha`` fixed at the reference
configuration (the paper's fixed frame).

Energy of one element (Eq. 12)

.. math::
    U_e = \int_0^{\Delta x} \Big[\tfrac{EA}{2}\big(u' + \tfrac12 w'^2\big)^2
          + \tfrac{EI}{2} w''^2\Big]\,dx ,

with ``w = phi_1 w_1 + phi_2 theta_1 + phi_3 w_2 + phi_4 theta_2`` (Eq. B1-B2) and linear ``u``.
Without ``EA`` only the bending term is kept (the linear, inextensible path of Eqs. 2-11).

Membrane strain (element option ``membrane``):

``averaged`` (default)
    the stretching term uses the element-averaged strain
    ``eps_e = (u_2 - u_1)/dx + (1/dx) int w'^2/2 dx``, so the energy is
    ``EA dx eps_e^2 / 2``.  This removes membrane locking (linear ``u`` cannot balance the
    quadratic ``w'^2`` inside the element) and makes the axial force constant in each element,
    as it is in the continuum at axial equilibrium.
``full``
    the strain is integrated pointwise with 5-point Gauss quadrature (exact for the degree-8
    integrand), the literal discretisation of Eq. 12.

Units: ``EI`` [energy length], ``EA`` [force], ``xi`` [force time / length^2].
Spatial error: Hermite cubics are nodally exact for the linear static beam under point and
uniform loads; energies converge as ``O(dx^2)`` in the curvature for smooth loads.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from .. import registry
from .base import ElementBatch, gauss_legendre

__all__ = ["Beam2D", "hermite_matrices"]

_AX = np.array([0, 3])
_TR = np.array([1, 2, 4, 5])


def hermite_matrices(h: np.ndarray) -> dict[str, np.ndarray]:
    """Local 4x4 Hermite matrices per element length ``h`` (n_el,) for DOFs (w1, t1, w2, t2).

    Returns ``bend`` (``int N''^T N'' dx``, multiply by EI), ``mass`` (``int N^T N dx``, multiply
    by xi), ``geom`` (``int N'^T N' dx``) and ``load`` (``int N dx``).
    """
    h = np.asarray(h, float)[:, None, None]
    o = np.ones_like(h)

    def mat(rows):
        return np.concatenate([np.concatenate(r, axis=2) for r in rows], axis=1)

    bend = (
        mat(
            [
                [12 * o, 6 * h, -12 * o, 6 * h],
                [6 * h, 4 * h**2, -6 * h, 2 * h**2],
                [-12 * o, -6 * h, 12 * o, -6 * h],
                [6 * h, 2 * h**2, -6 * h, 4 * h**2],
            ]
        )
        / h**3
    )
    mass = mat(
        [
            [156 * o, 22 * h, 54 * o, -13 * h],
            [22 * h, 4 * h**2, 13 * h, -3 * h**2],
            [54 * o, 13 * h, 156 * o, -22 * h],
            [-13 * h, -3 * h**2, -22 * h, 4 * h**2],
        ]
    ) * (h / 420.0)
    geom = mat(
        [
            [36 * o, 3 * h, -36 * o, 3 * h],
            [3 * h, 4 * h**2, -3 * h, -(h**2)],
            [-36 * o, -3 * h, 36 * o, -3 * h],
            [3 * h, -(h**2), -3 * h, 4 * h**2],
        ]
    ) / (30.0 * h)
    load = np.concatenate([0.5 * h, h**2 / 12, 0.5 * h, -(h**2) / 12], axis=2)[:, 0, :]
    return {"bend": bend, "mass": mass, "geom": geom, "load": load}


def hermite_slopes(h: np.ndarray, s: np.ndarray) -> np.ndarray:
    """``dN/dx`` of the four Hermite functions at reference points ``s`` in [0, 1].

    Shape (n_el, n_s, 4).
    """
    h = np.asarray(h, float)[:, None]
    s = np.asarray(s, float)[None, :]
    return np.stack(
        [
            (-6 * s + 6 * s**2) / h,
            (1 - 4 * s + 3 * s**2) + 0 * h,
            (6 * s - 6 * s**2) / h,
            (-2 * s + 3 * s**2) + 0 * h,
        ],
        axis=-1,
    )


@registry.elements.register("beam2d")
class Beam2D(ElementBatch):
    """Planar Hermite beam (see module docstring for the equations)."""

    name: ClassVar[str] = "beam2d"
    dimension: ClassVar[int] = 2
    node_dofs: ClassVar[int] = 3
    translation_dofs: ClassVar[tuple[int, ...]] = (0, 1)
    rotation_dofs: ClassVar[tuple[int, ...]] = (2,)
    option_names: ClassVar[tuple[str, ...]] = ("membrane",)

    def __init__(self, X1, X2, EI, EA, options=None, material=None):
        super().__init__(X1, X2, EI, EA, options, material)
        membrane = self.options.get("membrane", "averaged")
        if membrane not in ("averaged", "full"):
            raise ValueError(f"element_options.membrane = {membrane!r}; use 'averaged' or 'full'")
        self.membrane = membrane
        c, s = self.tangent[:, 0], self.tangent[:, 1]
        T = np.zeros((self.n_el, 6, 6))
        for o in (0, 3):
            T[:, o, o] = c
            T[:, o, o + 1] = s
            T[:, o + 1, o] = -s
            T[:, o + 1, o + 1] = c
            T[:, o + 2, o + 2] = 1.0
        self.T = T
        self._h = hermite_matrices(self.length)
        self._sg, self._wg = gauss_legendre(5)
        self._Bg = hermite_slopes(self.length, self._sg)  # (n_el, 5, 4)

    # -- helpers ---------------------------------------------------------------------------------
    def _to_global(self, Kl: np.ndarray) -> np.ndarray:
        return np.einsum("eji,...ejk,ekl->...eil", self.T, Kl, self.T, optimize=True)

    def _embed(self, K4: np.ndarray | None = None, K2: np.ndarray | None = None) -> np.ndarray:
        Kl = np.zeros(K4.shape[:-2] + (6, 6) if K4 is not None else K2.shape[:-2] + (6, 6))
        if K4 is not None:
            Kl[..., _TR[:, None], _TR[None, :]] = K4
        if K2 is not None:
            Kl[..., _AX[:, None], _AX[None, :]] = K2
        return Kl

    def _local(self, xe: np.ndarray) -> np.ndarray:
        return np.einsum("eij,...ej->...ei", self.T, xe)

    # -- geometry --------------------------------------------------------------------------------
    def transverse_directions(self) -> np.ndarray:
        t = self.tangent
        return np.stack([-t[:, 1], t[:, 0]], axis=1)[:, None, :]

    def bending_rotation_directions(self) -> np.ndarray:
        return np.ones((self.n_el, 1, 1))

    # -- constant matrices -------------------------------------------------------------------------
    def bending_stiffness(self) -> np.ndarray:
        return self._to_global(self._embed(K4=self.EI[:, None, None] * self._h["bend"]))

    def axial_stiffness(self) -> np.ndarray:
        if self.EA is None:
            return np.zeros((self.n_el, 6, 6))
        k = (self.EA / self.length)[:, None, None] * np.array([[1.0, -1.0], [-1.0, 1.0]])
        return self._to_global(self._embed(K2=k))

    def friction(self, xi: float, xi_axial: float) -> np.ndarray:
        ax = (xi_axial * self.length / 6.0)[:, None, None] * np.array([[2.0, 1.0], [1.0, 2.0]])
        return self._to_global(self._embed(K4=xi * self._h["mass"], K2=ax))

    def distributed_load(self, q: np.ndarray) -> np.ndarray:
        q = np.broadcast_to(np.asarray(q, float), (self.n_el, 2))
        ql = np.einsum("eij,ej->ei", self.T[:, :2, :2], q)  # (q_axial, q_transverse)
        fl = np.zeros((self.n_el, 6))
        fl[:, _TR] = ql[:, 1:2] * self._h["load"]
        fl[:, _AX] = ql[:, 0:1] * (0.5 * self.length)[:, None]
        return np.einsum("eji,ej->ei", self.T, fl)

    def uniform_transverse_unit_loads(self) -> np.ndarray:
        fl = np.zeros((self.n_el, 6))
        fl[:, _TR] = self._h["load"]
        return np.einsum("eji,ej->ei", self.T, fl)[:, None, :]

    def uniform_axial_unit_loads(self) -> np.ndarray:
        fl = np.zeros((self.n_el, 6))
        fl[:, _AX] = 0.5 * self.length[:, None]
        return np.einsum("eji,ej->ei", self.T, fl)[:, None, :]

    # -- finite deflection -------------------------------------------------------------------------
    def _strain_parts(self, xl: np.ndarray):
        d = xl[..., _TR]
        du = (xl[..., 3] - xl[..., 0]) / self.length
        return d, du

    def axial_strain(self, xe: np.ndarray) -> np.ndarray:
        xl = self._local(xe)
        d, du = self._strain_parts(xl)
        Gd = np.einsum("eij,...ej->...ei", self._h["geom"], d)
        return du + 0.5 * np.einsum("...ei,...ei->...e", d, Gd) / self.length

    def energy(self, xe: np.ndarray) -> np.ndarray:
        xl = self._local(xe)
        d, du = self._strain_parts(xl)
        Ub = 0.5 * self.EI * np.einsum("...ei,eij,...ej->...e", d, self._h["bend"], d)
        if self.EA is None:
            return Ub
        if self.membrane == "averaged":
            eps = self.axial_strain(xe)
            return Ub + 0.5 * self.EA * self.length * eps**2
        slope = np.einsum("egi,...ei->...eg", self._Bg, d)
        eps = du[..., None] + 0.5 * slope**2
        return Ub + 0.5 * self.EA * self.length * np.einsum("g,...eg->...e", self._wg, eps**2)

    def internal_force(self, xe: np.ndarray) -> np.ndarray:
        xl = self._local(xe)
        d, du = self._strain_parts(xl)
        fl = np.zeros_like(xl)
        fl[..., _TR] = self.EI[:, None] * np.einsum("eij,...ej->...ei", self._h["bend"], d)
        if self.EA is not None:
            EA, h = self.EA, self.length
            if self.membrane == "averaged":
                Gd = np.einsum("eij,...ej->...ei", self._h["geom"], d)
                N = EA * (du + 0.5 * np.einsum("...ei,...ei->...e", d, Gd) / h)
                fl[..., 0] -= N
                fl[..., 3] += N
                fl[..., _TR] += N[..., None] * Gd
            else:
                slope = np.einsum("egi,...ei->...eg", self._Bg, d)
                Ng = EA[:, None] * (du[..., None] + 0.5 * slope**2)  # pointwise axial force
                Nbar = np.einsum("g,...eg->...e", self._wg, Ng)
                fl[..., 0] -= Nbar
                fl[..., 3] += Nbar
                fl[..., _TR] += h[:, None] * np.einsum(
                    "g,...eg,egi->...ei", self._wg, Ng * slope, self._Bg
                )
        return np.einsum("eji,...ej->...ei", self.T, fl)

    def tangent_stiffness(self, xe: np.ndarray) -> np.ndarray:
        xl = self._local(xe)
        d, du = self._strain_parts(xl)
        K = np.zeros(xl.shape + (6,))
        K[..., _TR[:, None], _TR[None, :]] = self.EI[:, None, None] * self._h["bend"]
        if self.EA is not None:
            EA, h = self.EA, self.length
            s = np.array([-1.0, 1.0])
            K[..., _AX[:, None], _AX[None, :]] += (EA / h)[:, None, None] * np.outer(s, s)
            if self.membrane == "averaged":
                G = self._h["geom"]
                Gd = np.einsum("eij,...ej->...ei", G, d)
                N = EA * (du + 0.5 * np.einsum("...ei,...ei->...e", d, Gd) / h)
                cross = (EA / h)[:, None] * Gd  # d2U / du_2 dd
                K[..., 3, _TR] += cross
                K[..., 0, _TR] -= cross
                K[..., _TR, 3] += cross
                K[..., _TR, 0] -= cross
                K[..., _TR[:, None], _TR[None, :]] += (EA / h)[:, None, None] * np.einsum(
                    "...ei,...ej->...eij", Gd, Gd
                ) + N[..., None, None] * G
            else:
                B = self._Bg
                slope = np.einsum("egi,...ei->...eg", B, d)
                Ng = EA[:, None] * (du[..., None] + 0.5 * slope**2)
                wg = self._wg
                cross = EA[:, None] * np.einsum("g,...eg,egi->...ei", wg, slope, B)
                K[..., 3, _TR] += cross
                K[..., 0, _TR] -= cross
                K[..., _TR, 3] += cross
                K[..., _TR, 0] -= cross
                K[..., _TR[:, None], _TR[None, :]] += h[:, None, None] * np.einsum(
                    "g,...eg,egi,egj->...eij",
                    wg,
                    EA[:, None] * slope**2 + Ng,
                    B,
                    B,
                    optimize=True,
                )
        return np.einsum("eji,...ejk,ekl->...eil", self.T, K, self.T, optimize=True)
