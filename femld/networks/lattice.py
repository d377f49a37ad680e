r"""Regular triangular lattice of welded straight filaments, and its affine shear modulus.

A deterministic test network: straight filaments run along the three lattice directions (0, 60
and 120 degrees) and are welded at every lattice point.  For one element per bond and small
strain, the bulk of the lattice deforms exactly affinely in simple shear (see
:func:`triangular_lattice_modulus`).  Finite networks can therefore be checked against a closed
form.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..scene import (
    Filament,
    Material,
    ModelSpec,
    PeriodicCell,
    RigidCrosslink,
    SimpleShear,
    ThermalBath,
)
from .mikado import DEFAULT_MATERIAL, spec_from_paths

__all__ = [
    "triangular_lattice",
    "periodic_triangular_lattice",
    "triangular_lattice_modulus",
    "lattice_points",
]


def lattice_points(spacing: float, rows: int, cols: int) -> np.ndarray:
    """Points of the triangular lattice in the box ``[0, cols a] x [0, rows a sqrt(3)/2]``.

    Row ``n`` lies at ``y = n a sqrt(3)/2``.  Even rows hold ``cols + 1`` points from ``x = 0``
    to ``x = W``, odd rows ``cols`` points offset by ``a/2``.  Returns an array (n_points, 4)
    of ``x, y, m, n`` with the integer lattice coordinates ``(m, n)`` of
    ``m e1 + n e2``, ``e1 = a (1, 0)``, ``e2 = a (1/2, sqrt(3)/2)``.
    """
    out = []
    for n in range(rows + 1):
        for m in range(-(n // 2), cols - n // 2 - (n % 2) + 1):
            out.append(((m + 0.5 * n) * spacing, n * spacing * math.sqrt(3) / 2, m, n))
    return np.asarray(out, float)


def triangular_lattice(
    spacing: float = 1.0,
    rows: int = 4,
    cols: int = 4,
    *,
    element_size: float | None = None,
    material: Material = DEFAULT_MATERIAL,
    dimension: int = 2,
    bath: ThermalBath | None = None,
    element: str | None = None,
    element_options: dict[str, Any] | None = None,
    shear: SimpleShear | None = None,
) -> ModelSpec:
    r"""A triangular lattice of straight filaments welded at every lattice point.

    The lattice fills the box ``W x H = cols a x rows a sqrt(3)/2``, where ``a`` is the
    spacing.  The bottom row ``y = 0`` and the top row ``y = H`` are lattice rows, so both
    edges carry nodes for the shear supports.  The sides are zig-zag: a filament along 60 or
    120 degrees ends at its last lattice point inside the box.  This is what clipping at the
    box followed by pruning the dangling stubs gives.  Every lattice point is a rigid crosslink
    of all filaments through it (at least two: the corners have two, all other points three),
    so all DOFs are shared there.

    Parameters
    ----------
    spacing : float
        Lattice constant ``a`` (bond length) [length].
    rows, cols : int
        Number of bond rows (``H = rows a sqrt(3)/2``) and bonds per row (``W = cols a``).
    element_size : float, optional
        Largest element length [length]; default ``spacing`` (one element per bond).  Cubic
        Hermite beams represent a bond with end loads exactly, so one element per bond is the
        exact model for static shear.
    material : Material
        Elastic constants of the filaments (needs ``EA``); default the paper's actin.
    dimension, bath, element, element_options
        As in :func:`femld.networks.mikado`.
    shear : SimpleShear, optional
        Simple-shear protocol; an unset ``bottom``/``top`` is filled with ``0``/``H``.

    Returns
    -------
    ModelSpec
        Filaments ``h<n>`` (row ``n`` from the bottom, 0 degrees), ``p<k>`` (60 degrees) and
        ``q<k>`` (120 degrees, both numbered from left to right), and one rigid crosslink per
        lattice point.
    """
    if not (spacing > 0 and math.isfinite(spacing)):
        raise ValueError(f"spacing = {spacing}; give a positive lattice constant")
    if rows < 1 or cols < 1:
        raise ValueError(f"rows = {rows}, cols = {cols}; give at least one of each")
    if material.EA is None:
        raise ValueError("a welded lattice needs an extensible material: give material.EA")
    pts = lattice_points(spacing, rows, cols)
    m, n = pts[:, 2].astype(int), pts[:, 3].astype(int)
    paths = []
    # filaments: constant n (0 deg), constant m (60 deg), constant m + n (120 deg)
    for prefix, key, along in (("h", n, m), ("p", m, n), ("q", m + n, n)):
        lines = [np.flatnonzero(key == val) for val in np.unique(key)]
        lines = [idx for idx in lines if len(idx) >= 2]  # corner points make one-point lines
        for k, idx in enumerate(lines):
            paths.append((f"{prefix}{k}", idx[np.argsort(along[idx])]))
    if shear is not None:
        H = rows * spacing * math.sqrt(3) / 2
        fill = {k: v for k, v in (("bottom", 0.0), ("top", H)) if getattr(shear, k) is None}
        shear = shear.model_copy(update=fill)
    return spec_from_paths(
        pts[:, :2],
        paths,
        material=material,
        element_size=spacing if element_size is None else element_size,
        dimension=dimension,
        bath=bath,
        element=element,
        element_options=element_options,
        shear=shear,
    )


def periodic_triangular_lattice(
    spacing: float = 1.0,
    nx: int = 4,
    ny: int = 4,
    *,
    material: Material = DEFAULT_MATERIAL,
    bath: ThermalBath | None = None,
    element_options: dict[str, Any] | None = None,
    gamma: float = 0.0,
    origin: tuple[float, float] = (0.0, 0.0),
    jitter: float = 0.0,
    seed: int = 0,
) -> ModelSpec:
    r"""A triangular lattice of welded beams filling a periodic cell (2D).

    The cell is ``Lx x Ly = nx a x ny a sqrt(3)/2`` (``ny`` even, so that the lattice tiles it).
    Every bond is a one-element filament ``b<i>_<k>`` from lattice point ``i`` (inside the
    cell) along ``0, 60, 120`` degrees (``k = 0, 1, 2``); its far end may lie in the image cell.
    All bond ends at one lattice point (modulo the cell) are welded by one rigid crosslink.  The
    response to Lees--Edwards shear is affine: :func:`triangular_lattice_modulus` is the exact
    modulus for any such cell.  ``origin`` shifts the lattice against the cell (re-cutting).
    ``jitter > 0`` moves every lattice point by a random vector of length up to ``jitter * a``
    (the same for all its images; ``seed`` picks it): a disordered, non-affine network.
    """
    if not (spacing > 0 and math.isfinite(spacing)):
        raise ValueError(f"spacing = {spacing}; give a positive lattice constant")
    if nx < 3 or ny < 2 or ny % 2:
        raise ValueError(
            f"nx = {nx}, ny = {ny}; a periodic triangular cell needs nx >= 3 and an even ny >= 2"
        )
    if material.EA is None:
        raise ValueError("a welded lattice needs an extensible material: give material.EA")
    a = float(spacing)
    h = a * math.sqrt(3) / 2
    Lx, Ly = nx * a, ny * h
    o = np.asarray(origin, float)
    dirs = [(1.0, 0.0), (0.5, math.sqrt(3) / 2), (-0.5, math.sqrt(3) / 2)]
    steps = [(1, 0), (0, 1), (-1, 1)]  # (dm, dn) of each bond in lattice coordinates

    def wrap(m: int, n: int) -> tuple[int, int]:
        # (m, n) -> (m', n') in the cell: n + ny moves x by ny/2 bonds
        m2 = m + (n // ny) * (ny // 2)
        return (m2 % nx, n % ny)

    rng = np.random.default_rng(seed)
    r = jitter * a * np.sqrt(rng.random((nx, ny)))
    phi = 2 * np.pi * rng.random((nx, ny))
    dj = np.stack([r * np.cos(phi), r * np.sin(phi)], axis=-1)  # (nx, ny, 2)
    filaments, at = [], {}
    for n in range(ny):
        for m in range(nx):
            base = o + np.array([((m + 0.5 * n) * a) % Lx, n * h])
            p = base + dj[m, n]
            for k, (d, st) in enumerate(zip(dirs, steps, strict=True)):
                fid = f"b{n * nx + m}_{k}"
                q = base + a * np.asarray(d) + dj[wrap(m + st[0], n + st[1])]
                filaments.append(
                    Filament(
                        id=fid, points=[p.tolist(), q.tolist()], n_elements=1, material=material
                    )
                )
                at.setdefault((m, n), []).append((fid, 0))
                at.setdefault(wrap(m + st[0], n + st[1]), []).append((fid, 1))
    crosslinks = [RigidCrosslink(type="rigid", nodes=v) for _, v in sorted(at.items())]
    return ModelSpec(
        dimension=2,
        element="beam2d",
        bath=bath,
        filaments=filaments,
        crosslinks=crosslinks,
        periodic=PeriodicCell(box=[Lx, Ly], gamma=gamma, origin=o.tolist()),
        element_options=dict(element_options or {}),
    )


def triangular_lattice_modulus(EA: float, EI: float, spacing: float) -> float:
    r"""Affine shear modulus of an infinite 2D triangular lattice of welded beams.

    .. math::
        G = \frac{\sqrt3}{4}\Big(\frac{EA}{a} + \frac{12\,EI}{a^3}\Big)

    **Derivation.**  Under simple shear ``u = (gamma y, 0)``, a bond of length ``a`` at angle
    ``phi`` stretches by ``eps = gamma cos(phi) sin(phi)`` and its chord rotates by
    ``psi = -gamma sin^2(phi)``.  The lattice has inversion symmetry at every node, so the
    affine translations are in equilibrium.  The node rotations are uniform, and the moment
    balance at a node makes them the mean chord rotation over the three directions,
    ``omega = mean(psi) = -gamma/2`` (the continuum rotation).  Both ends of a bond then turn by
    ``alpha = omega - psi`` relative to its chord.  The bond stores the bending energy
    ``6 EI alpha^2 / a`` (an Euler-Bernoulli beam with equal end rotations, exact for cubic
    Hermite elements) and the stretching energy ``EA a eps^2 / 2``.  Summing over the three
    bonds per node (``phi = 0, 60, 120`` degrees) gives

    * stretching: ``sum eps^2 = 3 gamma^2 / 8``, so ``U = 3 EA a gamma^2 / 16``;
    * bending: ``alpha = -gamma/2, gamma/4, gamma/4``, ``sum alpha^2 = 3 gamma^2 / 8``, so
      ``U = 9 EI gamma^2 / (4 a)``.

    Each node owns the area ``sqrt(3)/2 a^2``.  The modulus is ``G = (U / area) / (gamma^2 /
    2)``, which gives the formula above.  ``tests/test_network_generator.py`` checks the sums
    numerically and against the femld element stiffness.

    **Units.**  In 2D, ``G`` is an energy per unit area, i.e. a force per unit length
    [force / length], like the shear modulus of a sheet.  femld follows the paper's stress
    convention ``tau = <F> / H^2`` for a square box.  A shear test therefore compares the
    plate force per unit plate length, ``F / (gamma W)``, with this ``G``.  The finite box
    adds edge effects (free zig-zag sides, clamped rows), so the comparison holds for large
    boxes.

    Parameters
    ----------
    EA : float
        Stretching rigidity [force].
    EI : float
        Bending rigidity [energy x length].
    spacing : float
        Lattice constant ``a`` [length].

    Returns
    -------
    float
        ``G`` [force / length].
    """
    a = float(spacing)
    return math.sqrt(3) / 4 * (EA / a + 12 * EI / a**3)
