"""Periodic cells with Lees--Edwards shear: image bookkeeping for :class:`femld.model.Model`.

A periodic scene (``model.periodic: {box: [Lx, Ly(, Lz)], gamma}``) gives its filaments
unwrapped; nodes that coincide modulo the cell are welded by rigid crosslinks.  After welding
every element end refers to a node ``N`` (reference position ``X_N`` in the cell) through an
integer image vector ``n``: the element sees the node at

.. math:: r = X_N + n \\odot L + u_N + \\gamma\\, n_y L_y\\, e_x ,

the last term being the Lees--Edwards offset of the images across y.  The displacement held by
the state is ``u = w + \\gamma (Y - y_0) e_x``: ``x0`` carries the affine field, ``q`` the
non-affine part ``w`` (the drag of a solvent sheared affinely acts on ``w`` only).  Each element
end so gets a constant offset added to its gathered DOFs (:attr:`PeriodicGeometry.offset`),
which leaves every force, tangent and energy routine unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PeriodicGeometry", "nearest_image", "image_index"]


def image_index(d: np.ndarray, box: np.ndarray) -> np.ndarray:
    """Integer image vector ``n = round(d / L)`` of displacement(s) ``d`` (..., dim)."""
    return np.rint(np.asarray(d, float) / box).astype(np.int64)


def nearest_image(d: np.ndarray, box: np.ndarray) -> np.ndarray:
    """``d - n L`` with ``n = round(d / L)``: the shortest periodic copy of ``d``."""
    d = np.asarray(d, float)
    return d - image_index(d, box) * box


@dataclass(frozen=True, eq=False)
class PeriodicGeometry:
    """Where a periodic model's images are.

    Attributes
    ----------
    box : ndarray (dim,)
        Cell lengths ``L``.
    origin : ndarray (dim,)
        Cell corner; the affine field is ``gamma (y - origin_y) e_x``.
    gamma : float
        Imposed Lees--Edwards shear strain.
    end_image : ndarray of int (n_el, 2, dim)
        Image vector ``n`` of each element end.
    static_offset : ndarray (n_el, 2, dim)
        ``X_N + n L - X_e``: zero for filament elements, the pre-stretch ``(d - l0) d/|d|`` at
        the far end of a spring crosslink whose rest length differs from its length.
    pinned : ndarray of int
        Nodes whose translation is fixed (one per connected cluster without a support).
    volume : float
        Cell area (2D) or volume (3D).
    """

    box: np.ndarray
    origin: np.ndarray
    gamma: float
    end_image: np.ndarray
    static_offset: np.ndarray
    pinned: np.ndarray

    @property
    def dimension(self) -> int:
        return len(self.box)

    @property
    def volume(self) -> float:
        return float(np.prod(self.box))

    def end_shift(self, gamma: float | None = None) -> np.ndarray:
        """Translation added to each element end (n_el, 2, dim) at strain ``gamma``."""
        g = self.gamma if gamma is None else float(gamma)
        s = self.static_offset.copy()
        s[..., 0] += g * self.end_image[..., 1] * self.box[1]
        return s

    def shear_direction(self) -> np.ndarray:
        """``d shift / d gamma`` of each element end (n_el, 2, dim): ``n_y L_y e_x``."""
        d = np.zeros(self.static_offset.shape)
        d[..., 0] = self.end_image[..., 1] * self.box[1]
        return d

    def affine(self, X: np.ndarray, gamma: float | None = None) -> np.ndarray:
        """Affine displacement ``gamma (y - y0) e_x`` of points ``X`` (n, dim)."""
        g = self.gamma if gamma is None else float(gamma)
        u = np.zeros_like(np.asarray(X, float))
        u[:, 0] = g * (X[:, 1] - self.origin[1])
        return u

    def on_face(self, X: np.ndarray, tol: float) -> np.ndarray:
        """True for points (n, dim) on a face of the cell (within ``tol`` times the cell size)."""
        f = (np.asarray(X, float) - self.origin) / self.box
        return np.any(np.abs(f - np.rint(f)) < tol, axis=-1)
