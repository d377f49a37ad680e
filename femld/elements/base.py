"""The element protocol: a batch of same-type elements, vectorised over elements and ensemble.

An element type is one class holding *all* elements of that type in a model, so that every
operation is a handful of numpy calls regardless of the element count.  Element matrices and
vectors are returned in the **global frame** ordered node by node: ``node_dofs`` entries for node
1, then for node 2.  Elements know nothing about integrators, supports or the reduced DOF space.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar

import numpy as np

__all__ = ["ElementBatch", "gauss_legendre"]


def gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre points on [0, 1] and weights summing to 1 (exact to degree 2n-1)."""
    x, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (x + 1.0), 0.5 * w


class ElementBatch(ABC):
    """All elements of one type in a model.

    Parameters
    ----------
    X1, X2 : ndarray, shape (n_el, dim)
        Reference (undeformed) coordinates of each element's first and second node.
    EI : ndarray, shape (n_el,)
        Bending rigidity of each element.
    EA : ndarray or None, shape (n_el,)
        Stretching rigidity; None for an inextensible, small-deflection (linear) model.
    options : dict
        Element options from the scene's ``element_options``.
    material : dict of ndarray, optional
        Further per-element material fields (n_el,) that the scene gives for every filament:
        ``GJ`` (torsional rigidity) and ``twist_bend`` (twist-bend coupling, Eq. 20).  Element
        types that do not use a field ignore it.

    Notes
    -----
    Subclasses define ``name``, ``dimension``, ``node_dofs`` (DOFs per node in the global frame),
    ``translation_dofs`` and ``rotation_dofs`` (positions of each kind inside a node block).
    """

    name: ClassVar[str]
    dimension: ClassVar[int]
    node_dofs: ClassVar[int]
    translation_dofs: ClassVar[tuple[int, ...]]
    rotation_dofs: ClassVar[tuple[int, ...]]
    #: element_options keys this type accepts
    option_names: ClassVar[tuple[str, ...]] = ()

    def __init__(
        self,
        X1: np.ndarray,
        X2: np.ndarray,
        EI: np.ndarray,
        EA: np.ndarray | None,
        options: dict[str, Any] | None = None,
        material: dict[str, np.ndarray] | None = None,
    ):
        self.X1 = np.asarray(X1, dtype=float)
        self.X2 = np.asarray(X2, dtype=float)
        self.n_el = self.X1.shape[0]
        d = self.X2 - self.X1
        self.length = np.linalg.norm(d, axis=1)
        self.tangent = d / self.length[:, None]
        self.EI = np.broadcast_to(np.asarray(EI, dtype=float), (self.n_el,)).copy()
        self.EA = (
            None if EA is None else np.broadcast_to(np.asarray(EA, float), (self.n_el,)).copy()
        )
        options = dict(options or {})
        unknown = set(options) - set(self.option_names)
        if unknown:
            raise ValueError(
                f"element_options: {sorted(unknown)} not understood by element {self.name!r}; "
                f"it accepts {list(self.option_names)}"
            )
        self.options = options
        self.material = {
            k: np.broadcast_to(np.asarray(v, float), (self.n_el,)).copy()
            for k, v in (material or {}).items()
        }

    # -- capabilities the model and the solvers ask for (a plugin overrides what differs) -------
    #: further per-element material fields (scene ``material`` keys beyond EI and EA) that this
    #: type reads, e.g. ``("GJ", "twist_bend")``; the model passes exactly these when every
    #: filament gives them, as arrays (n_el,) in ``self.material``
    material_fields: ClassVar[tuple[str, ...]] = ()
    #: membrane strain of the stretching energy: ``"averaged"`` (element-averaged, the solvers'
    #: closed-form condensation applies), ``"full"`` (pointwise) or None (no stretching term)
    membrane: str | None = None

    @property
    def nonlinear(self) -> bool:
        """True when the elements carry stretching with the von Karman strain."""
        return self.EA is not None

    @property
    def quadratic_strain(self) -> bool:
        """True when :meth:`axial_strain` is exactly a quadratic polynomial of the element DOFs
        (the fixed frame's von Karman strain): the solvers read it off once and condense the
        drag-free DOFs in closed form.  False (a co-rotational frame): they call the element
        methods and solve the fast-DOF equilibrium by Newton's method.

        The default is False, the general path that is right for any element; a type whose
        strain is quadratic says so (``beam2d``/``beam3d`` in the fixed frame), since the
        closed-form condensation is wrong for any other strain."""
        return False

    def tangent_stiffness_columns(self, xe: np.ndarray, columns) -> np.ndarray:
        """:meth:`tangent_stiffness` where only the element DOF positions ``columns`` are needed
        (the solvers' fast-DOF block): entries in those rows and columns must be exact, the
        others may be anything.  The default computes the whole tangent; a type whose tangent
        is expensive computes only those columns."""
        return self.tangent_stiffness(xe)

    # -- geometry ------------------------------------------------------------------------------
    @abstractmethod
    def transverse_directions(self) -> np.ndarray:
        """Unit transverse directions, shape (n_el, dim - 1, dim)."""

    @abstractmethod
    def bending_rotation_directions(self) -> np.ndarray:
        """Global rotation directions that carry bending, shape (n_el, k, len(rotation_dofs)).

        The model keeps, at each node, only the span of these directions of the adjacent
        elements (torsion is not modelled).
        """

    # -- constant matrices (global frame) --------------------------------------------------------
    @abstractmethod
    def bending_stiffness(self) -> np.ndarray:
        """Linear bending stiffness, shape (n_el, 2 node_dofs, 2 node_dofs)."""

    @abstractmethod
    def axial_stiffness(self) -> np.ndarray:
        """Linear axial stiffness ``EA/dx``, same shape (zero when ``EA`` is None)."""

    @abstractmethod
    def friction(self, xi: float, xi_axial: float) -> np.ndarray:
        """Consistent friction matrix ``int xi N^T N dx`` (transverse) plus axial part."""

    @abstractmethod
    def distributed_load(self, q: np.ndarray) -> np.ndarray:
        """Consistent nodal loads of a uniform force per length ``q`` (n_el, dim) [global]."""

    @abstractmethod
    def uniform_transverse_unit_loads(self) -> np.ndarray:
        """Nodal loads of a unit uniform load along each local transverse direction.

        Shape (n_el, dim - 1, 2 node_dofs); used for the paper's element noise (Eq. 8).
        """

    @abstractmethod
    def uniform_axial_unit_loads(self) -> np.ndarray:
        """Nodal loads of a unit uniform axial load, shape (n_el, 1, 2 node_dofs)."""

    # -- nonlinear (finite deflection) ----------------------------------------------------------
    def set_central(self, mask: np.ndarray) -> None:
        """Make the elements ``mask`` (n_el,) bool central springs: their axial strain is the
        chord's alone, ``(l - l0)/l0`` (co-rotational) or ``du/l0 + |dw|^2 / (2 l0^2)`` (fixed
        frame), with no contribution of the end rotations, so the energy is ``k (l - l0)^2 / 2``
        with ``k = EA / l0`` plus the bending energy of their ``EI``.  Spring crosslinks use it;
        an element type that cannot do this raises :class:`NotImplementedError`."""
        raise NotImplementedError(f"element {self.name!r} has no central-spring form")

    @abstractmethod
    def energy(self, xe: np.ndarray) -> np.ndarray:
        """Elastic energy of each element for global element DOFs ``xe`` (..., n_el, 2 nd)."""

    @abstractmethod
    def internal_force(self, xe: np.ndarray) -> np.ndarray:
        """Gradient of :meth:`energy` with respect to ``xe``, same shape as ``xe``."""

    @abstractmethod
    def tangent_stiffness(self, xe: np.ndarray) -> np.ndarray:
        """Hessian of :meth:`energy`, shape (..., n_el, 2 nd, 2 nd)."""

    @abstractmethod
    def axial_strain(self, xe: np.ndarray) -> np.ndarray:
        """Element-averaged axial (membrane) strain, shape (..., n_el)."""

    # -- stretching coordinates (the exact sampler's stiff-shell projection) ---------------------
    #: the type implements :meth:`axial_strain_gradient` and :meth:`axial_strain_hessian`
    stretch_methods: ClassVar[bool] = False

    @property
    def stretch_coordinates(self) -> bool:
        r"""True when the stretching energy is exactly ``EA l0 eps^2 / 2`` in the element-averaged
        strain :meth:`axial_strain` (``EA`` given, ``membrane: averaged``) and the type gives its
        gradient and Hessian (:attr:`stretch_methods`): the ``metropolis`` sampler can then
        project its proposals onto the stiff shells (:mod:`femld.stiff`).  Elsewhere (the default
        of a plugin type) the linearised proposal alone is used."""
        return self.stretch_methods and self.EA is not None and self.membrane == "averaged"

    def _require_stretch(self) -> None:
        if not self.stretch_coordinates:
            raise NotImplementedError(
                f"element {self.name!r}: stretching coordinates need material.EA and the "
                "averaged membrane strain"
            )

    def axial_strain_gradient(self, xe: np.ndarray) -> np.ndarray:
        r""":math:`\partial\varepsilon_e / \partial x_e` of :meth:`axial_strain` in the global
        element DOFs, shape (..., n_el, 2 node_dofs) [1 / length for translations]."""
        raise NotImplementedError(f"element {self.name!r} gives no axial strain gradient")

    def axial_strain_hessian(self, xe: np.ndarray) -> np.ndarray:
        r""":math:`\partial^2\varepsilon_e / \partial x_e^2` of :meth:`axial_strain`, shape
        (..., n_el, 2 nd, 2 nd) [1 / length^2 for translations]."""
        raise NotImplementedError(f"element {self.name!r} gives no axial strain Hessian")

    def axial_geometric_stiffness(self, xe: np.ndarray) -> np.ndarray:
        r"""The part :math:`EA\,l_0\,\varepsilon\,\partial^2\varepsilon/\partial x^2` of
        :meth:`tangent_stiffness` (the axial force times the curvature of the strain), shape
        (..., n_el, 2 nd, 2 nd).  The tangent without it, :math:`K_b + EA\,l_0\,\nabla\varepsilon
        \nabla\varepsilon^T`, is the Gauss-Newton tangent of the stretching energy: it does not
        change with the thermal tension fluctuations of a stiff filament."""
        c = (self.EA * self.length) * self.axial_strain(xe)
        return c[..., None, None] * self.axial_strain_hessian(xe)
