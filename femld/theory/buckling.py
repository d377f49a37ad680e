r"""Exact thermal axial force of a hinged-hinged extensible filament held at fixed shortening.

Model
-----
A straight filament of length :math:`L` (bending rigidity :math:`EI`, stretching rigidity
:math:`EA`, thermal energy :math:`k_BT`) is hinged at both ends and its end-to-end distance is
clamped at :math:`L - \Delta`; the nominal compressive strain is :math:`\varepsilon = \Delta/L`.
With the axial displacement minimised out (uniform axial force) the energy of the transverse
deflection(s) :math:`w(x)` is

.. math::

    U = \frac12 \sum_\text{planes} \int_0^L EI\, w''^2\,dx
        + \frac{EA\,L}{2}\,(S - \varepsilon)^2,
    \qquad
    S = \frac1L \sum_\text{planes} \int_0^L \tfrac12 w'^2\,dx ,

where :math:`S` is the excess-length ("stored length") strain.  The axial force, positive in
compression, is :math:`F = EA(\varepsilon - S)`; this module computes its Boltzmann average
:math:`\langle F\rangle` exactly (no saddle-point approximation).  ``dim=2`` means one bending
plane, ``dim=3`` two independent identical planes.

Under bending alone (the Gaussian measure :math:`\langle\cdot\rangle_0`) the excess strain is a
weighted sum of independent :math:`\chi^2_1` variables, :math:`S = \sum_i g_i y_i^2` with
:math:`y_i \sim N(0, 1)`.  For the continuum, :math:`w = \sum_n a_n \sin(n\pi x/L)`,
:math:`\mathrm{var}(a_n) = 2k_BT/(EI\,L\,(n\pi/L)^4)` and

.. math::  g_n = \frac{(n\pi/L)^2}{4}\,\mathrm{var}(a_n) = \frac{k_BT\,L}{2\pi^2 EI\,n^2}.

For a finite-element mesh with bending stiffness :math:`K_b` and geometric matrix :math:`G`
(:math:`\tfrac12 q^T G q = \int \tfrac12 w'^2 dx`), :math:`q \sim N(0, k_BT K_b^{-1})` and the
:math:`g_i = k_BT\,\mu_i/(2L)` with :math:`G v = \mu K_b v`.

Method
------
With :math:`a = EA\,L/(2k_BT)` the partition function (up to a constant) is
:math:`Z(\varepsilon) = \langle e^{-a(S-\varepsilon)^2}\rangle_0` and
:math:`\langle F\rangle = -(k_BT/L)\,\partial_\varepsilon \ln Z`.  A Hubbard-Stratonovich
(Fourier) representation gives

.. math::

    Z(\varepsilon) = \frac{1}{\sqrt{4\pi a}} \int dk\; e^{-k^2/(4a) - ik\varepsilon}
        \prod_i (1 - 2ikg_i)^{-n_p/2},

(:math:`n_p = \dim - 1` planes).  The integrand is analytic for
:math:`\mathrm{Im}\,k > -1/(2g_\max)`, so the contour is moved to :math:`k = x - it^*` where
:math:`t^*` minimises the (convex) real exponent
:math:`\Psi(t) = t^2/(4a) - t\varepsilon - \tfrac{n_p}{2}\sum_i \ln(1 - 2tg_i)`.  On that line
the integrand is largest in modulus at :math:`x = 0` and real there, so no cancellation occurs
even deep in the post-buckling regime where :math:`Z` is exponentially small.  With
:math:`I(x)` the integrand divided by :math:`e^{\Psi(t^*)}`

.. math::

    \langle F\rangle = \frac{k_BT}{L}\left(t^* - \frac{\int_0^\infty x\,\mathrm{Im}\,I\,dx}
                                                       {\int_0^\infty \mathrm{Re}\,I\,dx}\right),

(:math:`t^* k_BT/L` itself is the mean-field / saddle-point force).  The two integrals are
evaluated with the trapezoidal rule on a smooth graded grid
:math:`u(x) = A\ln(1 + x/\sigma_0) + Bx` (spacing :math:`\sigma_0/A` at the peak, bounded by
:math:`1/B` far out), which converges exponentially for these analytic integrands; the relative
error is ~1e-10 at the default ``resolution`` (checked by doubling it in the tests).  Weights
with :math:`2g_i|k| \le 1/4` over the whole contour are summed with a power series in :math:`k`
(power sums :math:`P_m = \sum g_i^m`), which also lets the infinite tail of continuum modes
beyond ``n_modes`` be included exactly through Hurwitz zeta functions.

Truncation of the continuum mode sum
------------------------------------
Dropping the modes :math:`n > N` removes :math:`\sum_{n>N} g_n \approx k_BT L/(2\pi^2 EI\,N)`
from :math:`\langle S\rangle_0` (its variance, :math:`\propto N^{-3}`, is negligible), which
shifts the pre-buckling force by up to :math:`\Delta F/F_{c0} \approx n_p\,EA\,k_BT L^3/
(2\pi^4 EI^2 N)` (2.6e-4 per plane for :math:`EI/(k_BTL) = 100`, :math:`EA L/k_BT = 10^6`,
:math:`N = 2000`).  :func:`continuum_axial_force` therefore adds the tail analytically by default
(``tail=True``), making the continuum result exact up to ~1e-10.

Units: any consistent set; forces come out in units of :math:`EA` (= energy / length), strains
are dimensionless, :math:`g_i` are dimensionless (strain).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy import linalg, optimize, special

__all__ = [
    "bending_only_excess_strain_moments",
    "chi2_weights_continuum",
    "chi2_weights_discrete",
    "continuum_axial_force",
    "continuum_tail_power_sums",
    "discrete_axial_force",
    "hinged_beam_matrices",
    "mean_axial_force",
    "mean_excess_strain",
    "saddle_point_axial_force",
]

#: |2 g k| below which a weight is handled by the power series (over the whole contour)
_SERIES_RADIUS = 0.25
#: number of power-series terms (error <= _SERIES_RADIUS**_SERIES_ORDER ~ 1e-18 relative)
_SERIES_ORDER = 30
#: contour truncated where log|integrand| has dropped by this much below its peak
_LOG_CUTOFF = 46.0
#: grid grading: points per peak width (A) and per oscillation / Gaussian width (B)
_A_PEAK = 8.0
_B_OSC = 2.0
_B_GAUSS = 8.0
#: maximum number of (grid point x explicit weight) products evaluated at once
_CHUNK = 1 << 21

_DEFAULT_N_MODES = 2000


# --------------------------------------------------------------------------------------------
# weights
# --------------------------------------------------------------------------------------------
def chi2_weights_continuum(
    EI: float, L: float, kT: float, n_modes: int = _DEFAULT_N_MODES
) -> np.ndarray:
    r"""Chi-square weights of the excess strain of a continuum hinged-hinged beam (one plane).

    .. math::  g_n = \frac{k_BT\,L}{2\pi^2\,EI\,n^2}, \qquad n = 1, \dots, N,

    so that under bending alone :math:`S = \sum_n g_n y_n^2`, :math:`y_n \sim N(0,1)`.

    Parameters
    ----------
    EI : float
        Bending rigidity [energy x length].
    L : float
        Contour length [length].
    kT : float
        Thermal energy [energy].
    n_modes : int, optional
        Number of sine modes :math:`N` (default 2000).  See
        :func:`continuum_tail_power_sums` for the omitted modes.

    Returns
    -------
    ndarray, shape (n_modes,)
        :math:`g_n` (dimensionless strain), decreasing.
    """
    _check_positive(EI=EI, L=L, kT=kT)
    n = np.arange(1, int(n_modes) + 1, dtype=float)
    return kT * L / (2.0 * np.pi**2 * EI) / n**2


def continuum_tail_power_sums(
    EI: float, L: float, kT: float, n_modes: int, order: int = _SERIES_ORDER
) -> np.ndarray:
    r"""Power sums of the continuum weights omitted beyond ``n_modes`` (one plane).

    .. math::  P_m = \sum_{n > N} g_n^m = \Big(\frac{k_BT L}{2\pi^2 EI}\Big)^m \zeta(2m, N+1),
               \qquad m = 1, \dots, \text{order},

    with the Hurwitz zeta function :math:`\zeta(s, q) = \sum_{j\ge0} (j+q)^{-s}`.

    Returns
    -------
    ndarray, shape (order,)
        :math:`P_1, \dots, P_\text{order}` (underflow to 0 only where utterly negligible).
    """
    _check_positive(EI=EI, L=L, kT=kT)
    m = np.arange(1, int(order) + 1, dtype=float)
    c = kT * L / (2.0 * np.pi**2 * EI)
    # c^m * zeta(2m, N+1), formed in logs to avoid premature underflow
    z = special.zeta(2.0 * m, float(n_modes) + 1.0)
    with np.errstate(divide="ignore"):
        return np.exp(m * np.log(c) + np.log(z))


def chi2_weights_discrete(Kb: ArrayLike, G: ArrayLike, L: float, kT: float) -> np.ndarray:
    r"""Chi-square weights of the excess strain of a finite element model (one plane).

    For :math:`q \sim N(0, k_BT K_b^{-1})` and :math:`S = \frac{1}{2L} q^T G q`,
    :math:`S = \sum_i g_i y_i^2` with

    .. math::  g_i = \frac{k_BT}{2L}\,\mu_i, \qquad G v_i = \mu_i K_b v_i .

    Parameters
    ----------
    Kb : array_like, shape (n, n)
        Bending stiffness of one plane, symmetric positive definite (constraints eliminated)
        [energy / DOF^2].
    G : array_like, shape (n, n)
        Geometric matrix, symmetric positive semi-definite, with
        :math:`\tfrac12 q^TGq = \int\tfrac12 w'^2 dx` [length / DOF^2].
    L : float
        Contour length (the strain reference length).
    kT : float
        Thermal energy.

    Returns
    -------
    ndarray, shape (n,)
        Weights in decreasing order (round-off negatives clipped to 0).
    """
    _check_positive(L=L, kT=kT)
    Kb = np.asarray(Kb, dtype=float)
    G = np.asarray(G, dtype=float)
    if Kb.ndim != 2 or Kb.shape[0] != Kb.shape[1] or G.shape != Kb.shape:
        raise ValueError(f"Kb and G must be square and of equal shape, got {Kb.shape}, {G.shape}")
    mu = linalg.eigh(0.5 * (G + G.T), 0.5 * (Kb + Kb.T), eigvals_only=True)
    return np.clip(kT * mu[::-1] / (2.0 * L), 0.0, None)


def hinged_beam_matrices(n_elements: int, L: float, EI: float) -> tuple[np.ndarray, np.ndarray]:
    r"""Bending and geometric matrices of a hinged-hinged beam of cubic Hermite elements.

    ``n_elements`` equal elements of length :math:`h = L/n`; DOFs per node :math:`(w,
    \theta = w')`, ordered node by node; the end deflections :math:`w_0, w_n` are eliminated
    (end rotations free), leaving :math:`2n` DOFs.  Element matrices

    .. math::

        K_e = \frac{EI}{h^3}\begin{bmatrix}12&6h&-12&6h\\6h&4h^2&-6h&2h^2\\
              -12&-6h&12&-6h\\6h&2h^2&-6h&4h^2\end{bmatrix},\quad
        G_e = \frac{1}{30h}\begin{bmatrix}36&3h&-36&3h\\3h&4h^2&-3h&-h^2\\
              -36&-3h&36&-3h\\3h&-h^2&-3h&4h^2\end{bmatrix},

    so :math:`\tfrac12 q^TK_bq = \int\tfrac12 EI w''^2dx` and
    :math:`\tfrac12 q^TGq = \int\tfrac12 w'^2dx` for the Hermite interpolant.

    Returns
    -------
    Kb, G : ndarray, shape (2n, 2n)
    """
    n = int(n_elements)
    if n < 1:
        raise ValueError("n_elements must be >= 1")
    _check_positive(L=L, EI=EI)
    h = L / n
    Ke = (EI / h**3) * np.array(
        [
            [12.0, 6 * h, -12.0, 6 * h],
            [6 * h, 4 * h**2, -6 * h, 2 * h**2],
            [-12.0, -6 * h, 12.0, -6 * h],
            [6 * h, 2 * h**2, -6 * h, 4 * h**2],
        ]
    )
    Ge = (1.0 / (30.0 * h)) * np.array(
        [
            [36.0, 3 * h, -36.0, 3 * h],
            [3 * h, 4 * h**2, -3 * h, -(h**2)],
            [-36.0, -3 * h, 36.0, -3 * h],
            [3 * h, -(h**2), -3 * h, 4 * h**2],
        ]
    )
    ndof = 2 * (n + 1)
    dofs = 2 * np.arange(n)[:, None] + np.arange(4)[None, :]  # (n, 4)
    rows, cols = dofs[:, :, None], dofs[:, None, :]
    K = np.zeros((ndof, ndof))
    Gm = np.zeros((ndof, ndof))
    np.add.at(K, (rows, cols), Ke)
    np.add.at(Gm, (rows, cols), Ge)
    free = np.delete(np.arange(ndof), [0, 2 * n])
    return K[np.ix_(free, free)], Gm[np.ix_(free, free)]


def bending_only_excess_strain_moments(
    weights: ArrayLike, dim: int = 2, tail_power_sums: ArrayLike | None = None
) -> tuple[float, float]:
    r"""Mean and variance of the excess strain under bending alone (no stretching coupling).

    .. math::  \langle S\rangle_0 = n_p \sum_i g_i, \qquad
               \mathrm{var}_0(S) = 2 n_p \sum_i g_i^2, \qquad n_p = \dim - 1 .

    ``tail_power_sums`` (:math:`P_1, P_2, \dots` of omitted weights) are added if given.
    """
    g = _clean_weights(weights)
    n_p = _n_planes(dim)
    s1, s2 = float(g.sum()), float((g**2).sum())
    if tail_power_sums is not None:
        P = np.asarray(tail_power_sums, dtype=float)
        s1 += float(P[0]) if P.size > 0 else 0.0
        s2 += float(P[1]) if P.size > 1 else 0.0
    return n_p * s1, 2.0 * n_p * s2


# --------------------------------------------------------------------------------------------
# the exact average
# --------------------------------------------------------------------------------------------
class _Spectrum:
    """Weights split into explicit ones and a power series, for contour radius ``W``."""

    def __init__(self, g: np.ndarray, tail: np.ndarray | None, W: float, n_p: int):
        self.W = W
        self.n_p = n_p
        thresh = _SERIES_RADIUS / (2.0 * W)
        self.g = g[g > thresh]  # explicit, decreasing
        small = g[g <= thresh]
        order = _SERIES_ORDER if tail is None else max(_SERIES_ORDER, tail.size)
        m = np.arange(1, order + 1, dtype=float)
        # normalised power sums q_m = sum (2 W g)^m  (all terms <= radius^m)
        q = ((2.0 * W * small)[None, :] ** m[:, None]).sum(axis=1) if small.size else 0.0 * m
        if tail is not None and tail.size:
            # (2W)^m P_m formed in logs (either factor alone may over/underflow)
            idx = np.nonzero(tail > 0)[0]
            q[idx] += np.exp(m[idx] * np.log(2.0 * W) + np.log(tail[idx]))
        self.q = q
        self.m = m
        self.has_series = bool(np.any(q != 0.0))
        # coefficients in tau = w / W:  Lam = sum c_m tau^m, Lam' = sum d_m tau^(m-1),
        # Lam'' = sum e_m tau^(m-2)
        self.c = np.concatenate([[0.0], q / (2.0 * m)])
        self.d = q / (2.0 * W)
        self.e = ((m - 1.0) * q / (2.0 * W**2))[1:]

    def dpsi_series(self, t: float) -> tuple[float, float]:
        """(Lam'(t), Lam''(t)) of the series part (real t)."""
        if not self.has_series:
            return 0.0, 0.0
        tau = t / self.W
        P = np.polynomial.polynomial.polyval
        return float(P(tau, self.d)), float(P(tau, self.e))

    def lam_series_diff(self, t: float, x: np.ndarray) -> np.ndarray:
        """Lam(t + i x) - Lam(t) of the series part."""
        if not self.has_series:
            return np.zeros(x.shape, dtype=complex)
        P = np.polynomial.polynomial.polyval
        return P((t + 1j * x) / self.W, self.c) - P(t / self.W, self.c)


def _force_one(
    g: np.ndarray,
    tail: np.ndarray | None,
    tail_gmax: float,
    a: float,
    eps: float,
    n_p: int,
    resolution: float,
) -> tuple[float, float]:
    """Return (t*, t* - Jn/D) in units of 1/(strain) (force = kT/L * value)."""
    sum_g = float(g.sum()) + (float(tail[0]) if tail is not None and tail.size else 0.0)
    g_max = max(float(g[0]) if g.size else 0.0, tail_gmax)
    if g_max <= 0.0:  # no fluctuations: F = EA eps
        return 2.0 * a * eps, 2.0 * a * eps

    # bracket of the saddle t*:  Psi'(lo) < 0 < Psi'(hi)
    lo = min(0.0, 2.0 * a * (eps - n_p * sum_g)) - 1.0
    t_pole = 1.0 / (2.0 * g_max)
    hi = 2.0 * a * eps if 2.0 * a * eps < t_pole else t_pole * (1.0 - 1e-12)
    X0 = np.sqrt(4.0 * a * _LOG_CUTOFF)
    W = float(np.hypot(max(abs(lo), abs(hi)), X0))
    sp = _Spectrum(g, tail, W, n_p)
    if tail is not None and 2.0 * W * tail_gmax > _SERIES_RADIUS:
        raise ValueError(
            "the omitted (tail) weights are too large for the power series at these parameters; "
            "keep more weights explicit (increase n_modes)"
        )
    ge = sp.g

    def dpsi(t: float) -> float:
        s_ser, _ = sp.dpsi_series(t)
        return t / (2.0 * a) - eps + n_p * (float(np.sum(ge / (1.0 - 2.0 * t * ge))) + s_ser)

    tstar = optimize.brentq(dpsi, lo, hi, xtol=1e-13 * max(1.0, abs(hi)), rtol=1e-14, maxiter=500)
    delta = 1.0 - 2.0 * tstar * ge  # > 0
    _, ser2 = sp.dpsi_series(tstar)
    psi2 = 1.0 / (2.0 * a) + n_p * (float(np.sum(2.0 * ge**2 / delta**2)) + ser2)
    sigma = 1.0 / np.sqrt(psi2)
    dist = t_pole - tstar  # distance of the nearest singularity from the contour
    sigma0 = min(sigma, dist)
    omega = abs(eps - tstar / (2.0 * a))  # = n_p S(t*): phase velocity of the far tail

    # truncation of the contour: |I(x)| <= exp(mod(x)), decreasing
    theta = 2.0 * ge / delta

    def logmod(x: float) -> float:
        return -x * x / (4.0 * a) - 0.25 * n_p * float(np.sum(np.log1p((theta * x) ** 2)))

    if logmod(X0) < -_LOG_CUTOFF:
        X = optimize.brentq(lambda x: logmod(x) + _LOG_CUTOFF, 0.0, X0, xtol=1e-6 * X0)
    else:
        X = X0

    # graded grid u(x) = A asinh(x/sigma0) + B x (odd in x, so the half-line trapezoidal rule
    # equals the full-line one and converges exponentially), unit steps in u
    A = _A_PEAK * resolution
    B = resolution * (_B_OSC * omega + _B_GAUSS / np.sqrt(2.0 * a))
    u_max = A * np.arcsinh(X / sigma0) + B * X
    n_pts = int(np.ceil(u_max)) + 1
    u = np.arange(n_pts, dtype=float)
    x = _invert_grid(u, A, B, sigma0)
    jac = 1.0 / (A / np.sqrt(sigma0**2 + x**2) + B)
    wq = jac.copy()
    wq[0] *= 0.5

    D = 0.0
    Jn = 0.0
    block = max(1, _CHUNK // max(1, ge.size))
    lin = tstar / (2.0 * a) - eps
    for s in range(0, n_pts, block):
        xs = x[s : s + block]
        logI = -xs * xs / (4.0 * a) + 1j * xs * lin
        if ge.size:
            logI = logI - 0.5 * n_p * np.log(1.0 - 1j * np.outer(xs, theta)).sum(axis=1)
        logI = logI + n_p * sp.lam_series_diff(tstar, xs)
        I = np.exp(logI)
        D += float(np.dot(wq[s : s + block], I.real))
        Jn += float(np.dot(wq[s : s + block] * xs, I.imag))
    return tstar, tstar - Jn / D


def _invert_grid(u: np.ndarray, A: float, B: float, s0: float) -> np.ndarray:
    """Solve A asinh(x/s0) + B x = u for x >= 0 (Newton; the map is concave increasing)."""
    x = np.minimum(s0 * np.sinh(np.minimum(u / A, 700.0)), u / B)  # upper bound of the root
    for _ in range(100):
        f = A * np.arcsinh(x / s0) + B * x - u
        x_new = np.maximum(x - f / (A / np.sqrt(s0**2 + x**2) + B), 0.0)
        done = np.all(np.abs(x_new - x) <= 1e-15 * (x_new + s0))
        x = x_new
        if done:
            break
    return x


def _prepare(weights, tail_power_sums):
    g = _clean_weights(weights)
    tail = None
    tail_gmax = 0.0
    if tail_power_sums is not None:
        tail = np.asarray(tail_power_sums, dtype=float).ravel()
        if np.any(tail < 0) or not np.all(np.isfinite(tail)):
            raise ValueError("tail_power_sums must be finite and non-negative")
        m = np.arange(1, tail.size + 1)
        nz = tail > 0
        if np.any(nz):
            # g_max^m <= P_m for every m: the tightest bound from the available sums
            tail_gmax = float(np.min(tail[nz] ** (1.0 / m[nz])))
    return g, tail, tail_gmax


def _evaluate(weights, EA, L, kT, eps, dim, tail_power_sums, resolution, which):
    _check_positive(EA=EA, L=L, kT=kT, resolution=resolution)
    n_p = _n_planes(dim)
    g, tail, tail_gmax = _prepare(weights, tail_power_sums)
    a = EA * L / (2.0 * kT)
    eps_arr = np.asarray(eps, dtype=float)
    out = np.empty(eps_arr.shape)
    for idx, e in np.ndenumerate(eps_arr):
        tstar, t_exact = _force_one(g, tail, tail_gmax, a, float(e), n_p, resolution)
        out[idx] = (t_exact if which == "exact" else tstar) * kT / L
    return out if out.ndim else float(out)


def mean_axial_force(
    weights: ArrayLike,
    EA: float,
    L: float,
    kT: float,
    eps: ArrayLike,
    dim: int = 2,
    *,
    tail_power_sums: ArrayLike | None = None,
    resolution: float = 1.0,
) -> float | np.ndarray:
    r"""Exact thermal average of the axial force at fixed nominal compressive strain.

    .. math::

        \langle F\rangle = EA\,
        \frac{\langle(\varepsilon - S)\,e^{-a(S-\varepsilon)^2}\rangle_0}
             {\langle e^{-a(S-\varepsilon)^2}\rangle_0}
        = -\frac{k_BT}{L}\,\frac{\partial}{\partial\varepsilon}
          \ln\big\langle e^{-a(S-\varepsilon)^2}\big\rangle_0,
        \qquad a = \frac{EA\,L}{2k_BT},

    with :math:`S = \sum_\text{planes}\sum_i g_i y_i^2` under the bending-only measure
    (see the module docstring for the contour-integral method).

    Parameters
    ----------
    weights : array_like, shape (n,)
        Chi-square weights :math:`g_i` of one plane (zeros are ignored).
    EA : float
        Stretching rigidity [force].
    L : float
        Contour length [length].
    kT : float
        Thermal energy [energy].
    eps : float or array_like
        Nominal compressive strain :math:`\varepsilon = \Delta/L` (negative: extension).
    dim : {2, 3}
        2: one bending plane; 3: two identical independent planes (weights doubled).
    tail_power_sums : array_like, optional
        Power sums :math:`P_m = \sum_j g_j^m`, :math:`m = 1, 2, \dots` of further weights not
        listed in ``weights`` (e.g. :func:`continuum_tail_power_sums`); they must be small
        (:math:`2|k|g_j \le 1/4` on the contour, else ``ValueError``) and enough terms must be
        given (missing ones are taken as 0).
    resolution : float, optional
        Multiplies the quadrature point density (default 1: relative error ~1e-10).

    Returns
    -------
    float or ndarray
        :math:`\langle F\rangle` [units of EA], compression positive; same shape as ``eps``.
    """
    return _evaluate(weights, EA, L, kT, eps, dim, tail_power_sums, resolution, "exact")


def saddle_point_axial_force(
    weights: ArrayLike,
    EA: float,
    L: float,
    kT: float,
    eps: ArrayLike,
    dim: int = 2,
    *,
    tail_power_sums: ArrayLike | None = None,
) -> float | np.ndarray:
    r"""Mean-field (saddle-point) axial force, for comparison with :func:`mean_axial_force`.

    :math:`F_\text{sp}` solves :math:`F/EA = \varepsilon - n_p\sum_i g_i/(1 - 2g_iF L/k_BT)`
    with :math:`F < k_BT/(2 L g_\max)` (for the continuum: :math:`F/EA = \varepsilon -
    \sum_n \frac{k_BT}{L}\frac{n_p}{EI (n\pi/L)^2 - F}`, the classical result).
    """
    return _evaluate(weights, EA, L, kT, eps, dim, tail_power_sums, 1.0, "saddle")


def mean_excess_strain(
    weights: ArrayLike,
    EA: float,
    L: float,
    kT: float,
    eps: ArrayLike,
    dim: int = 2,
    *,
    tail_power_sums: ArrayLike | None = None,
    resolution: float = 1.0,
) -> float | np.ndarray:
    r"""Exact thermal average of the excess strain, :math:`\langle S\rangle = \varepsilon -
    \langle F\rangle/EA` (summed over planes).  Arguments as :func:`mean_axial_force`."""
    F = mean_axial_force(
        weights, EA, L, kT, eps, dim, tail_power_sums=tail_power_sums, resolution=resolution
    )
    return np.asarray(eps, dtype=float) - F / EA if np.ndim(F) else float(eps) - F / EA


def continuum_axial_force(
    eps: ArrayLike,
    EI: float,
    EA: float,
    L: float,
    kT: float,
    dim: int = 2,
    n_modes: int = _DEFAULT_N_MODES,
    *,
    tail: bool = True,
    resolution: float = 1.0,
) -> float | np.ndarray:
    r"""Exact :math:`\langle F\rangle` of the continuum hinged-hinged filament.

    Uses :func:`chi2_weights_continuum` with ``n_modes`` modes plus, if ``tail`` is true
    (default), all the remaining modes :math:`n > N` through their Hurwitz-zeta power sums, so
    the result is that of the infinite mode sum.  With ``tail=False`` the truncation error is
    :math:`\lesssim n_p EA\,k_BT L/(2\pi^2EI\,N)` in force (see module docstring).
    Reference scales: :math:`F_{c0} = \pi^2EI/L^2`, :math:`\varepsilon_{c0} = \pi^2EI/(EA\,L^2)`.

    Returns
    -------
    float or ndarray
        :math:`\langle F\rangle`, compression positive, shape of ``eps``.
    """
    g = chi2_weights_continuum(EI, L, kT, n_modes)
    P = continuum_tail_power_sums(EI, L, kT, n_modes) if tail else None
    return mean_axial_force(g, EA, L, kT, eps, dim, tail_power_sums=P, resolution=resolution)


def discrete_axial_force(
    eps: ArrayLike,
    Kb: ArrayLike,
    G: ArrayLike,
    EA: float,
    L: float,
    kT: float,
    dim: int = 2,
    *,
    resolution: float = 1.0,
) -> float | np.ndarray:
    r"""Exact :math:`\langle F\rangle` of a finite element model (weights from
    :func:`chi2_weights_discrete`; ``Kb``, ``G`` of one plane; ``dim=3`` uses two identical
    planes)."""
    g = chi2_weights_discrete(Kb, G, L, kT)
    return mean_axial_force(g, EA, L, kT, eps, dim, resolution=resolution)


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------
def _check_positive(**kw: float) -> None:
    for name, v in kw.items():
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be finite and positive, got {v!r}")


def _n_planes(dim: int) -> int:
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3, got {dim!r}")
    return int(dim) - 1


def _clean_weights(weights: ArrayLike) -> np.ndarray:
    g = np.asarray(weights, dtype=float).ravel()
    if not np.all(np.isfinite(g)) or np.any(g < 0):
        raise ValueError("weights must be finite and non-negative")
    return np.sort(g[g > 0])[::-1]
