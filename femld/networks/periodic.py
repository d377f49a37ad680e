r"""Linear response of periodic (Lees--Edwards) networks: the modulus and the exact spectrum.

In a periodic cell the imposed strain ``gamma`` enters every element's DOFs linearly,
``x_e = G q + x0e + gamma b`` (``b``: the affine field ``(y - y0) e_x`` at the element ends plus
the Lees--Edwards offsets ``n_y L_y e_x`` of image ends).  About a static equilibrium ``q*`` with
element tangent blocks ``K`` the energy is quadratic to second order, and minimising over ``q``
gives the linear shear modulus as a Schur complement,

.. math:: G_0 V = b^T K b - b^T K G\,(G^T K G)^{-1} G^T K b ,

exactly ``d^2 U^* / d gamma^2`` (``U^*``: the relaxed energy).  With the drag ``C`` acting on the
non-affine motion (the solvent is sheared affinely), the zero-temperature linear viscoelastic
spectrum of the discrete model is, for ``gamma = gamma_0 e^{i omega t}``,

.. math:: G^*(\omega) V = b^T K b - b^T K G\,(G^T K G + i\omega C)^{-1} G^T K b ,

so ``G' -> G_0`` and ``G'' ~ omega`` as ``omega -> 0``, and ``G^* -> b^T K b / V`` (the affine
modulus) as ``omega -> infinity``.  Drag-free (fast axial) DOFs are in equilibrium at every
instant, which the singular ``C`` on them expresses.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..assembly import _block_diag
from ..errors import ModelError
from ..linalg import sparse_lu
from ..model import Model, as_model

__all__ = ["strain_direction", "periodic_modulus", "linear_spectrum", "affine_modulus"]


def _model(obj) -> Model:
    m = as_model(obj)
    if m.periodic is None:
        raise ModelError(
            "this needs a periodic cell; add model.periodic: {box: [...]} (the box protocol "
            "model.shear has femld.networks.shear.linear_modulus)"
        )
    return m


def strain_direction(model: Model) -> np.ndarray:
    """``b = d x_e / d gamma`` on the stacked element DOFs (n_el * 2 nd,)."""
    geo = model.periodic
    nd = model.node_dofs
    t = list(model.elements.translation_dofs)
    full = np.zeros(model.n_full)
    full[np.arange(len(model.X)) * nd + t[0]] = model.X[:, 1] - geo.origin[1]
    b = full[model.dofmap].reshape(model.n_elements, 2, nd)
    b[:, :, t] += geo.shear_direction()
    return b.reshape(-1)


def _equilibrium(model: Model) -> np.ndarray:
    """The static equilibrium the linear response is taken about: the reference when nothing
    strains or pre-stresses the network, else a Newton solve (imposed gamma, spring rest
    lengths, loads)."""
    offsets = model.element_offset is not None and np.any(model.periodic.static_offset)
    if model.imposed_strain == 0.0 and not offsets and not model.spec.loads:
        return np.zeros(model.n_red)
    from ..static import solve_static

    return solve_static(model, tol=1e-12).q


def _operators(model: Model, q: np.ndarray | None):
    q = _equilibrium(model) if q is None else np.asarray(q, float)
    Ke = model.elements.tangent_stiffness(model.element_dofs(model.full(q)))
    Kb = _block_diag(Ke)
    G = model.element_gather.tocsr()
    b = strain_direction(model)
    Kbb = Kb @ b
    return G, Kb, b, Kbb


def affine_modulus(network, q: np.ndarray | None = None) -> float:
    """``b^T K b / V``: the modulus if every node followed the affine field [energy / volume]."""
    m = _model(network)
    _, _, b, Kbb = _operators(m, q)
    return float(b @ Kbb) / m.periodic.volume


def periodic_modulus(network, q: np.ndarray | None = None) -> float:
    """Linear shear modulus ``G_0`` of a periodic network (Schur complement, see the module).

    Parameters
    ----------
    network : Model or ModelSpec
        A periodic model; its tangent is taken at the reduced state ``q`` (default: its static
        equilibrium: the reference for an unstressed network at ``gamma = 0``, else a Newton
        solve at the imposed ``gamma``, so the modulus is the differential one there).

    Returns
    -------
    float
        ``G_0`` [energy / area in 2D, energy / volume in 3D].
    """
    m = _model(network)
    G, Kb, b, Kbb = _operators(m, q)
    Kr = (G.T @ Kb @ G).tocsc()
    rhs = np.asarray(G.T @ Kbb)
    w = sparse_lu(Kr).solve(rhs)
    return float(b @ Kbb - rhs @ w) / m.periodic.volume


def linear_spectrum(network, omega: Sequence[float], q: np.ndarray | None = None) -> np.ndarray:
    """Exact zero-temperature ``G^*(omega) = G' + i G''`` of the discrete model (see the module).

    Returns a complex array of the shape of ``omega`` [energy / volume]; ``omega`` in rad per
    unit time.
    """
    m = _model(network)
    G, Kb, b, Kbb = _operators(m, q)
    Kr = (G.T @ Kb @ G).tocsc()
    rhs = np.asarray(G.T @ Kbb)
    C = m.C.tocsc()
    out = []
    for w in np.atleast_1d(np.asarray(omega, float)):
        A = (Kr + 1j * w * C).tocsc()
        y = sparse_lu(A).solve(rhs.astype(complex))
        out.append((b @ Kbb - rhs @ y) / m.periodic.volume)
    return np.asarray(out).reshape(np.shape(omega))
