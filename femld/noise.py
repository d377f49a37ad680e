r"""Thermal random loads in reduced coordinates.

Both noise models write the nodal random load over one step of length ``dt`` as

.. math:: F = S z / \sqrt{dt}, \qquad z \sim N(0, I_m),

so that ``<F F^T> = Q / dt`` with ``Q = S S^T`` the covariance rate [force^2 time].

``element`` (the paper, Eq. 8)
    one uniform transverse load per element and transverse direction with variance
    ``2 xi kT / (dx dt)``; ``S`` has one column per element and direction,
    ``sqrt(2 xi kT / dx) P^T int N dx``.  On the extensible path with ``xi_axial > 0`` an axial
    uniform load of variance ``2 xi_axial kT / (dx dt)`` is added (Appendix A).  ``Q`` is close
    to, but not equal to, ``2 kT C``, so the discrete equilibrium deviates slightly from
    ``kT K^-1`` on coarse meshes.
``consistent``
    ``Q = 2 kT C`` exactly: element by element ``C_e = L_e L_e^T`` and
    ``S = sqrt(2 kT) P^T blockdiag(L_e)``, so fluctuation-dissipation holds for the discrete
    model and the continuous-time stationary covariance is exactly ``kT K^-1``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["noise_generator", "element_factor_generator"]


def noise_generator(model, kind: str | None = None) -> sp.csr_matrix:
    """Sparse ``S`` (n_red, m) of the model's bath, or of noise ``kind`` if given.

    Raises ``ValueError`` when the model has no bath (no noise is ever drawn then).
    """
    bath = model.bath
    if bath is None:
        raise ValueError("the model has no bath: there is no thermal noise to generate")
    kind = kind or bath.noise
    el = model.elements
    if kind == "element":
        g = el.uniform_transverse_unit_loads()  # (n_el, ntr, 2nd)
        amp = np.sqrt(2.0 * bath.xi * bath.kT / el.length)
        cols = [g * amp[:, None, None]]
        if el.nonlinear and bath.xi_axial > 0:
            ga = el.uniform_axial_unit_loads()
            cols.append(ga * np.sqrt(2.0 * bath.xi_axial * bath.kT / el.length)[:, None, None])
        blocks = np.concatenate(cols, axis=1)  # (n_el, m_e, 2nd)
    elif kind == "consistent":
        Ce = el.friction(bath.xi, bath.xi_axial if el.nonlinear else 0.0)
        return element_factor_generator(model, Ce, 2.0 * bath.kT)
    else:
        raise ValueError(f"bath.noise = {kind!r}; use 'element' or 'consistent'")
    return _scatter(model, blocks)


def element_factor_generator(model, Me: np.ndarray, scale: float) -> sp.csr_matrix:
    """``S`` with ``S S^T = scale * P^T (sum_e M_e) P`` from PSD element matrices ``M_e``.

    Each element matrix is factorised by its eigen-decomposition, so the noise is built
    element by element and stays sparse.
    """
    w, V = np.linalg.eigh(Me)
    w = np.clip(w, 0.0, None)
    blocks = np.sqrt(scale) * np.swapaxes(V * np.sqrt(w)[:, None, :], 1, 2)
    return _scatter(model, blocks)


def _scatter(model, blocks: np.ndarray) -> sp.csr_matrix:
    nd2 = 2 * model.node_dofs
    n_el, m_e, _ = blocks.shape
    rows = np.broadcast_to(model.dofmap[:, None, :], (n_el, m_e, nd2)).ravel()
    cols = np.broadcast_to(np.arange(n_el * m_e).reshape(n_el, m_e, 1), (n_el, m_e, nd2)).ravel()
    Sfull = sp.csr_matrix((blocks.ravel(), (rows, cols)), shape=(model.n_full, n_el * m_e))
    S = (model.P.T @ Sfull).tocsc()
    # drop columns the supports removed entirely (no random numbers wasted on them)
    keep = np.flatnonzero(np.diff(S.indptr) > 0)
    return S[:, keep].tocsr()
