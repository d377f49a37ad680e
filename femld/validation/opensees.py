r"""Independent static check of femld's zero-temperature network solutions against OpenSees.

The source paper compared its finite element networks with Abaqus; here the same mesh is
rebuilt in OpenSees (``openseespy``, optional extra ``femld[validation]``) and solved there:

* one OpenSees node per femld node (``model.X``, crosslinked nodes already welded);
* one ``elasticBeamColumn`` per femld element with ``E = 1``, ``A = EA``, ``Iz = EI``, so that
  ``E A`` and ``E Iz`` are femld's stretching and bending rigidities (Euler-Bernoulli, the same
  cubic Hermite / linear axial interpolation as ``beam2d``);
* geometric transformation ``Linear`` (small displacements: compare with femld's reference
  stiffness, the linear response of :func:`femld.networks.shear.linear_modulus`) or
  ``Corotational`` (exact rigid rotations: compare with ``element_options: {frame:
  corotational}``);
* the constraints of the compiled model: every full DOF that femld eliminates (a row of ``P``
  that is zero) is fixed in OpenSees, homogeneous ones with ``fix`` and the others (the plate
  displacement ``Delta = gamma H``, prescribed supports) with ``sp`` in a ``Plain`` pattern on a
  ``Linear`` time series, stepped from load factor 0 to 1 by ``LoadControl`` and enforced
  exactly by the ``Transformation`` constraint handler.  External nodal loads (``model.f_full``,
  femld's consistent nodal loads) ride on the same pattern.

Sign of the plate force: :attr:`OpenSeesResult.F` is the sum of the x-reactions over the plate
nodes, i.e. the force the plate exerts on the network; it is positive when the network resists
positive shear, the convention of :func:`femld.observables.plate_force`.

Loading: the Linux wheel (``openseespylinux``) bundles ``libblas.so.3`` and ``liblapack.so.3``
next to its compiled module, but its ``liblapack.so.3`` carries no run path, so the dynamic
linker looks for that library's own ``libblas.so.3`` in the system directories only and the
import fails on a machine without the system BLAS (``RuntimeError: Failed to import openseespy
on Linux``; openseespy hides the cause).  :func:`require_opensees` finds the missing library in
the import's exception chain and, where the wheel bundles it, loads that copy first (a loaded
library satisfies later look-ups of its soname) and imports again.  Where openseespy still cannot
load, it raises :class:`OpenSeesUnavailable` (an ``ImportError``) naming the missing system
library and the Debian/Ubuntu package that provides it; :func:`opensees_unavailable` returns the
same reason as a string, for skipping.

Example::

    from femld.validation import opensees_shear, femld_shear
    ref = opensees_shear(spec, 0.1, transformation="Corotational", n_steps=50)
    U, F = femld_shear(spec, 0.1, path=[0.02, 0.05, 0.1])   # spec with frame: corotational
"""

from __future__ import annotations

import ctypes
import importlib
import importlib.util
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ModelError
from ..model import Model
from ..scene import ModelSpec

__all__ = [
    "OpenSeesResult",
    "OpenSeesUnavailable",
    "opensees_shear",
    "femld_shear",
    "require_opensees",
    "opensees_unavailable",
    "openseespy_installed",
]

_MISSING = (
    "the OpenSees cross-check needs openseespy, which is not installed; install the optional "
    "extra with `pip install femld[validation]` (or `pip install openseespy`)"
)

# Debian/Ubuntu packages of the shared libraries the openseespy wheel links against
_SYSTEM_PACKAGES = {
    "libblas.so.3": "libblas3",
    "liblapack.so.3": "liblapack3",
    "libgfortran.so.4": "libgfortran4",
    "libgfortran.so.5": "libgfortran5",
    "libgomp.so.1": "libgomp1",
    "libquadmath.so.0": "libquadmath0",
}
_NOT_FOUND = re.compile(r"([\w.+-]+\.so(?:\.\d+)*): cannot open shared object file")


class OpenSeesUnavailable(ImportError):
    """openseespy is not installed, or is installed but cannot load.

    Attributes
    ----------
    reason : str
        Short reason, e.g. ``"openseespy cannot load (RuntimeError: ...: needs the system
        library libblas.so.3; apt-get install libblas3)"``.
    """

    def __init__(self, message: str, reason: str):
        super().__init__(message)
        self.reason = reason


