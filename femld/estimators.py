r"""Low-variance estimators of thermal averages: zero-variance (Stein) control variates.

Under the Boltzmann distribution ``p(s) ~ exp(-U_eff(s) / kT)`` of the slow DOFs ``s`` (the
drag-free DOFs held at their equilibrium ``a*(s)``, ``U_eff(s) = U(s, a*(s)) - f . x``), every
observable ``O`` can be replaced by

.. math:: \tilde O(q) = O(q) + r(q) \cdot y, \qquad r = f - P^T \nabla U ,

with ``y`` any constant vector: integrating by parts, ``E[r_s . y_s] = -kT E[div y_s] = 0``
(the density vanishes at infinity, the model being constrained), and the fast rows of ``r`` are
zero on the sampled states.  The choice

.. math:: y = K_t(q_0)^{-1}\, \nabla_q O(q_0)

(``q_0`` the athermal equilibrium, ``K_t`` the reduced tangent there) makes ``r . y`` the
negative of the harmonic part of the fluctuation of ``O``: near ``q_0``, ``r ~ -H ds`` and
``O ~ O_0 + dO/ds . ds`` with ``H`` the Schur complement of ``K_t`` on the slow block, and block
elimination gives ``y_s = H^{-1} dO/ds`` (total derivative, fast DOFs condensed).  What is left
is the anharmonic part, ``O(kT)`` smaller in relative terms; on a linear model and a linear
observable the estimator is constant.

Validity: the identity is an equilibrium statement.  It holds for exact stationary samples of
``exp(-U_eff / kT)``: the ``metropolis`` integrator, and on linear models the ``implicit``
integrator with consistent noise and ``theta = 1/2`` or ``stationary: exact``, after burn-in.
A biased integrator (``euler-maruyama``, ``implicit`` on a nonlinear model) samples another
distribution, and the estimator's mean is shifted by that distribution's ``<r . y>`` (of the
order of the integrator's own bias); :func:`zero_variance_valid` says which case a run is in.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .assembly import ForceEvaluator, tangent_stiffness
from .errors import ModelError
from .linalg import sparse_lu

__all__ = [
    "AthermalExpansion",
    "ShellDilation",
    "ZeroVariance",
    "fd_gradient",
    "zero_variance_valid",
]

#: tangents whose condition number times the machine epsilon exceeds this are singular for
#: the purpose of the solve ``K_t y = grad O`` (the solution has no correct digit left)
SINGULAR_EPS_COND = 1e-2
#: up to this many reduced DOFs the tangent is checked densely (2-norm condition number)
DENSE_CHECK_MAX = 600


def _fix_hint(key: str) -> str:
    base = key.removesuffix(":zv")
    return f"drop 'estimator: zero-variance' from that observe entry (observing {base} plainly)"


class AthermalExpansion:
    r"""The athermal equilibrium of a thermal model and its factorised reduced tangent.

    Shared by the zero-variance estimators of one compile: the static solve, the tangent and
    its factorisation happen once, each observable then costs one gradient and one solve.

    Parameters
    ----------
    model : Model
        A compiled model with a thermal bath.
    key : str
        Summary key of the observable that asked for the expansion (named in errors).
    q0 : ndarray (n_red,), optional
        The equilibrium to expand about, when the caller already has it (a strain sweep's
        continuation solution: Newton from the affine start fails at large strain).

    Attributes
    ----------
    q0 : ndarray (n_red,)
        Athermal equilibrium: the given ``q0``, else the stable minimum of
        :func:`femld.start.athermal_equilibrium` (Newton from :meth:`Model.initial_q`, a
        saddle left along its softest mode; on the linear path ``K q0 = f``).
    K : scipy.sparse.csc_matrix (n_red, n_red)
        Reduced tangent ``K_t(q0)`` [force / length for translations].
    fast : ndarray of int
        Drag-free DOFs (:attr:`Model.fast_axial`), held at equilibrium by the integrators:
        their residual rows vanish on sampled states, so they carry no control variate.

    Raises
    ------
    ModelError
        Without a bath (nothing fluctuates), when the static solve fails, or when ``K_t(q0)``
        is singular.
    """

    def __init__(self, model, key: str = "the observable", q0: np.ndarray | None = None):
        from .start import athermal_equilibrium
        from .static import ConvergenceError

        self.model = model
        if model.bath is None:
            raise ModelError(
                f"observe: {key} asks for estimator: zero-variance, which removes thermal "
                "fluctuations from the estimate, but the model has no bath: at zero "
                "temperature nothing fluctuates and there is nothing to reduce; add "
                "model.bath: {kT: ..., xi: ...} or " + _fix_hint(key)
            )
        try:
            self.q0 = np.asarray(athermal_equilibrium(model) if q0 is None else q0, float)
        except ConvergenceError as e:
            raise ModelError(
                f"observe: {key} (estimator: zero-variance) expands about the athermal "
                f"equilibrium, which Newton's method did not find ({e}); " + _fix_hint(key)
            ) from None
        K = model.K if model.linear else tangent_stiffness(model, self.q0)
        self.K = sp.csc_matrix(K)
        self.fast = np.asarray(model.fast_axial, dtype=np.int64)
        self._forces = ForceEvaluator(model)
        #: the stiff filaments' dilation control (:class:`ShellDilation`), None where the model
        #: has no anchored stretching shell
        self.dilation = ShellDilation.build(self)
        #: why ``K_t(q0)`` cannot be used (singular), or None; with a dilation control the
        #: estimator then uses it alone (``y = 0``)
        self.singular = None
        try:
            self._lu = self._factorise(key)
        except ModelError as e:
            if self.dilation is None:
                raise
            self._lu, self.singular = None, str(e)

    def _factorise(self, key: str):
        """Sparse LU of ``K_t(q0)``, refused (ModelError) when the tangent is singular."""
        n = self.K.shape[0]
        try:
            lu = sparse_lu(self.K)
        except RuntimeError:  # exactly singular pivot
            lu, cond = None, np.inf
        else:
            if n <= DENSE_CHECK_MAX:
                cond = float(np.linalg.cond(self.K.toarray()))
            else:  # Hager-Higham estimate of ||K^-1||_1: a few solves with the factors
                inv = spla.LinearOperator(
                    self.K.shape,
                    matvec=lu.solve,
                    rmatvec=lambda v: lu.solve(v, trans="T"),
                    dtype=float,
                )
                cond = float(abs(self.K).sum(axis=0).max()) * float(spla.onenormest(inv))
        if lu is None or not (np.isfinite(cond) and cond * np.finfo(float).eps < SINGULAR_EPS_COND):
            raise ModelError(
                f"observe: {key} (estimator: zero-variance) solves K_t(q0) y = grad O with "
                "the tangent stiffness at the athermal equilibrium q0, but that tangent is "
                f"singular (condition number {cond:.3g}): the equilibrium is marginally "
                "stable (a zero-energy mechanism or a buckling point), so the harmonic "
                "expansion it rests on does not exist; add supports or crosslinks that remove "
                "the soft mode, move the load or strain off the critical value, or "
                + _fix_hint(key)
            )
        return lu

    def residual(self, q: np.ndarray) -> np.ndarray:
        """``r(q) = f - P^T grad U(P q + x0)`` for reduced states ``q`` (B, n_red) [force]."""
        return self._forces.residual(q)

    def solve(self, g: np.ndarray) -> np.ndarray:
        """``K_t(q0)^{-1} g`` for one reduced vector ``g`` (n_red,); zero where ``K_t(q0)`` is
        singular (the dilation control is then the only one)."""
        if self._lu is None:
            return np.zeros_like(np.asarray(g, float))
        return self._lu.solve(np.asarray(g, float))

    def reduced(self, x: np.ndarray) -> np.ndarray:
        """``q = P^T (x - x0)`` for full displacements ``x`` (B, n_full); P is orthonormal."""
        return np.asarray((self.model.P.T @ (x - self.model.x0).T).T)


class ShellDilation:
    r"""Stein control variate along the dilation of stiff filaments held at both ends.

    A stretching shell anchored at both ends (:class:`femld.stiff.StretchCoordinates`,
    ``anchored``; e.g. a filament between two supports) changes only through the stored length
    of its bending: in the fixed frame, exactly ``dc_j = c_j - c_ref_j = q_j^T H_j q_j / 2``
    on its slow DOFs ``q_j`` (``n_j`` of them), with ``H_j`` the constant strain Hessian.  The
    dilation field ``a_j = q_j / (2 dc_j)`` has ``grad c_j . a_j = 1`` and ``div a_j = (n_j - 2)
    / (2 dc_j)``, so for any constant ``beta_j`` and exact samples of ``exp(-U_eff / kT)``

    .. math:: E[\,\beta_j\,(r \cdot a_j + kT\, \nabla\cdot a_j)\,] = 0,
              \qquad r \cdot a_j = -k_j c_j - \nabla U_\text{rest} \cdot a_j,

    and its stiff part ``-k_j c_j`` cancels the thermal tension noise of an observable whose
    change per unit ``c_j`` is ``k_j beta_j`` (``beta_j = grad O(q_0) . a_j(q_0) / k_j``, the
    fast DOFs following): the axial force of a filament of ``EA L / kT = 1e9`` loses its
    ``(kT EA / L)^{1/2}`` noise, and what is left is the bending energy's, ``(n_j / 2)^{1/2} kT
    / dc_j``.  The weight ``gamma_j = 1 / (1 + (n_j / 2) (sigma_j / dc_j(q_0))^2)`` is the ratio
    of the two variances (``sigma_j = (kT / k_j)^{1/2}``): about 1 on thin shells, small on a
    taut filament whose stored length is a few widths.  The ``r . y`` control's own stiff part is
    taken out along ``a_j`` in the same proportion, so the field is ``v = y + sum_j gamma_j
    (beta_j - grad c_j . y) a_j`` and the control ``r . v + kT div v``, exactly zero-mean.

    Available for elements with a quadratic strain (fixed frame) and anchored shells with
    pairwise disjoint DOFs (:meth:`build` returns None otherwise).
    """

    def __init__(self, groups, supports, hessians, gamma, stiffness, kT, q0, fast, fast_response):
        self.groups = groups
        self._fast = fast
        self.supports = supports
        self.hessians = hessians  # H_j on the support (n_j, n_j)
        self.gamma = gamma
        self.stiffness = stiffness
        self.kT = float(kT)
        self.q0 = q0
        self._X = fast_response  # callable: slow displacement (n_red,) -> fast response

    @classmethod
    def build(cls, expansion) -> ShellDilation | None:
        from .assembly import TangentAssembler
        from .stiff import stretch_coordinates

        model = expansion.model
        el = model.elements
        if (
            model.linear
            or model.bath is None
            or not el.stretch_coordinates
            or not el.quadratic_strain
        ):
            return None
        n = model.n_red
        F = expansion.fast
        S = np.setdiff1d(np.arange(n), F)
        sc = stretch_coordinates(model, S, F)
        if sc is None or not sc.anchored.any():
            return None
        ta = TangentAssembler(model)
        He = el.axial_strain_hessian(sc.element_dofs(np.zeros((1, n))))
        W = sc.weights.toarray()
        groups, supports, hessians = [], [], []
        used = np.zeros(n, bool)
        for j in np.flatnonzero(sc.anchored):
            H = ta.assemble_dense(He * W[j][None, :, None, None])[0]
            supp = np.flatnonzero(np.abs(H).sum(axis=1) > 0)
            if np.isin(supp, F).any() or used[supp].any():
                continue  # a drag-free DOF in the strain, or DOFs shared with another shell
            used[supp] = True
            groups.append(j)
            supports.append(supp)
            hessians.append(H[np.ix_(supp, supp)])
        if not groups:
            return None
        kT = float(model.bath.kT)
        q0 = expansion.q0
        sigma = sc.sigma(kT)
        gamma = []
        for j, supp, H in zip(groups, supports, hessians, strict=True):
            dc0 = 0.5 * q0[supp] @ H @ q0[supp]
            ratio = sigma[j] / dc0 if dc0 > 0 else np.inf
            gamma.append(1.0 / (1.0 + 0.5 * len(supp) * ratio**2))
        K = expansion.K.tocsc()
        if len(F):
            Kff = sparse_lu(K[F][:, F].tocsc())
            Kfs = K[F][:, S]

            def fast_response(v):
                return -Kff.solve(np.asarray(Kfs @ v[S]).ravel())

        else:

            def fast_response(v):
                return np.zeros(0)

        return cls(
            groups,
            supports,
            hessians,
            np.array(gamma),
            sc.stiffness[groups],
            kT,
            q0,
            F,
            fast_response,
        )

    def coefficients(self, grad: np.ndarray, y: np.ndarray) -> dict:
        """``beta_j`` of an observable of gradient ``grad`` at ``q_0`` (n_red,) and ``H_j y_j``
        of its ``r . y`` control, for :meth:`term`."""
        beta, hy = [], []
        for supp, H, k in zip(self.supports, self.hessians, self.stiffness, strict=True):
            dc0 = 0.5 * self.q0[supp] @ H @ self.q0[supp]
            a = np.zeros(len(self.q0))
            if dc0 > 0:
                a[supp] = self.q0[supp] / (2.0 * dc0)
            beta.append(0.0 if dc0 <= 0 else self._directional(grad, a, k))
            hy.append(H @ y[supp])
        return {"beta": np.array(beta), "hy": hy}

    def _directional(self, grad, a, k) -> float:
        """``grad . a~ / k`` with ``a~`` the slow field ``a`` and its fast response."""
        full = a.copy()
        fast = self._X(a)
        if fast.size:
            full[self._fast] = fast
        return float(grad @ full) / float(k)

    def term(self, q: np.ndarray, r: np.ndarray, coef: dict) -> np.ndarray:
        """The control ``sum_j gamma_j [(beta_j - s_j) r . a_j + kT (beta_j (n_j - 2) - s_j
        (n_j - 1)) / (2 dc_j)]`` (B,), ``s_j = grad c_j . y``, at reduced states ``q``, residuals
        ``r`` (B, n_red)."""
        out = np.zeros(q.shape[0])
        for supp, H, g, b, hy in zip(
            self.supports, self.hessians, self.gamma, coef["beta"], coef["hy"], strict=True
        ):
            if g == 0.0:
                continue
            qs = q[:, supp]
            dc = 0.5 * np.einsum("bi,ij,bj->b", qs, H, qs)
            with np.errstate(all="ignore"):
                ra = np.einsum("bi,bi->b", r[:, supp], qs) / (2.0 * dc)
                s = qs @ hy
                nj = len(supp)
                t = (b - s) * ra + self.kT * (b * (nj - 2) - s * (nj - 1)) / (2.0 * dc)
            out += g * np.where(dc > 0, t, 0.0)
        return out


def _dof_scales(model) -> np.ndarray:
    """Natural size of each reduced DOF: 1 for rotations [rad], the mean element length for
    translations [length]."""
    rot = np.zeros(model.n_full)
    nodes = np.arange(model.n_full // model.node_dofs) * model.node_dofs
    for c in model.elements.rotation_dofs:
        rot[nodes + c] = 1.0
    is_rot = np.asarray(abs(model.P).T @ rot) > 0
    return np.where(is_rot, 1.0, float(np.mean(model.elements.length)))


def fd_gradient(
    model,
    fn: Callable[[np.ndarray], np.ndarray],
    q: np.ndarray,
    rel: float = 1e-6,
    block_floats: int = 4_000_000,
) -> np.ndarray:
    r"""Central finite-difference gradient ``dO/dq`` of ``fn(x)`` at the reduced state ``q``.

    .. math:: \partial_i O \approx [O(q + h_i e_i) - O(q - h_i e_i)] / (2 h_i), \quad
              h_i = \mathrm{rel}\,(\ell_i + |q_i|),

    with ``l_i`` the natural size of DOF ``i`` (1 rad for rotations, the mean element length
    for translations).  Partial derivatives: every other DOF, fast ones included, is held
    fixed (the solve with ``K_t`` condenses them).  All perturbed states of a block are one
    ensemble batch of ``fn``; blocks hold at most ``block_floats`` floats of full displacements.

    Parameters
    ----------
    fn : callable
        ``fn(x)`` for full displacements ``x`` (B, n_full) -> (B,).
    q : ndarray (n_red,)

    Returns
    -------
    ndarray (n_red,)
        [units of O per unit of each DOF]
    """
    q = np.asarray(q, float)
    n = model.n_red
    h = rel * (_dof_scales(model) + np.abs(q))
    out = np.empty(n)
    per = max(1, block_floats // (2 * max(model.n_full, 1)))
    for start in range(0, n, per):
        idx = np.arange(start, min(n, start + per))
        k = len(idx)
        Q = np.broadcast_to(q, (2 * k, n)).copy()
        Q[np.arange(k), idx] += h[idx]
        Q[k + np.arange(k), idx] -= h[idx]
        v = np.asarray(fn(model.full(Q)), float)
        out[idx] = (v[:k] - v[k:]) / (2.0 * h[idx])
    return out


class ZeroVariance:
    r"""Zero-variance (Stein) control variate of one observable.

    .. math:: \tilde O(x) = O(x) + r(q) \cdot y, \qquad q = P^T (x - x_0), \qquad
              y = K_t(q_0)^{-1} \nabla_q O(q_0),

    with ``r = f - P^T grad U`` the reduced residual [force; moment for rotations],
    ``K_t(q0)`` the reduced tangent at the athermal equilibrium and ``y`` in units of
    ``[O] / [force]`` per DOF, so ``r . y`` has the units of ``O``.  ``y`` is zero on the
    drag-free DOFs (their residual is zero on sampled states; see the module docstring).

    **Identity.**  For exact samples of ``exp(-U_eff(s) / kT)`` and any constant ``y``,
    ``E[r . y] = 0``, so ``E[O~] = E[O]``: the estimator is unbiased whatever the accuracy of
    the gradient.  The choice of ``y`` cancels the harmonic (linear-response) part of the
    fluctuation of ``O``; the variance left is that of the anharmonic part, of relative order
    ``kT`` (and exactly zero for a linear observable on a linear model).

    **Validity.**  Exact stationary sampling only: the ``metropolis`` integrator, or, on
    linear models, ``implicit`` with consistent noise and ``theta = 1/2`` or
    ``stationary: exact`` (after burn-in).  Under a biased integrator the mean is shifted by
    the bias of ``<r . y>``; see :func:`zero_variance_valid`.  The instantaneous estimator can
    be negative where ``O`` is not (energies, squares): only its mean is meaningful.

    Parameters
    ----------
    expansion : AthermalExpansion
        Equilibrium and factorised tangent of the model (shared by a compile).
    fn : callable
        ``fn(x)``: the observable on full displacements (B, n_full) -> (B,).
    grad : callable, optional
        ``grad(q)``: analytic ``dO/dq`` (n_red,) at a reduced state; default
        :func:`fd_gradient`.
    key : str
        Summary key, for messages.
    """

    def __init__(self, expansion: AthermalExpansion, fn, grad=None, key: str = "the observable"):
        self.expansion = expansion
        self.fn = fn
        self.key = key
        model = expansion.model
        q0 = expansion.q0
        g = np.asarray(grad(q0), float) if grad is not None else fd_gradient(model, fn, q0)
        if g.shape != (model.n_red,) or not np.all(np.isfinite(g)):
            raise ModelError(
                f"observe: {key} (estimator: zero-variance) needs the gradient of the "
                "observable at the athermal equilibrium, which is not finite there (the "
                "observable is not smooth or not defined at that state, e.g. nonaffinity at "
                "gamma = 0); " + _fix_hint(key)
            )
        self.gradient = g
        y = expansion.solve(g)
        y[expansion.fast] = 0.0
        self.y = y
        #: the dilation control's coefficients for this observable (None without it)
        self.shell = None if expansion.dilation is None else expansion.dilation.coefficients(g, y)
        #: value of the observable at the athermal equilibrium (where r = 0: O~ = O)
        self.at_equilibrium = float(np.asarray(fn(model.full(q0[None])), float)[0])

    def correction(self, x: np.ndarray) -> np.ndarray:
        """Control variate ``r(q) . y`` (B,) for full displacements ``x`` (B, n_full), plus the
        dilation control of stiff anchored filaments (:class:`ShellDilation`)."""
        ex = self.expansion
        q = ex.reduced(np.atleast_2d(x))
        r = ex.residual(q)
        out = r @ self.y
        if self.shell is not None:
            out = out + ex.dilation.term(q, r, self.shell)
        return out

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """``O~(x) = O(x) + r(q) . y``, shape (B,)."""
        x = np.atleast_2d(x)
        return np.asarray(self.fn(x), float) + self.correction(x)


def zero_variance_valid(model, integrator) -> str | None:
    """One-line warning when zero-variance estimates of a run would be biased, else None.

    Exact stationary sampling of ``exp(-U_eff / kT)`` is what the Stein identity needs, as
    the integrator declares it (:meth:`~femld.integrators.base.Integrator.samples_exactly`):
    ``metropolis`` always, and, on linear models with ``noise: consistent``, ``implicit``
    with ``theta = 1/2`` or ``stationary: exact``.  Anything else samples a biased
    distribution, and the zero-variance mean is shifted by its ``<r . y>``.
    """
    if integrator.samples_exactly():
        return None
    name = integrator.name
    why = "a nonlinear model" if not model.linear else "a linear model without exact stationarity"
    return (
        f"zero-variance estimates (':zv' keys) assume exact sampling of exp(-U_eff/kT), but "
        f"integrator {name!r} on {why} is biased, so their means are shifted by the "
        "integrator's bias of <r . y>; use integrator: metropolis (or, on linear models, "
        "implicit with noise: consistent and theta: 0.5 or stationary: exact), or compare "
        "with the plain keys"
    )
