"""Independent static check of femld's zero-temperature network solutions against OpenSees.

The same mesh (one OpenSees ``elasticBeamColumn`` per femld element, nodes welded where femld
welds them) is sheared by the plate in both codes (:mod:`femld.validation.opensees`):

* linear response (femld's reference stiffness vs OpenSees ``Linear``): displacements and plate
  force agree to round-off (measured 1e-14 on the hand-made network, 1e-10 on the Mikado one);
* ``gamma = 10 %`` (femld ``frame: corotational`` vs OpenSees ``Corotational``): they differ by
  femld's shallow-arch membrane term ``(2 phi1^2 - phi1 phi2 + 2 phi2^2) / 30``, which the
  chord-only OpenSees element lacks.  Removing that term from femld makes the two agree to
  1e-14, so the difference is a discretisation difference of order ``phi^2 ~ h^2``: it falls by
  4 per halving of ``h`` and is below 1e-3 at ``h = L / 32``.  femld's plate force is already
  mesh-converged to 1e-4 at ``h = L / 4``; OpenSees's converges to it as ``h^2``;
* the fixed (von Karman) frame at 10 % is off by about 1 % (mesh independent), which the
  comparison resolves.

openseespy comes with the ``validation`` extra (``pip install femld[validation]``; ``make test``
installs it).  Where it is absent the tests are skipped, except under CI (``CI`` or
``FEMLD_REQUIRE_VALIDATION`` set, or ``HYPOTHESIS_PROFILE=ci`` as ``make test`` sets it), where
they fail with the install hint instead.
"""

from __future__ import annotations

import os
import sys
from functools import cache

import numpy as np
import pytest

from femld.scene import Filament, Material, ModelSpec
from femld.validation import femld_shear, opensees_shear, require_opensees

try:
    import openseespy.opensees  # noqa: F401

    HAVE_OPENSEES = True
except ImportError:
    HAVE_OPENSEES = False

REQUIRED = bool(os.environ.get("CI") or os.environ.get("FEMLD_REQUIRE_VALIDATION")) or (
    os.environ.get("HYPOTHESIS_PROFILE") == "ci"
)
needs_opensees = pytest.mark.skipif(
    not HAVE_OPENSEES and not REQUIRED,
    reason="openseespy is not installed; `pip install femld[validation]` runs the OpenSees check",
)

PATH = (0.02, 0.05, 0.1)  # femld's continuation to gamma = 10 %


# -- networks -------------------------------------------------------------------------------------
def braced_frame(h: float, frame: str = "corotational", plate: str = "clamp") -> ModelSpec:
    """Two verticals (x = 0, 1), a horizontal at y = 1/2 welded to both, and a diagonal from
    (0, 0) to (1, 1) welded to the horizontal at the centre (its corner ends sit on the clamped
    bottom and on the plate, so they are not welded to the verticals)."""
    mat = Material(EI=1.0, EA=1e3)
    pts = {
        "left": [[0, 0], [0, 0.5], [0, 1]],
        "right": [[1, 0], [1, 0.5], [1, 1]],
        "mid": [[0, 0.5], [0.5, 0.5], [1, 0.5]],
        "diag": [[0, 0], [0.5, 0.5], [1, 1]],
    }
    fils = [Filament(id=k, points=p, element_size=h, material=mat) for k, p in pts.items()]
    v = {f.id: f.vertex_nodes() for f in fils}
    links = [
        [["left", v["left"][1]], ["mid", "start"]],
        [["right", v["right"][1]], ["mid", "end"]],
        [["mid", v["mid"][1]], ["diag", v["diag"][1]]],
    ]
    return ModelSpec(
        filaments=fils,
        crosslinks=[{"type": "rigid", "nodes": n} for n in links],
        element_options={"frame": frame},
        shear={"plate": plate},
    )


def mikado_network(h: float, frame: str = "corotational") -> ModelSpec:
    """A random Mikado network (about 40 filaments and 75 crosslinks) of the paper's actin
    (EI = 100, EA = 1e6 in units of kT and L) in a 2 L x 2 L box."""
    from femld.networks import mikado

    return mikado(40, box=(2, 2), seed=1, element_size=h, element_options={"frame": frame})


NETWORKS = {"braced": braced_frame, "mikado": mikado_network}