def openseespy_installed() -> bool:
    """Whether openseespy is installed (found by the import system), loadable or not."""
    try:
        return importlib.util.find_spec("openseespy") is not None
    except (ImportError, ValueError):  # a broken or half-removed install
        return False


def _import_opensees():
    return importlib.import_module("openseespy.opensees")


def _chain(exc: BaseException) -> list[BaseException]:
    """``exc`` and the exceptions it was raised from or during, outermost first."""
    out: list[BaseException] = []
    while exc is not None and exc not in out:
        out.append(exc)
        exc = exc.__cause__ or exc.__context__
    return out


def _missing_library(exc: BaseException) -> str | None:
    """The shared library whose absence made the import fail, from the exception chain."""
    for e in reversed(_chain(exc)):
        m = _NOT_FOUND.search(str(e))
        if m:
            return m.group(1)
    return None


def _bundled_library(name: str) -> Path | None:
    """The openseespy Linux wheel's own copy of the shared library ``name``, if it ships one."""
    try:
        spec = importlib.util.find_spec("openseespylinux")
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    for root in spec.submodule_search_locations:
        path = Path(root) / "lib" / name
        if path.is_file():
            return path
    return None


def _preload_bundled(name: str) -> bool:
    """Load the wheel's bundled ``name`` so that the libraries needing it find it loaded."""
    path = _bundled_library(name)
    if path is None:
        return False
    try:
        ctypes.CDLL(str(path))
    except OSError:
        return False
    return True


def _load_failure(exc: BaseException, missing: str | None) -> str:
    head = f"{type(exc).__name__}: {str(exc).strip() or 'no message'}"
    if missing is not None:
        package = _SYSTEM_PACKAGES.get(missing)
        fix = f"apt-get install {package}" if package else "install the package that provides it"
        return f"openseespy cannot load ({head}: needs the system library {missing}; {fix})"
    root = _chain(exc)[-1]
    if root is not exc:
        head += f"; cause {type(root).__name__}: {str(root).strip()}"
    return f"openseespy cannot load ({head})"


def _load():
    """``(module, None)`` where openseespy loads, else ``(None, reason)``."""
    if not openseespy_installed():
        return None, "openseespy is not installed; `pip install femld[validation]` installs it"
    tried: set[str] = set()
    while True:
        try:
            return _import_opensees(), None
        except Exception as e:  # openseespy turns every load failure into a RuntimeError
            missing = _missing_library(e)
            # retry once per bundled library; a library it still lacks ends the attempt
            if missing is None or missing in tried or not _preload_bundled(missing):
                return None, _load_failure(e, missing)
            tried.add(missing)


def opensees_unavailable() -> str | None:
    """Why the OpenSees check cannot run here (a one-line reason), or None where it can."""
    return _load()[1]


def require_opensees():
    """The ``openseespy.opensees`` module.

    Raises
    ------
    OpenSeesUnavailable
        An ``ImportError`` naming the ``validation`` extra where openseespy is not installed,
        or the missing system library (and its package) where it is installed but cannot load.
    """
    ops, reason = _load()
    if ops is not None:
        return ops
    if not openseespy_installed():
        raise OpenSeesUnavailable(_MISSING, reason)
    raise OpenSeesUnavailable(f"the OpenSees cross-check cannot run: {reason}", reason)


@dataclass(frozen=True)
class OpenSeesResult:
    """OpenSees solution on the femld mesh.

    Attributes
    ----------
    U : ndarray (n_nodes, 3)
        Nodal displacements ``(u_x, u_y, theta)`` in femld's node order.
    F : float
        x-force the plate exerts on the network (sum of the plate nodes' x-reactions).
    reactions : ndarray (n_nodes, 3)
        Nodal reactions (zero on free DOFs).
    gamma : float
    transformation : str
    n_steps : int
        Load steps taken (more than asked where a step had to be cut).
    """

    U: np.ndarray
    F: float
    reactions: np.ndarray
    gamma: float
    transformation: str
    n_steps: int

    @property
    def x(self) -> np.ndarray:
        """Displacements as femld's full DOF vector (node * 3 + k)."""
        return self.U.ravel()


def _sheared_model(spec: ModelSpec | Model, gamma: float) -> Model:
    from ..networks.shear import sheared

    if isinstance(spec, Model):
        spec = spec.spec
    return Model.from_spec(sheared(spec, gamma))


