r"""A filament closed on itself through a periodic cell, and its thermal start states.

The filament runs along the diagonal of a square cell ``W x W`` (``W = L / sqrt 2``) and its
two ends are welded through the cell's corner image, so it has no ends: the tension is uniform
and the undulations are the periodic modes ``q_k = 2 pi k / L`` of
:func:`femld.theory.semiflexible.periodic_filament_modulus`.  A straight reference of contour
length ``L`` spans the period exactly; the thermal undulations store length, so the cell is
given a base Lees--Edwards strain ``gamma_b < 0`` that shortens the period vector ``(W (1 +
gamma_b), W)`` to ``L (1 - s)``, ``s`` the stored fraction of the start states.  An extensible
filament then starts at zero mean tension; a nearly inextensible one (``EA L^2 / kappa >>
1``) would otherwise be stretched or compressed by ``EA`` times any mismatch.

The start states (:func:`closed_filament_states`) are built from the tangent angle
``theta(s) = theta_0 + sum_k (a_k cos q_k s + b_k sin q_k s)`` with the equilibrium variances of
the bending energy ``(kappa / 2) int theta'^2 ds`` under a tension ``tau``:

.. math:: \langle a_k^2 \rangle = \langle b_k^2 \rangle
          = \frac{2 kT}{L (\kappa q_k^2 + \tau)} \, \frac{1}{1 + \lambda_k \Delta t / 2},
          \qquad \lambda_k = \frac{q_k^2 (\kappa q_k^2 + \tau)}{\zeta},

where the last factor (``dt > 0``) is the stationary variance of backward Euler (``implicit``
theta = 1) at that step, so a run starts on its own stationary spectrum instead of releasing
stored length into the constraint.  The curve is integrated exactly (arc length ``L / n`` per
element, chords of the smooth curve, nodal rotations its tangent angles), and each member's
amplitudes are scaled by a factor ``c`` (``c = 1`` in expectation) so that its end-to-end vector
equals the period vector; the mean stored fraction is ``s = (1/2) sum_k <a_k^2> + <b_k^2>``
(:func:`stored_fraction`).  Modes up to ``k = n / 4`` are drawn (``q h <= pi / 2``, where the
element still follows the continuum spectrum); finer ones start flat.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse.linalg as spla

from ..scene import Filament, Material, ModelSpec, PeriodicCell, RigidCrosslink, ThermalBath

__all__ = ["closed_filament", "closed_filament_states", "stored_fraction"]

_SUB = 32  # quadrature points per element of the curve integration


def _mode_variances(length, kappa, kT, zeta, n_modes, dt, tension) -> tuple[np.ndarray, np.ndarray]:
    k = np.arange(1, n_modes + 1)
    q = 2.0 * math.pi * k / length
    stiff = kappa * q**2 + tension
    if np.any(stiff <= 0):
        raise ValueError(
            f"tension = {tension:g} buckles the closed filament (kappa q_1^2 = "
            f"{kappa * q[0] ** 2:.4g}); give a tension above -kappa (2 pi / L)^2"
        )
    lam = q**2 * stiff / zeta
    return q, 2.0 * kT / (length * stiff) / (1.0 + 0.5 * lam * dt)


def stored_fraction(
    length: float,
    kappa: float,
    kT: float,
    zeta: float,
    n_elements: int,
    dt: float = 0.0,
    tension: float = 0.0,
) -> float:
    """Mean stored length per contour length of :func:`closed_filament_states`' draw.

    ``(1/2) sum_k (<a_k^2> + <b_k^2>)`` over the drawn modes ``k <= n / 4`` (module docstring);
    with ``dt = 0`` it tends to :func:`femld.theory.semiflexible.stored_length` as ``n`` grows.
    """
    _, var = _mode_variances(length, kappa, kT, zeta, max(1, n_elements // 4), dt, tension)
    return float(0.5 * var.sum())


def closed_filament(
    material: Material,
    n_elements: int,
    *,
    length: float = 1.0,
    bath: ThermalBath | None = None,
    dt: float = 0.0,
    tension: float = 0.0,
    stored: float | None = None,
    frame: str = "corotational",
) -> ModelSpec:
    """Model spec of one filament closed on itself through a square periodic cell.

    Parameters
    ----------
    material : Material
        ``EI`` (= kappa) and ``EA`` of the filament.
    n_elements : int
        Elements along the contour.
    length : float
        Contour length ``L``; the cell is ``W = L / sqrt 2`` square.
    bath : ThermalBath, optional
        The bath (``kT``, ``xi``); it sets the stored length unless ``stored`` is given.
    dt, tension : float
        Step of the run (backward Euler's stationary variances, 0 for equilibrium) and the
        tension ``tau`` the start draw is built for (module docstring).
    stored : float, optional
        Stored fraction ``s`` of the period; default :func:`stored_fraction` of the draw.
    frame : str
        Element frame (``corotational``: the undulations are finite rotations).

    Returns
    -------
    ModelSpec
        Periodic cell with ``gamma = gamma_b``, the period vector ``(W (1 + gamma_b), W)`` of
        length ``L (1 - s)``.
    """
    if stored is None:
        if bath is None:
            stored = 0.0
        else:
            stored = stored_fraction(
                length, material.EI, bath.kT, bath.xi, n_elements, dt=dt, tension=tension
            )
    if not 0.0 <= stored < 1.0 - 1.0 / math.sqrt(2.0):
        raise ValueError(
            f"stored fraction {stored:g}: the period cannot be shortened below the cell's side "
            "(give a stiffer filament, a lower kT or a smaller stored fraction)"
        )
    W = length / math.sqrt(2.0)
    gamma_b = math.sqrt(2.0 * (1.0 - stored) ** 2 - 1.0) - 1.0
    return ModelSpec(
        dimension=2,
        element_options={"frame": frame},
        bath=bath,
        filaments=[
            Filament(id="f", points=[[0.0, 0.0], [W, W]], n_elements=n_elements, material=material)
        ],
        crosslinks=[RigidCrosslink(type="rigid", nodes=[["f", "start"], ["f", "end"]])],
        periodic=PeriodicCell(box=[W, W], gamma=gamma_b),
    )


def _curve(theta: np.ndarray, h: float) -> np.ndarray:
    """End points of ``n`` elements of arc length ``h`` along the tangent angle ``theta``
    sampled at ``_SUB`` points per element (trapezoid rule), shape (n + 1, 2)."""
    c, s = np.cos(theta), np.sin(theta)
    ds = h / _SUB
    x = np.concatenate([[0.0], np.cumsum(0.5 * (c[1:] + c[:-1]) * ds)])
    y = np.concatenate([[0.0], np.cumsum(0.5 * (s[1:] + s[:-1]) * ds)])
    return np.stack([x[::_SUB], y[::_SUB]], axis=1)


def closed_filament_states(
    model,
    ensemble: int,
    seed: int,
    *,
    dt: float = 0.0,
    tension: float = 0.0,
    amplitudes: str = "rms",
) -> np.ndarray:
    """Start states (ensemble, n_red) of a :func:`closed_filament` model.

    ``amplitudes``: ``rms`` sets every mode to its rms amplitude with a random phase (every
    member stores the mean length, so the scale ``c`` is 1 up to the curve's nonlinearity);
    ``gaussian`` draws the amplitudes (equilibrium statistics, ``c`` varies by member).
    """
    if amplitudes not in ("rms", "gaussian"):
        raise ValueError(f"amplitudes = {amplitudes!r}; use 'rms' or 'gaussian'")
    geo = model.periodic
    el = model.elements
    n = model.n_elements
    h = float(el.length[0])
    length = n * h
    kappa = float(el.EI[0])
    kT, zeta = model.bath.kT, model.bath.xi
    q, var = _mode_variances(length, kappa, kT, zeta, max(1, n // 4), dt, tension)
    Wx, Wy = geo.box
    target = np.array([Wx + geo.gamma * Wy, Wy])
    R, ang = float(np.hypot(*target)), math.atan2(target[1], target[0])
    s = np.linspace(0.0, length, n * _SUB + 1)
    cos_qs, sin_qs = np.cos(np.outer(s, q)), np.sin(np.outer(s, q))
    rng = np.random.default_rng(seed)
    nd = model.node_dofs
    ref = math.atan2(Wy, Wx)  # the straight reference spans the cell's diagonal
    pinned = np.asarray(geo.pinned, dtype=np.int64)
    out = np.empty((ensemble, model.n_red))
    for b in range(ensemble):
        if amplitudes == "rms":
            ph = rng.uniform(0.0, 2.0 * math.pi, len(q))
            a, c = np.sqrt(2 * var) * np.cos(ph), np.sqrt(2 * var) * np.sin(ph)
        else:
            a = rng.standard_normal(len(q)) * np.sqrt(var)
            c = rng.standard_normal(len(q)) * np.sqrt(var)
        dtheta = cos_qs @ a + sin_qs @ c

        def span(scale: float, dtheta=dtheta) -> float:
            return float(np.linalg.norm(_curve(scale * dtheta, h)[-1]))

        lo, hi = 0.0, 1.0
        while span(hi) > R:
            hi *= 2.0
            if hi > 1e3:
                raise ValueError("the start draw cannot reach the cell's period vector")
        for _ in range(60):  # bisection on the scale: span decreases with it
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if span(mid) > R else (lo, mid)
        scale = 0.5 * (lo + hi)
        end = _curve(scale * dtheta, h)[-1]
        rot = ang - math.atan2(end[1], end[0])
        theta = scale * dtheta + rot
        nodes = _curve(theta, h)
        # full displacement: node i of the filament (the last one is the first one's image)
        x = np.zeros(model.n_full)
        n_nodes = len(model.X)
        x.reshape(-1, nd)[:, :2] = nodes[:n_nodes] - model.X[:n_nodes]
        x.reshape(-1, nd)[:, 2] = theta[::_SUB][:n_nodes] - ref
        d = (x - model.x0).reshape(-1, nd)
        if len(pinned):  # a rigid translation puts the pinned node on its affine position
            d[:, :2] -= d[pinned[0], :2]
        d = d.ravel()
        qb = spla.lsqr(model.P, d, atol=1e-15, btol=1e-15, iter_lim=10 * model.n_red)[0]
        miss = float(np.abs(model.P @ qb - d).max())
        if miss > 1e-9 * length:
            raise ValueError(
                f"the model is not a closed_filament spec (its DOFs do not reach the curve: "
                f"misfit {miss:.3g})"
            )
        out[b] = qb
    return out
