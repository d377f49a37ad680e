r"""Starting states of thermal runs: the reference configuration or an equilibrium draw.

``run.start: equilibrium`` (the default of runs with a bath) draws every ensemble member from
the equilibrium of the model, so that a run samples equilibrium from its first step and the
burn-in only has to cover what the draw leaves out:

* linear models: exactly, ``q ~ N(q_bar, kT K^-1)`` with ``q_bar = K^-1 f``;
* extensible models: the Laplace approximation at the athermal equilibrium ``q_0`` (a stable
  minimum: :func:`femld.static.solve_static` from :meth:`Model.initial_q`, a saddle left along
  its softest mode by :func:`femld.static.stable_minimum`): the slow DOFs ``s ~ N(s_0, kT
  H^-1)``, ``H = K_ss - K_sf K_ff^-1 K_fs`` the Hessian of ``U_eff`` there, and the drag-free
  DOFs (``xi_axial = 0``) put at their equilibrium for each draw.  The error is the
  anharmonic part of the distribution, of relative order ``kT / (barrier energy)``.  Modes of
  ``H`` without a meaningful Gaussian (zero or negative curvature, e.g. the rotation of a
  buckled filament about its axis in 3D, or a thermal amplitude above a tenth of the model's
  size, as the largest nodal translation of the mode) are not drawn: the members start at
  ``q_0`` along them.

``run.start: reference`` starts from :meth:`Model.initial_q` (the reference configuration, or
the affinely sheared network of a ``model.shear: {start: affine}`` scene).  Without a bath
``equilibrium`` is the athermal equilibrium ``q_0`` itself.

The draw uses its own random stream, spawned from the run's seed, so the stream of the run's
steps is the same whichever start is chosen.
"""

from __future__ import annotations

import numpy as np

from .errors import ModelError

__all__ = ["athermal_equilibrium", "equilibrium_start", "initial_states", "DENSE_MAX_DOFS"]

#: largest model whose equilibrium covariance is factorised densely for the draw
DENSE_MAX_DOFS = 6000
#: the draws are projected onto the stretching shells where their mean second-order excess
#: reaches this many thermal widths (root-sum-square over the shells)
SHELL_START_RATIO = 5.0
#: an anchored stiff filament starts from the tensioned Gaussian about its straight state where
#: its mean-field strain ``t_j / k_j`` reaches this many shell widths (:func:`_taut_start`)
TAUT_START_MIN = 1.0


def athermal_equilibrium(model) -> np.ndarray:
    """Stable zero-temperature equilibrium ``q_0`` (n_red,) of the model."""
    from .static import solve_static, stable_minimum

    q = solve_static(model).q
    return np.asarray(stable_minimum(model, q), float)


def _factor(H: np.ndarray, what: str) -> np.ndarray:
    """Upper Cholesky factor ``R`` of ``H = R^T R``, or a message saying what is unstable."""
    try:
        return np.linalg.cholesky(0.5 * (H + H.T)).T
    except np.linalg.LinAlgError:
        raise ModelError(
            f"run.start: equilibrium needs a stable athermal equilibrium, but the {what} there "
            "is not positive definite (a free rigid-body mode or an unstable load); fix the "
            "supports or use run.start: reference"
        ) from None


def _largest_translation(model, S: np.ndarray, V: np.ndarray) -> np.ndarray:
    """Largest nodal translation of each column of ``V`` (modes of the slow DOFs ``S``)."""
    Vr = np.zeros((model.n_red, V.shape[1]))
    Vr[S] = V
    full = np.asarray(model.P @ Vr).reshape(len(model.X), model.node_dofs, V.shape[1])
    return np.abs(full[:, list(model.elements.translation_dofs)]).max(axis=(0, 1))