def _constraints(model: Model) -> tuple[np.ndarray, np.ndarray]:
    """Fixed-DOF mask (n_nodes, 3) and prescribed values from ``x = P q + x0``."""
    # P has orthonormal columns, so P P^T projects onto the free displacements and its
    # diagonal (the squared row norms of P) is 1 on a free DOF and 0 on an eliminated one;
    # femld may rotate a node's translation basis (axial direction first), which is fine
    P = model.P.tocsr()
    w = np.asarray(P.multiply(P).sum(axis=1)).ravel()
    fixed = w < 0.5
    if not np.allclose(w, np.where(fixed, 0.0, 1.0), atol=1e-9):
        raise ModelError(
            "opensees_shear: the model constrains a node along an oblique direction (neither "
            "u_x, u_y nor theta), which the OpenSees export does not translate; use supports "
            "that fix or free whole DOFs"
        )
    n = len(model.X)
    return fixed.reshape(n, 3), np.asarray(model.x0).reshape(n, 3)


def _default_steps(model: Model, prescribed: np.ndarray, values: np.ndarray) -> int:
    """Load steps that move a prescribed node by at most 10 % of its shortest element (>= 20).

    Newton's first iterate of a step moves only the prescribed nodes, which rotates the
    elements at the plate by ``step / h``; Newton on co-rotational beams diverges when that
    rotation is large (seen at ``0.16`` rad, fine at ``0.1``).
    """
    moved = prescribed.any(axis=1)
    touch = moved[model.element_nodes].any(axis=1)
    if not touch.any():
        return 20
    h = float(np.min(np.asarray(model.elements.length)[touch]))
    return max(20, math.ceil(10.0 * float(np.max(np.abs(values[prescribed]))) / h))


def opensees_shear(
    spec: ModelSpec | Model,
    gamma: float,
    transformation: str = "Linear",
    n_steps: int | None = None,
    tol: float = 1e-10,
    max_iter: int = 25,
) -> OpenSeesResult:
    """Solve femld's simple-shear problem at strain ``gamma`` with OpenSees.

    Parameters
    ----------
    spec : ModelSpec or Model
        A 2D ``beam2d`` network with ``material.EA``; the shear protocol is added (or its
        ``gamma`` replaced), keeping ``plate`` and the edges of ``spec.shear``.
    gamma : float
        Shear strain; the plate moves by ``Delta = gamma H``.
    transformation : {"Linear", "Corotational"}
        OpenSees geometric transformation of every element.
    n_steps : int, optional
        Load steps from 0 to ``Delta`` (default 1 for ``Linear``; for ``Corotational`` enough
        that each step moves the plate by at most 10 % of the shortest element, at least 20).
        A step where Newton fails is retried with half the increment.
    tol, max_iter : float, int
        ``Corotational``: Newton stops when the norm of the displacement increment is below
        ``tol`` times the largest prescribed displacement (OpenSees ``NormDispIncr``), after at
        most ``max_iter`` iterations per step.  ``Linear`` takes one exact solve per step
        (OpenSees ``Linear`` algorithm), so neither applies.

    Returns
    -------
    OpenSeesResult
    """
    ops = require_opensees()
    if transformation not in ("Linear", "Corotational"):
        raise ValueError(f"transformation = {transformation!r}; use 'Linear' or 'Corotational'")
    model = _sheared_model(spec, gamma)
    if model.dimension != 2 or model.node_dofs != 3:
        raise ModelError("opensees_shear handles 2D beam models (node DOFs u_x, u_y, theta)")
    EA = model.elements.EA
    if EA is None or np.any(np.asarray(EA) <= 0):
        raise ModelError(
            "opensees_shear needs material.EA on every filament (OpenSees beams are extensible)"
        )
    EI = np.asarray(model.elements.EI, float)
    EA = np.asarray(EA, float)
    fixed, values = _constraints(model)
    loads = np.asarray(model.f_full).reshape(-1, 3)
    n = len(model.X)
    prescribed = fixed & (values != 0.0)
    homogeneous = fixed & ~prescribed
    if n_steps is None:
        n_steps = 1 if transformation == "Linear" else _default_steps(model, prescribed, values)

    ops.wipe()
    ops.model("basic", "-ndm", 2, "-ndf", 3)
    for i, (xx, yy) in enumerate(model.X):
        ops.node(i + 1, float(xx), float(yy))
    for i in np.flatnonzero(homogeneous.any(axis=1)):
        ops.fix(int(i) + 1, *[int(b) for b in homogeneous[i]])
    ops.geomTransf(transformation, 1)
    for e, (a, b) in enumerate(model.element_nodes):
        ops.element(
            "elasticBeamColumn", e + 1, int(a) + 1, int(b) + 1, float(EA[e]), 1.0, float(EI[e]), 1
        )
    ops.timeSeries("Linear", 1)
    ops.pattern("Plain", 1, 1)
    for i, k in zip(*np.nonzero(prescribed), strict=True):
        ops.sp(int(i) + 1, int(k) + 1, float(values[i, k]))
    for i in np.flatnonzero(np.any(loads != 0.0, axis=1) & ~fixed.all(axis=1)):
        ops.load(int(i) + 1, *[float(v) for v in loads[i]])
    ops.constraints("Transformation")
    ops.numberer("RCM")
    ops.system("UmfPack")
    if transformation == "Linear":
        ops.algorithm("Linear")
    else:
        scale = float(np.max(np.abs(values[prescribed]))) if prescribed.any() else 1.0
        ops.test("NormDispIncr", tol * scale, max_iter, 0)
        ops.algorithm("Newton")
    ops.integrator("LoadControl", 1.0 / n_steps)
    ops.analysis("Static")
    # load steps of 1 / n_steps; a step where Newton fails is retried with half the increment
    # (up to 10 halvings), which grows back by 1.5 after four good steps in a row
    lam, dlam, steps, streak = 0.0, 1.0 / n_steps, 0, 0
    while lam < 1.0 - 1e-12:
        d = min(dlam, 1.0 - lam)
        ops.integrator("LoadControl", d)
        if ops.analyze(1) == 0:
            lam = ops.getTime()
            steps += 1
            streak += 1
            if streak >= 4:
                dlam, streak = min(1.5 * dlam, 1.0 / n_steps), 0
            continue
        streak = 0
        # a failed StaticAnalysis::analyze reverts the domain to the last committed state
        lam = ops.getTime()
        dlam = 0.5 * d
        if dlam < 1.0 / (n_steps * 2**10):
            ops.wipe()
            raise RuntimeError(
                f"OpenSees ({transformation}) did not converge beyond gamma = {gamma * lam:.4g} "
                f"even with the load step cut to {dlam:.3g} of the plate displacement; give "
                "more n_steps or a looser tol"
            )
    ops.reactions()
    U = np.array([ops.nodeDisp(i + 1) for i in range(n)], float)
    R = np.array([ops.nodeReaction(i + 1) for i in range(n)], float)
    ops.wipe()
    F = float(R[model.shear.top, 0].sum())
    return OpenSeesResult(U, F, R, float(gamma), transformation, steps)


