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

Element frame (element option ``frame``):

``fixed`` (default)
    the paper's fixed reference frame above: ``T`` is built once from the reference tangent and
    the strain is the von Karman strain in that frame.  Accurate while the element rotates by
    small angles only: a rigid rotation by ``beta`` leaves the strain
    ``cos(beta) - 1 + sin(beta)^2 / 2 + (beta - sin(beta))^2 / 10`` (about ``-beta^4 / 8``)
    and the bending energy of the local rotations ``beta - sin(beta)``.
``corotational``
    the element's own rotation is taken out exactly.  With reference nodes ``X1, X2``, reference
    chord ``c0 = X2 - X1`` of length ``l0`` and node displacements ``d1, d2``, the current chord
    is ``c = c0 + d2 - d1``, ``l = |c|``, ``e = c / l``, ``n = (-e_y, e_x)``; the chord rotation
    ``beta = atan2(c0 x c, c0 . c)`` (exact for ``|beta| < pi``) and the local rotations
    ``phi_i = theta_i - beta`` describe a shallow beam in the chord frame whose Hermite
    deflection has zero end values.  Its element-averaged membrane strain and energy are

    .. math::
        \varepsilon = \frac{l - l_0}{l_0}
            + \frac{2\varphi_1^2 - \varphi_1\varphi_2 + 2\varphi_2^2}{30}, \qquad
        U_e = \frac{EA\,l_0}{2}\varepsilon^2
            + \frac{EI}{l_0}\,(2\varphi_1^2 + 2\varphi_1\varphi_2 + 2\varphi_2^2) .

    A rigid motion of any size (``|beta| < pi``) costs no energy.  To second order in the
    DOFs ``U_e`` equals the fixed-frame averaged energy (the two differ at third order), and at
    the reference state the tangent is the fixed frame's linear stiffness.  Needs ``EA`` and
    implies the averaged membrane strain (``membrane: full`` is rejected).  The strain is not
    quadratic in the DOFs (:attr:`Beam2D.quadratic_strain` is False), which the solvers read.
    Friction, loads and the constant reference matrices stay those of the reference frame: the
    drag does not rotate with the element, an approximation valid while the rotation changes
    the drag little.

Units: ``EI`` [energy length], ``EA`` [force], ``xi`` [force time / length^2].
Spatial error: Hermite cubics are nodally exact for the linear static beam under point and
uniform loads; energies converge as ``O(dx^2)`` in the curvature for smooth loads.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from .. import registry
from .base import ElementBatch, gauss_legendre

__all__ = ["Beam2D", "hermite_matrices", "frame_options"]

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