def equilibrium_start(model, ensemble: int, rng: np.random.Generator, q0=None) -> np.ndarray:
    """``ensemble`` states (B, n_red) drawn from the (Laplace) equilibrium; see module doc."""
    from .assembly import effective_hessian

    n = model.n_red
    q0 = athermal_equilibrium(model) if q0 is None else np.asarray(q0, float)
    if model.bath is None:
        return np.broadcast_to(q0, (ensemble, n)).copy()
    if n > DENSE_MAX_DOFS:
        raise ModelError(
            f"run.start: equilibrium factorises the {n}-DOF equilibrium covariance densely, "
            f"which is done up to {DENSE_MAX_DOFS} DOFs; use run.start: reference with a "
            "burn-in for this model"
        )
    kT = float(model.bath.kT)
    z = rng.standard_normal((ensemble, n))
    if model.linear:
        R = _factor(model.K.toarray(), "stiffness K")
        dq = np.linalg.solve(R, np.sqrt(kT) * z.T).T
        return q0 + dq
    F = model.fast_axial
    S = np.setdiff1d(np.arange(n), F)
    q = np.broadcast_to(q0, (ensemble, n)).copy()
    H, X = effective_hessian(model, q0)  # fast response -X ds
    # eigenmodes of H; a mode is drawn only where the Laplace approximation can hold: positive
    # curvature and a thermal amplitude sqrt(kT / lambda) below a tenth of the model's size.
    # Zero modes of a symmetry (a buckled filament in 3D turning about its axis), numerically
    # zero or negative curvatures are left at q_0 for the sampler to explore.
    lam, V = np.linalg.eigh(0.5 * (H + H.T))
    size = float(np.ptp(model.X, axis=0).max()) if len(model.X) > 1 else 1.0
    # the amplitude of a mode is its largest nodal translation sqrt(kT / lambda) max|P v|, not
    # the DOF-space norm sqrt(kT / lambda): an extended mode spreads over all n DOFs (entries
    # ~ (2 / n)^{1/2}), and the norm would refuse the long-wavelength modes of a long filament
    amp = np.sqrt(kT / np.where(lam > 0, lam, np.inf))
    keep = (lam > 1e-12 * np.abs(lam).max()) & (
        amp * _largest_translation(model, S, V) < 0.1 * size
    )
    amp = np.sqrt(kT / lam[keep])
    ds = (z[:, : len(S)][:, keep] * amp) @ V[:, keep].T
    q[:, S] += ds
    if len(F):
        from .assembly import FastEquilibrium

        q[:, F] -= ds @ X.T  # linearised fast response, then exact equilibrium
        q = FastEquilibrium(model, F).solve(q)[0]
    return _onto_shells(model, q, q0, S, F, X, rng)


def _onto_shells(model, q, q0, S, F, X, rng) -> np.ndarray:
    r"""Put Laplace draws of a stiff model back onto its stretching shells.

    A Gaussian draw moves along the tangent plane of the stiff manifold and leaves it by its
    second order: the stored length of the drawn bending modes, which for ``EA L / kT`` of 1e7
    to 1e9 is many thermal widths ``sigma_j = (kT / k_j)^{1/2}`` of the shells
    (:mod:`femld.stiff`) -- a filament drawn that way starts under a tension of hundreds of
    Euler loads.  Where the draws' mean excess ``kappa_j = <c_j(q) - c_j(q_0) - Gs_j (q -
    q_0)>`` reaches ``(sum_j (kappa_j / sigma_j)^2)^{1/2} >=`` :data:`SHELL_START_RATIO`, each
    member is projected (along
    the static compliance directions) onto ``c_j = c_j(q_0) + sigma_j z_j``, ``z ~ N(0, 1)``:
    the shells' Gaussian widths about the athermal equilibrium, the bending modes keeping their
    shape.  Softer models keep the Laplace draw as it is."""
    from .stiff import project_onto_shells, stretch_coordinates

    if model.linear:
        return q
    sc = stretch_coordinates(model, S, F)
    if sc is None:
        return q
    kT = float(model.bath.kT)
    taut = _taut_start(model, sc, len(q), rng)
    if taut is not None:
        return taut
    xe0 = sc.element_dofs(q0[None])
    c0 = sc.values(xe0)[0]
    G0 = sc.slow_gradients(xe0, None if X is None else X[None])[0]
    kap = np.mean(sc.values(sc.element_dofs(q)) - c0 - (q[:, S] - q0[S]) @ G0.T, axis=0)
    sigma = sc.sigma(kT)
    if float(np.sqrt(np.sum((kap / sigma) ** 2))) < SHELL_START_RATIO:
        return q
    target = c0 + sigma * rng.standard_normal((len(q), sc.m))
    return project_onto_shells(model, sc, q, target, q0)[0]


