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

Element frame (element option ``frame``, as in ``beam2d``):

``fixed`` (default)
    the fixed reference frame above.
``corotational``
    the element's rigid rotation is taken out exactly.  The current chord is
    ``c = c0 + u_2 - u_1`` (``c0 = X2 - X1``, ``l0 = |c0|``), ``l = |c|``, ``e = c / l``.  Each
    node rotation vector ``r_i`` turns the reference tangent ``t0`` into the node's director
    ``d_i = R(r_i) t0`` (Rodrigues' formula), and the local bending
    rotation of end ``i`` is the rotation vector that turns ``e`` into ``d_i``,

    .. math:: \varphi_i = \operatorname{atan2}(|e \times d_i|,\, e\cdot d_i)\,
              \frac{e \times d_i}{|e \times d_i|} \quad (\perp e).

    Both bending planes have the same ``EI``, so the energy of the two planes is a function of
    the two vectors alone, with no normal frame to choose:

    .. math::
        \varepsilon = \frac{l - l_0}{l_0}
            + \frac{2|\varphi_1|^2 - \varphi_1\cdot\varphi_2 + 2|\varphi_2|^2}{30}, \qquad
        U_e = \frac{EA\,l_0}{2}\varepsilon^2
            + \frac{EI}{l_0}\,(2|\varphi_1|^2 + 2\,\varphi_1\cdot\varphi_2
            + 2|\varphi_2|^2) .

    A motion in a plane containing the filament reproduces ``beam2d``'s co-rotational element
    exactly (there ``phi_i = theta_i - beta``).  Any rigid rotation costs no energy, whatever its
    axis (a twist of the nodes does not move the directors: torsion is not modelled), and at the
    reference state the tangent is the fixed frame's linear stiffness.  The gradient is
    analytic; the tangent is the complex-step derivative of the analytic gradient (exact to
    rounding; 9 complex force evaluations, 3 of them for all translation columns, and
    :meth:`Beam3D.tangent_stiffness_columns` computes only the columns a solver needs).
    Friction, loads and the constant reference matrices stay those of the reference frame (the
    drag does not rotate with the element: valid while the rotation changes the drag little).
    Needs ``EA``; ``membrane: full`` is rejected.

Units: ``EI`` [energy length], ``EA`` [force], ``xi`` [force time / length^2].
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from .. import registry
from .base import ElementBatch, gauss_legendre
from .beam2d import frame_options, hermite_matrices, hermite_slopes

__all__ = ["Beam3D", "frame"]

#: |e1 . z_hat| above which e2 is built from x_hat instead of z_hat
_VERTICAL = 0.9
# generalised coordinate slices
_U = slice(0, 2)
_V = slice(2, 6)
_W = slice(6, 10)
_S = np.array([1.0, -1.0, 1.0, -1.0])
#: below this ``|r|^2`` the Rodrigues coefficients are summed as Taylor series
_SERIES_Z = 0.1
#: imaginary step of the complex-step tangent
_CSTEP = 1e-30


#: Taylor coefficients 1/(k + 2j)! (j = 0..6) of the three Rodrigues functions, k = 1, 2, 3
_SERIES = tuple(tuple(1.0 / math.factorial(k + 2 * j) for j in range(7)) for k in (1, 2, 3))


def _rotation_coefficients(z):
    """``sin t / t``, ``(1 - cos t) / t^2`` and ``(t - sin t) / t^3`` as functions of ``z = t^2``.

    All three are entire in ``z``; near zero they are summed as Taylor series (7 terms, error
    below ``1e-18`` for ``|z| < 0.1``), so they stay exact at ``r = 0`` and complex-step
    differentiable (``z`` may be complex).
    """
    small = np.abs(z) < _SERIES_Z
    zc = np.where(small, 1.0, z)  # keeps the closed forms away from 0/0
    mz = -np.where(small, z, 0.0)
    t = np.sqrt(zc)
    sin, cos = np.sin(t), np.cos(t)
    closed = (sin / t, (1.0 - cos) / zc, (t - sin) / (zc * t))
    out = []
    for first, coef in zip(closed, _SERIES, strict=True):
        ser = np.full_like(mz, coef[-1])
        for cj in coef[-2::-1]:
            ser = ser * mz + cj
        out.append(np.where(small, ser, first))
    return out


#: Taylor coefficients of h(u) = arctan(sqrt u) / sqrt u = sum (-u)^j / (2j + 1)
_ATAN_SERIES = tuple(1.0 / (2 * j + 1) for j in range(10))


def _angle_factor(sigma, a):
    """``psi = angle / sin(angle)`` and its derivatives, from ``sigma = sin^2`` and ``a = cos``.

    The angle between two unit vectors with ``|e x d|^2 = sigma`` and ``e . d = a`` is
    ``atan2(sqrt(sigma), a)``; ``psi`` turns ``p = e x d`` into the rotation vector
    ``psi p`` from ``e`` to ``d``.  Returns ``psi``, ``dpsi/dsigma`` and ``dpsi/da``.  Below
    45 degrees (``a > 0``, ``u = sigma / a^2 < 1``) ``psi = h(u) / a`` with ``h`` summed as a
    series near ``u = 0``; above, ``psi = (pi/2 - arctan(a / sqrt(sigma))) / sqrt(sigma)``.
    Both forms are complex-analytic (no ``atan2``), for the complex-step tangent.
    """
    ar, sr = np.real(a), np.real(sigma)
    near = (ar > 0) & (sr < ar**2)
    # near the chord: psi = h(u) / a, u = sigma / a^2
    aa = np.where(near, a, 1.0)
    u = np.where(near, sigma, 0.0) / aa**2
    small = np.abs(u) < 1e-2
    us = np.where(small, u, 0.0)
    h = np.full_like(us, _ATAN_SERIES[-1])
    dh = np.full_like(us, (len(_ATAN_SERIES) - 1) * _ATAN_SERIES[-1])
    for j in range(len(_ATAN_SERIES) - 2, -1, -1):
        h = h * (-us) + _ATAN_SERIES[j]
    for j in range(len(_ATAN_SERIES) - 2, 0, -1):
        dh = dh * (-us) + j * _ATAN_SERIES[j]
    dh = -dh  # h'(u) = sum_j>=1 (-1)^j j u^(j-1) / (2j + 1)
    uc = np.where(small, 1.0, u)
    tc = np.sqrt(uc)
    hc = np.arctan(tc) / tc
    h = np.where(small, h, hc)
    dh = np.where(small, dh, (1.0 / (1.0 + uc) - hc) / (2.0 * uc))
    psi_n = h / aa
    psi_s_n = dh / aa**3
    psi_a_n = -(h + 2.0 * u * dh) / aa**2
    # far from the chord: theta = pi/2 - arctan(a / s), psi = theta / s
    sg = np.where(near, 1.0, sigma)
    s = np.sqrt(sg)
    th = 0.5 * np.pi - np.arctan(a / s)
    q = sg + a**2
    psi_f = th / s
    psi_s_f = (a * s / q - th) / (2.0 * sg * s)
    psi_a_f = -1.0 / q
    return (
        np.where(near, psi_n, psi_f),
        np.where(near, psi_s_n, psi_s_f),
        np.where(near, psi_a_n, psi_a_f),
    )


def _cross(a, b):
    """``a x b`` over the last axis (np.cross is slow on small stacked arrays)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _dot(a, b):
    return np.sum(a * b, axis=-1)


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
    option_names: ClassVar[tuple[str, ...]] = ("membrane", "frame")
    #: both frames give the strain's gradient and Hessian (the projected proposal's shells)
    stretch_methods: ClassVar[bool] = True

    def __init__(self, X1, X2, EI, EA, options=None, material=None):
        super().__init__(X1, X2, EI, EA, options, material)
        self.frame, membrane = frame_options(self.options, self.EA)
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
        self._bow = np.ones(n)  # 0 for central springs (see set_central)
        self._Kb = np.zeros((n, 10, 10))
        self._Kb[:, _V, _V] = self._Kb[:, _W, _W] = self.EI[:, None, None] * self._h["bend"]
        self._set_frame(frame(self.tangent)[:, 1])

    def set_central(self, mask: np.ndarray) -> None:
        mask = np.asarray(mask, bool)
        h = self.length[mask]
        chord = np.zeros((len(h), 4, 4))
        chord[:, [0, 2], [0, 2]] = 1.0
        chord[:, [0, 2], [2, 0]] = -1.0
        chord /= (h**2)[:, None, None]  # eps = du/l0 + |dw|^2 / (2 l0^2)
        idx = np.flatnonzero(mask)
        for M in {id(self._Mavg): self._Mavg, id(self._M): self._M}.values():
            M[idx] = 0.0
            M[idx, :, _V, _V] = chord[:, None]
            M[idx, :, _W, _W] = chord[:, None]
        self._bow = np.where(mask, 0.0, 1.0)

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

    @property
    def quadratic_strain(self) -> bool:
        """True when :meth:`axial_strain` is exactly quadratic in the element DOFs (fixed frame)."""
        return self.frame == "fixed"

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

    # -- co-rotational frame -----------------------------------------------------------------------
    def _cr_state(self, xe):
        """Chord, directors, local rotations and strain; ``xe`` real or complex (..., n_el, 12).

        ``phi_i = psi_i p_i`` with ``p_i = e x d_i`` and ``psi_i = angle(e, d_i) / |p_i|``.
        """
        c0 = self.X2 - self.X1
        dc = xe[..., 6:9] - xe[..., 0:3]
        c = c0 + dc
        l = np.sqrt(_dot(c, c))  # not np.linalg.norm: stays complex-analytic
        e = c / l[..., None]
        # l - l0 from the chord change: full relative accuracy for small displacements
        dl = (2 * _dot(c0, dc) + _dot(dc, dc)) / (l + self.length)
        t0 = self.tangent
        k = {"l": l, "e": e}
        for i, o in ((1, 3), (2, 9)):
            r = xe[..., o : o + 3]
            a, b, cc = _rotation_coefficients(_dot(r, r))
            rt = _cross(r, t0)
            d = t0 + a[..., None] * rt + b[..., None] * _cross(r, rt)
            p = _cross(e, d)
            psi, psi_s, psi_a = _angle_factor(_dot(p, p), _dot(e, d))
            k[f"r{i}"], k[f"b{i}"], k[f"c{i}"], k[f"d{i}"], k[f"p{i}"] = r, b, cc, d, p
            k[f"psi{i}"], k[f"psi_s{i}"], k[f"psi_a{i}"] = psi, psi_s, psi_a
            k[f"phi{i}"] = psi[..., None] * p
        f1, f2 = k["phi1"], k["phi2"]
        bow = self._bow  # the end rotations' share of the strain (0 for central springs)
        k["eps"] = (
            dl / self.length + bow * (2 * _dot(f1, f1) - _dot(f1, f2) + 2 * _dot(f2, f2)) / 30.0
        )
        return k

    def _cr_energy(self, xe):
        k = self._cr_state(xe)
        f1, f2, l0 = k["phi1"], k["phi2"], self.length
        Ub = (self.EI / l0) * (2 * _dot(f1, f1) + 2 * _dot(f1, f2) + 2 * _dot(f2, f2))
        return 0.5 * self.EA * l0 * k["eps"] ** 2 + Ub

    def _cr_force(self, xe, bending: bool = True, N=None):
        """Gradient of the energy; without ``bending`` that of the stretching energy alone.

        ``N`` (broadcast to (..., n_el)) replaces the axial force ``EA eps``: the stretching
        part is ``N l0 grad eps``, so ``N = 1 / l0`` without bending gives ``grad eps`` itself
        (complex-analytic in ``xe``, like the rest)."""
        k = self._cr_state(xe)
        l0 = self.length
        f1, f2, e, l = k["phi1"], k["phi2"], k["e"], k["l"]
        Nax = self.EA * k["eps"] if N is None else N
        Nl0 = (Nax * l0 * self._bow)[..., None] / 30.0
        EIl = (self.EI / l0)[:, None] * (1.0 if bending else 0.0)
        G = {
            1: Nl0 * (4 * f1 - f2) + EIl * (4 * f1 + 2 * f2),  # dU/dphi_1
            2: Nl0 * (4 * f2 - f1) + EIl * (4 * f2 + 2 * f1),
        }
        ge = 0.0
        gd = {}
        for i in (1, 2):
            # phi = psi(|p|^2, a) p with p = e x d, a = e . d
            p, d = k[f"p{i}"], k[f"d{i}"]
            Gp = _dot(G[i], p)
            gp = k[f"psi{i}"][..., None] * G[i] + (2 * Gp * k[f"psi_s{i}"])[..., None] * p
            ga = (Gp * k[f"psi_a{i}"])[..., None]
            # dU/de = d x dU/dp + dU/da d, dU/dd = dU/dp x e + dU/da e
            ge = ge + _cross(d, gp) + ga * d
            gd[i] = _cross(gp, e) + ga * e
        # de/dc = (I - e e^T) / l
        gc = (Nax * np.ones_like(l))[..., None] * e + (ge - _dot(ge, e)[..., None] * e) / l[
            ..., None
        ]
        out = [-gc]
        for i in (1, 2):
            # dd = (J_l dr) x d with the left Jacobian J_l = I + b [r]x + c [r]x^2, so
            # dU/dr = J_l^T (d x dU/dd), J_l^T w = w - b r x w + c r x (r x w)
            r, b, cc = k[f"r{i}"], k[f"b{i}"], k[f"c{i}"]
            w = _cross(k[f"d{i}"], gd[i])
            rw = _cross(r, w)
            out.append(w - b[..., None] * rw + cc[..., None] * _cross(r, rw))
            if i == 1:
                out.append(gc)
        return np.concatenate(out, axis=-1)

    def _cr_steps(self, xe, cols):
        """Complex-step perturbations of ``xe`` for the element DOF positions ``cols``.

        The translations enter only through the chord ``c = c0 + u_2 - u_1``, so three steps
        along ``u_2`` give all six translation columns (``d/du_1 = -d/du_2``); each rotation
        column takes one step.  Returns ``(xc, trans, rot)``: the stacked complex states (steps
        first), whether the translations are among the steps, and the rotation positions."""
        trans = bool(np.isin(cols, (0, 1, 2, 6, 7, 8)).any())
        rot = [int(j) for j in cols if j in (3, 4, 5, 9, 10, 11)]
        steps = ([6, 7, 8] if trans else []) + rot
        E = np.zeros((len(steps), 12))
        E[np.arange(len(steps)), steps] = 1.0
        xc = xe[None].astype(complex) + 1j * _CSTEP * E.reshape(
            (len(steps),) + (1,) * (xe.ndim - 1) + (12,)
        )
        return xc, trans, rot

    def _cr_tangent(self, xe, columns=None, bending: bool = True, N=None):
        """Complex-step derivative of the analytic gradient: exact to rounding (no subtractive
        cancellation).  The translations enter only through the chord ``c = c0 + u_2 - u_1``,
        so three steps along ``u_2`` give all six translation columns (``dK/du_1 = -dK/du_2``);
        each rotation column takes one step.  ``columns`` (element DOF positions) limits the
        work to those columns and their transposed rows; other entries are then zero."""
        cols = np.arange(12) if columns is None else np.asarray(columns, dtype=np.int64)
        xc, trans, rot = self._cr_steps(xe, cols)
        dF = np.moveaxis(self._cr_force(xc, bending, N).imag / _CSTEP, 0, -1)  # (..., 12, steps)
        K = np.zeros(xe.shape + (12,))
        if trans:
            K[..., 6:9] = dF[..., :3]
            K[..., 0:3] = -dF[..., :3]
        if rot:
            K[..., rot] = dF[..., 3 if trans else 0 :]
        if columns is None:
            return 0.5 * (K + np.swapaxes(K, -1, -2))
        done = np.unique(np.concatenate([cols, [0, 1, 2, 6, 7, 8] if trans else []])).astype(int)
        Kc = K[..., :, done]
        K[..., done, :] = np.swapaxes(Kc, -1, -2)
        K[..., done[:, None], done[None, :]] = 0.5 * (
            Kc[..., done, :] + np.swapaxes(Kc[..., done, :], -1, -2)
        )
        return K

    def tangent_stiffness_columns(self, xe: np.ndarray, columns) -> np.ndarray:
        """:meth:`tangent_stiffness` restricted to the element DOF positions ``columns``.

        Entries in those rows or columns are exact; the others may be zero.  The solvers use it
        for the fast-DOF block (the co-rotational tangent is the expensive part of a step).
        """
        if self.frame == "corotational":
            return self._cr_tangent(xe, columns)
        return self.tangent_stiffness(xe)

    # -- stretching coordinates -------------------------------------------------------------------
    def axial_strain_gradient(self, xe: np.ndarray) -> np.ndarray:
        """Fixed frame: ``L^T (a + M q)``; co-rotational: the stretching force with the axial
        force ``1 / l0`` (no bending), analytic."""
        self._require_stretch()
        if self.frame == "corotational":
            return self._cr_force(xe, bending=False, N=1.0 / self.length)
        _, J = self._strain(self._q(xe), self._Mavg)
        return self._vec(J[..., 0, :])

    def axial_strain_hessian(self, xe: np.ndarray) -> np.ndarray:
        """Fixed frame: ``L^T M L`` (constant); co-rotational: the complex-step derivative of
        the analytic gradient (exact to rounding)."""
        self._require_stretch()
        if self.frame == "corotational":
            return self._cr_tangent(xe, bending=False, N=1.0 / self.length)
        H = self._mat(self._Mavg[:, 0])
        return np.broadcast_to(H, xe.shape + (xe.shape[-1],)).copy()

    # -- finite deflection -------------------------------------------------------------------------
    def axial_strain(self, xe: np.ndarray) -> np.ndarray:
        if self.frame == "corotational":
            return self._cr_state(xe)["eps"]
        eps, _ = self._strain(self._q(xe), self._Mavg)
        return eps[..., 0]

    def energy(self, xe: np.ndarray) -> np.ndarray:
        if self.frame == "corotational":
            return self._cr_energy(xe)
        q = self._q(xe)
        U = 0.5 * np.einsum("...ei,eij,...ej->...e", q, self._Kb, q)
        if self.EA is None:
            return U
        eps, _ = self._strain(q, self._M)
        return U + 0.5 * self.EA * self.length * np.einsum("g,...eg->...e", self._w, eps**2)

    def internal_force(self, xe: np.ndarray) -> np.ndarray:
        if self.frame == "corotational":
            return self._cr_force(xe)
        q = self._q(xe)
        fq = np.einsum("eij,...ej->...ei", self._Kb, q)
        if self.EA is not None:
            eps, J = self._strain(q, self._M)
            Ng = (self.EA * self.length)[:, None] * self._w * eps  # weighted axial force x dx
            fq = fq + np.einsum("...eg,...egi->...ei", Ng, J)
        return self._vec(fq)

    def tangent_stiffness(self, xe: np.ndarray) -> np.ndarray:
        if self.frame == "corotational":
            return self._cr_tangent(xe)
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