@cache
def femld_result(net: str, h: float, frame: str, gamma: float, linear: bool, plate="clamp"):
    kw = {"plate": plate} if net == "braced" else {}
    spec = NETWORKS[net](h, frame, **kw)
    path = None if linear else [g for g in PATH if g <= gamma]
    return femld_shear(spec, gamma, linear=linear, path=path)


@cache
def opensees_result(net: str, h: float, transformation: str, gamma: float, plate="clamp"):
    kw = {"plate": plate} if net == "braced" else {}
    return opensees_shear(NETWORKS[net](h, **kw), gamma, transformation=transformation)


def rel_diff(U: np.ndarray, ref: np.ndarray) -> float:
    """Largest nodal difference relative to the largest reference value, separately for the
    translations and the rotations (their units differ), the worse of the two."""
    dt = np.abs(U[:, :2] - ref[:, :2]).max() / np.abs(ref[:, :2]).max()
    dr = np.abs(U[:, 2] - ref[:, 2]).max() / np.abs(ref[:, 2]).max()
    return float(max(dt, dr))


# -- tests ----------------------------------------------------------------------------------------
def test_missing_openseespy_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "openseespy", None)
    monkeypatch.setitem(sys.modules, "openseespy.opensees", None)
    with pytest.raises(ImportError, match=r"femld\[validation\]"):
        require_opensees()


@needs_opensees
@pytest.mark.parametrize(
    "net, h, plate",
    [("braced", 0.125, "clamp"), ("braced", 0.125, "hinge"), ("mikado", 0.1, "clamp")],
)
def test_linear_response_matches_opensees(net, h, plate):
    gamma = 1e-3
    U, F = femld_result(net, h, "corotational", gamma, True, plate)
    ref = opensees_result(net, h, "Linear", gamma, plate)
    assert F > 0 and ref.F > 0  # both: the force the plate exerts, resisting the shear
    assert rel_diff(U, ref.U) < 1e-6
    assert abs(F - ref.F) < 1e-6 * abs(ref.F)


@needs_opensees
@pytest.mark.parametrize("net", ["braced", "mikado"])
def test_corotational_10_percent_matches_opensees(net):
    h = 1 / 32
    U, F = femld_result(net, h, "corotational", 0.1, False)
    ref = opensees_result(net, h, "Corotational", 0.1)
    # measured: braced 6.2e-4 (U) and 1.5e-4 (F); mikado 1.3e-4 and 4.8e-4
    assert rel_diff(U, ref.U) < 1e-3
    assert abs(F - ref.F) < 1e-3 * abs(ref.F)


@needs_opensees
def test_corotational_difference_is_the_second_order_arch_term():
    """The femld - OpenSees difference falls as h^2 (4x per halving), and it is OpenSees's
    discretisation error: femld's force hardly moves with the mesh while OpenSees's does."""
    d, Ff, Fo = [], [], []
    for h in (1 / 8, 1 / 16):
        U, F = femld_result("braced", h, "corotational", 0.1, False)
        ref = opensees_result("braced", h, "Corotational", 0.1)
        d.append(rel_diff(U, ref.U))
        Ff.append(F)
        Fo.append(ref.F)
    assert 3.0 < d[0] / d[1] < 5.0  # measured 3.98
    assert abs(Ff[1] - Ff[0]) < 1e-4 * abs(Ff[1])  # measured 4e-5
    assert abs(Fo[1] - Fo[0]) > 1e-3 * abs(Fo[1])  # measured 1.7e-3


@needs_opensees
@pytest.mark.parametrize("net, h", [("braced", 1 / 16), ("mikado", 1 / 32)])
def test_fixed_frame_is_resolved_as_off_at_10_percent(net, h):
    """The fixed (von Karman) frame's error at 10 % strain is far above the corotational one,
    so the comparison tells the two frames apart (measured 0.9 % and 1.6 % in the force)."""
    U, F = femld_result(net, h, "fixed", 0.1, False)
    Uc, Fc = femld_result(net, h, "corotational", 0.1, False)
    ref = opensees_result(net, h, "Corotational", 0.1)
    assert abs(F - ref.F) > 5e-3 * abs(ref.F)
    assert abs(F - ref.F) > 5 * abs(Fc - ref.F)
    assert rel_diff(U, ref.U) > 3 * rel_diff(Uc, ref.U)