def _taut_start(model, sc, B: int, rng) -> np.ndarray | None:
    r"""Draws of a model whose shells are all anchored and taut at their thermal tension.

    A filament held at both ends (every shell anchored: :attr:`StretchCoordinates.anchored`)
    whose bending stores more length than the imposed shortening is not buckled at ``kT > 0``:
    its equilibrium is the straight state fluctuating under an entropic tension, with a stored
    length of a few shell widths.  The athermal equilibrium (a buckled elastica, or the straight
    state) is the wrong place for the Laplace draw, and a draw put onto ``c_0 + sigma z`` starts
    the filament with almost no stored length, where the sampler's tangents are far from those
    of the equilibrium.  Here the tensions ``t_j`` [energy per unit strain] solve the mean-field
    condition

    .. math:: t_j / k_j = c_{\mathrm{ref}, j} + \tfrac12 kT\,
              \mathrm{tr}\big(M_j\,(H_b + \textstyle\sum_i t_i M_i)^{-1}\big),

    (``H_b`` the tangent of the straight reference without the shells' stretching, ``M_j`` the
    Hessian of ``c_j`` on the slow DOFs: the stored length of the Gaussian at tension ``t``),
    and where every ``t_j / k_j`` reaches :data:`TAUT_START_MIN` widths ``sigma_j`` the
    members are drawn from ``N(s_ref, kT (H_b + sum t_j M_j)^-1)``, the drag-free DOFs
    at equilibrium.  Returns None (the Laplace draw at the athermal state is kept) where a
    shell is not anchored, where some tension is below that (the imposed shortening comes near
    or beyond the thermal stored length: a buckled or marginal filament) or where the model is
    too large for the dense solve."""
    from .assembly import FastEquilibrium, TangentAssembler
    from .stiff import bending_tangents

    if sc.anchored is None or not np.all(sc.anchored):
        return None
    S, F = sc.slow, sc.fast
    if len(S) > 2000:
        return None
    n = model.n_red
    q = np.zeros((1, n))
    if len(F):
        q = FastEquilibrium(model, F).solve(q)[0]
    Hb = bending_tangents(model, sc, q)[0].toarray()[np.ix_(S, S)]
    Hb = 0.5 * (Hb + Hb.T)
    xe = sc.element_dofs(q)
    el = model.elements
    ta = TangentAssembler(model)
    hess = el.axial_strain_hessian(xe)  # (1, n_el, k, k)
    W = sc.weights.tocsr()
    M = []
    for j in range(sc.m):
        w = np.zeros(el.n_el)
        w[W.indices[W.indptr[j] : W.indptr[j + 1]]] = W.data[W.indptr[j] : W.indptr[j + 1]]
        Mj = ta.assemble_dense(w[None, :, None, None] * hess)[0][np.ix_(S, S)]
        M.append(0.5 * (Mj + Mj.T))
    kT, k, c_ref = float(model.bath.kT), sc.stiffness, sc.c_ref
    t = np.zeros(sc.m)

    def stored(tt: np.ndarray) -> np.ndarray | None:
        H = Hb + sum(ti * Mi for ti, Mi in zip(tt, M, strict=True))
        try:
            L = np.linalg.cholesky(H)
        except np.linalg.LinAlgError:
            return None
        Hinv = np.linalg.inv(L).T @ np.linalg.inv(L)
        return np.array([0.5 * kT * np.sum(Mi * Hinv) for Mi in M])

    s0 = stored(t)
    if s0 is None or np.any(c_ref + s0 <= 0):
        return None
    # per shell, f(t_j) = c_ref + stored(t) - t_j / k_j decreases in t_j: bisection between 0
    # and k_j (c_ref + stored(0)), a few sweeps over the shells
    for _ in range(3 if sc.m > 1 else 1):
        for j in range(sc.m):
            lo, hi = 0.0, float(k[j] * (c_ref[j] + stored(t)[j]))
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                tt = t.copy()
                tt[j] = mid
                sj = stored(tt)
                if sj is not None and c_ref[j] + sj[j] - mid / k[j] > 0:
                    lo = mid
                else:
                    hi = mid
            t[j] = 0.5 * (lo + hi)
    # near the crossover (a mean tension within a width of zero) the bending modes are far from
    # Gaussian and the Laplace draw at the athermal state with its shell projection is kept
    if np.any(t / k < TAUT_START_MIN * sc.sigma(kT)):
        return None
    H = Hb + sum(ti * Mi for ti, Mi in zip(t, M, strict=True))
    R = _factor(H, "tensioned bending stiffness")
    out = np.repeat(q, B, axis=0)
    out[:, S] += np.linalg.solve(R, np.sqrt(kT) * rng.standard_normal((B, len(S))).T).T
    if len(F):
        out = FastEquilibrium(model, F).solve(out)[0]
    return out


def default_start(model, run) -> str:
    """The start a run uses: ``run.start``, or by default an equilibrium draw when the model
    has a bath and the reference state (:meth:`Model.initial_q`) without one.  The one place
    this policy is written (the Simulation, the sweep runner and the shear protocol ask it)."""
    start = run.start
    return start or ("equilibrium" if model.bath is not None else "reference")


def initial_states(model, run, q0=None) -> np.ndarray | None:
    """States (B, n_red) that ``run.start`` asks for, or None for :meth:`Model.initial_q`."""
    if default_start(model, run) != "equilibrium":
        return None
    seq = np.random.SeedSequence(run.seed).spawn(1)[0]
    rng = np.random.Generator(np.random.PCG64(seq))
    return equilibrium_start(model, run.ensemble, rng, q0)