def femld_shear(
    spec: ModelSpec | Model,
    gamma: float,
    *,
    linear: bool = False,
    path: Sequence[float] | None = None,
    tol: float = 1e-11,
) -> tuple[np.ndarray, float]:
    """femld's zero-temperature solution in the same form as :func:`opensees_shear`.

    ``linear=True``: the reference-stiffness response ``K q = -P^T K_full x0`` (as in
    :func:`femld.networks.shear.linear_modulus`), plate force ``F = sum (K_full x)_plate``.
    Otherwise the static Newton equilibrium of the scene's element (fixed frame or
    ``element_options: {frame: corotational}``) by :func:`femld.networks.shear.athermal_response`
    along ``path`` (default ``[gamma]``; its last level must be ``gamma``).

    Returns ``(U, F)`` with ``U`` of shape (n_nodes, 3).
    """
    import scipy.sparse.linalg as spla

    from ..networks.shear import athermal_response

    model = _sheared_model(spec, gamma)
    if linear:
        rhs = -np.asarray(model.P.T @ (model.K_full @ model.x0))
        q = spla.splu(model.K.tocsc()).solve(rhs)
        x = model.P @ q + model.x0
        F = float((model.K_full @ x)[model.shear.top * model.node_dofs].sum())
        return x.reshape(-1, 3), F
    path = [float(gamma)] if path is None else [float(g) for g in path]
    if not np.isclose(path[-1], gamma):
        raise ValueError(f"path must end at gamma = {gamma}, not {path[-1]}")
    res = athermal_response(model.spec, path, tol=tol)
    _, F, _, q = res[-1]
    x = model.full(np.asarray(q)[None, :])[0]
    return x.reshape(-1, 3), float(F)