def frame_options(options: dict, EA: np.ndarray | None) -> tuple[str, str]:
    """Validated ``(frame, membrane)`` element options (shared by ``beam2d`` and ``beam3d``).

    ``frame`` is ``fixed`` (default) or ``corotational``; ``membrane`` is ``averaged``
    (default) or ``full``.  The co-rotational frame needs ``EA`` and uses the averaged strain.
    """
    frame = options.get("frame", "fixed")
    if frame not in ("fixed", "corotational"):
        raise ValueError(f"element_options.frame = {frame!r}; use 'fixed' or 'corotational'")
    membrane = options.get("membrane", "averaged")
    if membrane not in ("averaged", "full"):
        raise ValueError(f"element_options.membrane = {membrane!r}; use 'averaged' or 'full'")
    if frame == "corotational":
        if EA is None:
            raise ValueError(
                "element_options.frame = corotational needs material.EA (the co-rotational "
                "element is extensible: it measures the chord length); give material.EA or use "
                "frame: fixed for the linear inextensible path"
            )
        if membrane != "averaged":
            raise ValueError(
                "element_options.membrane = full cannot be combined with frame = corotational: "
                "the co-rotational element uses the element-averaged membrane strain only; "
                "drop membrane or set it to 'averaged'"
            )
    return frame, membrane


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
    option_names: ClassVar[tuple[str, ...]] = ("membrane", "frame")
    #: both frames give the strain's gradient and Hessian (the projected proposal's shells)
    stretch_methods: ClassVar[bool] = True

    def __init__(self, X1, X2, EI, EA, options=None, material=None):
        super().__init__(X1, X2, EI, EA, options, material)
        self.frame, self.membrane = frame_options(self.options, self.EA)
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
        self._bow = np.ones(self.n_el)  # 0 for central springs (see set_central)

    def set_central(self, mask: np.ndarray) -> None:
        mask = np.asarray(mask, bool)
        L = self.length[mask]
        chord = np.zeros((len(L), 4, 4))
        chord[:, [0, 2], [0, 2]] = 1.0
        chord[:, [0, 2], [2, 0]] = -1.0
        self._h = dict(self._h)
        self._h["geom"] = self._h["geom"].copy()
        self._h["geom"][mask] = chord / L[:, None, None]  # int (dw/l0)^2 dx = dw^2 / l0
        self._Bg = self._Bg.copy()
        slope = np.zeros((len(L), 4))
        slope[:, 0], slope[:, 2] = -1.0 / L, 1.0 / L
        self._Bg[mask] = slope[:, None, :]
        self._bow = np.where(mask, 0.0, 1.0)

    @property
    def quadratic_strain(self) -> bool:
        """True when :meth:`axial_strain` is exactly quadratic in the element DOFs.

        The fixed frame's strain is (the solvers then read it off once and evaluate forces as
        dense products); the co-rotational strain is not, so they call the element methods.
        """
        return self.frame == "fixed"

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

    # -- co-rotational frame -----------------------------------------------------------------------
    def _cr_state(self, xe: np.ndarray) -> dict[str, np.ndarray]:
        """Chord kinematics, strain and the energy's derivatives in ``g = (l, phi_1, phi_2)``.

        ``N = dU/dl = EA eps`` is the axial force and ``M_i = dU/dphi_i`` the end moments in the
        chord frame.
        """
        c0 = self.X2 - self.X1
        dc = xe[..., 3:5] - xe[..., 0:2]
        c = c0 + dc
        l = np.sqrt(c[..., 0] ** 2 + c[..., 1] ** 2)
        e = c / l[..., None]
        n = np.stack([-e[..., 1], e[..., 0]], axis=-1)
        l0, EA, EI = self.length, self.EA, self.EI
        # l - l0, c0 x c and c0 . c from the chord change dc: no cancellation of the O(l0^2)
        # parts, so the strain and beta keep full relative accuracy for small displacements
        # (l - l0 from |c| has an absolute error ~1e-16 l0, i.e. a force floor ~1e-16 EA)
        c0dc = c0[:, 0] * dc[..., 0] + c0[:, 1] * dc[..., 1]
        dl = (2 * c0dc + dc[..., 0] ** 2 + dc[..., 1] ** 2) / (l + l0)
        # atan2 of (cross, dot) rather than a difference of two angles: no branch cut near
        # beta = 0 whatever the reference direction, exact up to |beta| < pi
        beta = np.arctan2(c0[:, 0] * dc[..., 1] - c0[:, 1] * dc[..., 0], l0**2 + c0dc)
        p1, p2 = xe[..., 2] - beta, xe[..., 5] - beta
        bow = self._bow  # the end rotations' share of the strain (0 for central springs)
        eps = dl / l0 + bow * (2 * p1**2 - p1 * p2 + 2 * p2**2) / 30.0
        Nl0 = EA * l0 * eps * bow
        M1 = Nl0 * (4 * p1 - p2) / 30.0 + (EI / l0) * (4 * p1 + 2 * p2)
        M2 = Nl0 * (4 * p2 - p1) / 30.0 + (EI / l0) * (4 * p2 + 2 * p1)
        return {
            "l": l,
            "e": e,
            "n": n,
            "p1": p1,
            "p2": p2,
            "eps": eps,
            "N": EA * eps,
            "M1": M1,
            "M2": M2,
        }

    def _cr_energy(self, xe: np.ndarray) -> np.ndarray:
        k = self._cr_state(xe)
        p1, p2, l0 = k["p1"], k["p2"], self.length
        Ub = (self.EI / l0) * (2 * p1**2 + 2 * p1 * p2 + 2 * p2**2)
        return 0.5 * self.EA * l0 * k["eps"] ** 2 + Ub

    def _cr_force(self, xe: np.ndarray) -> np.ndarray:
        k = self._cr_state(xe)
        # dphi_i/dd2 = -dbeta/dd2 = -n/l, dl/dd2 = e; node 1 takes the opposite sign
        f2 = k["N"][..., None] * k["e"] - ((k["M1"] + k["M2"]) / k["l"])[..., None] * k["n"]
        return np.concatenate([-f2, k["M1"][..., None], f2, k["M2"][..., None]], axis=-1)

    @staticmethod
    def _cr_jacobian(k: dict[str, np.ndarray]) -> np.ndarray:
        """``J = dg/dx`` of ``g = (l, phi_1, phi_2)``, columns ``(d1, theta1, d2, theta2)``."""
        l, e, n = k["l"], k["e"], k["n"]
        nl = n / l[..., None]
        zero, one = np.zeros_like(l), np.ones_like(l)
        return np.stack(
            [
                np.concatenate([-e, zero[..., None], e, zero[..., None]], axis=-1),
                np.concatenate([nl, one[..., None], -nl, zero[..., None]], axis=-1),
                np.concatenate([nl, zero[..., None], -nl, one[..., None]], axis=-1),
            ],
            axis=-2,
        )

    def _cr_strain_coefficients(self, k: dict[str, np.ndarray]) -> np.ndarray:
        """``d eps / dg`` for ``g = (l, phi_1, phi_2)``, shape (..., n_el, 3)."""
        bow, p1, p2 = self._bow, k["p1"], k["p2"]
        one = np.ones_like(p1)
        return np.stack(
            [one / self.length, bow * (4 * p1 - p2) / 30.0, bow * (4 * p2 - p1) / 30.0], axis=-1
        )

    def _cr_tangent(self, xe: np.ndarray) -> np.ndarray:
        k = self._cr_state(xe)
        l, e, n = k["l"], k["e"], k["n"]
        l0, EA, EI = self.length, self.EA, self.EI
        J = self._cr_jacobian(k)
        bow = self._bow
        a = self._cr_strain_coefficients(k)
        EAl0 = EA * l0
        HU = EAl0[:, None, None] * (a[..., :, None] * a[..., None, :])
        Hq = np.array([[4.0, -1.0], [-1.0, 4.0]]) / 30.0
        Hb = np.array([[4.0, 2.0], [2.0, 4.0]])
        HU[..., 1:, 1:] += (EAl0 * k["eps"] * bow)[..., None, None] * Hq + (EI / l0)[
            :, None, None
        ] * Hb
        K = np.swapaxes(J, -1, -2) @ (HU @ J)
        # sum_k dU/dg_k d2g_k/dx2: d2l/dc2 = n n^T / l, d2phi_i/dc2 = (n e^T + e n^T) / l^2
        self._cr_add_chord(K, k["N"] / l, (k["M1"] + k["M2"]) / l**2, e, n)
        return K

    @staticmethod
    def _cr_add_chord(K, cn, cm, e, n) -> None:
        """Add ``cn n n^T + cm (n e^T + e n^T)`` on the chord ``c = c0 + d2 - d1`` (in place)."""
        ne = n[..., :, None] * e[..., None, :]
        G = cn[..., None, None] * (n[..., :, None] * n[..., None, :]) + cm[..., None, None] * (
            ne + np.swapaxes(ne, -1, -2)
        )
        t1, t2 = np.array([0, 1]), np.array([3, 4])
        K[..., t1[:, None], t1[None, :]] += G
        K[..., t2[:, None], t2[None, :]] += G
        K[..., t1[:, None], t2[None, :]] -= G
        K[..., t2[:, None], t1[None, :]] -= G

    def _cr_strain_hessian(self, xe: np.ndarray) -> np.ndarray:
        r"""``d2 eps / dx2``: ``J^T (d2 eps / dg2) J + sum_k (d eps / dg_k) d2 g_k / dx2``."""
        k = self._cr_state(xe)
        l, e, n, p1, p2 = k["l"], k["e"], k["n"], k["p1"], k["p2"]
        J = self._cr_jacobian(k)
        Hg = np.zeros(l.shape + (3, 3))
        Hg[..., 1:, 1:] = self._bow[:, None, None] * np.array([[4.0, -1.0], [-1.0, 4.0]]) / 30.0
        K = np.swapaxes(J, -1, -2) @ (Hg @ J)
        # d eps/dl = 1/l0; d eps/dphi_1 + d eps/dphi_2 = bow (p1 + p2) / 10 (d2 phi_1 = d2 phi_2)
        self._cr_add_chord(K, 1.0 / (self.length * l), self._bow * (p1 + p2) / (10.0 * l**2), e, n)
        return K

    # -- finite deflection -------------------------------------------------------------------------
    def _strain_parts(self, xl: np.ndarray):
        d = xl[..., _TR]
        du = (xl[..., 3] - xl[..., 0]) / self.length
        return d, du

    def axial_strain(self, xe: np.ndarray) -> np.ndarray:
        if self.frame == "corotational":
            return self._cr_state(xe)["eps"]
        xl = self._local(xe)
        d, du = self._strain_parts(xl)
        Gd = np.einsum("eij,...ej->...ei", self._h["geom"], d)
        return du + 0.5 * np.einsum("...ei,...ei->...e", d, Gd) / self.length

    def axial_strain_gradient(self, xe: np.ndarray) -> np.ndarray:
        self._require_stretch()
        if self.frame == "corotational":
            k = self._cr_state(xe)
            return np.einsum(
                "...g,...gi->...i", self._cr_strain_coefficients(k), self._cr_jacobian(k)
            )
        xl = self._local(xe)
        d, _ = self._strain_parts(xl)
        gl = np.zeros_like(xl)
        gl[..., 0] = -1.0 / self.length
        gl[..., 3] = 1.0 / self.length
        gl[..., _TR] = np.einsum("eij,...ej->...ei", self._h["geom"], d) / self.length[:, None]
        return np.einsum("eji,...ej->...ei", self.T, gl)

    def axial_strain_hessian(self, xe: np.ndarray) -> np.ndarray:
        self._require_stretch()
        if self.frame == "corotational":
            return self._cr_strain_hessian(xe)
        # the fixed frame's strain is quadratic: a constant Hessian, G / h on the deflections
        H = self._to_global(self._embed(K4=self._h["geom"] / self.length[:, None, None]))
        return np.broadcast_to(H, xe.shape + (xe.shape[-1],)).copy()

    def energy(self, xe: np.ndarray) -> np.ndarray:
        if self.frame == "corotational":
            return self._cr_energy(xe)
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
        if self.frame == "corotational":
            return self._cr_force(xe)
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
        if self.frame == "corotational":
            return self._cr_tangent(xe)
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
