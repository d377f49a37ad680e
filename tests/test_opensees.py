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

The OpenSees side of every comparison has two sources, and each test runs with both:

* ``committed``: ``tests/data/opensees_reference.json``, written by
  :mod:`femld.validation.make_reference` (``make opensees-reference``).  It needs no openseespy,
  so the independent check always runs;
* ``live``: OpenSees solved now.  openseespy comes with the ``validation`` extra
  (``pip install femld[validation]``; ``make test`` installs it).  Its Linux wheel needs
  ``libblas.so.3``, which :func:`femld.validation.require_opensees` takes from the wheel itself
  where the system lacks it.  Where openseespy is not installed or still cannot load, the live
  tests are skipped with the reason (e.g. ``openseespy cannot load (RuntimeError: ...: needs the
  system library libblas.so.3; apt-get install libblas3)``).

``test_live_opensees_reproduces_the_committed_reference`` checks that the committed file is what
OpenSees gives today (so a stale file, after a change to the networks or the export, fails).

Under CI (``CI`` or ``FEMLD_REQUIRE_VALIDATION`` set, or ``HYPOTHESIS_PROFILE=ci``, as ``make
test`` sets them) openseespy must be *installed*: where it is not, the live tests fail with the
install hint instead of skipping, since a missing extra is a broken set-up.  They do not demand
that it *load*: a machine without a system library is no reason to fail a suite whose committed
reference still runs the check, so that case is a skip.
"""

from __future__ import annotations

import os
import sys
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from femld.validation import (
    femld_shear,
    opensees_shear,
    opensees_unavailable,
    openseespy_installed,
    require_opensees,
)
from femld.validation import opensees as opensees_module
from femld.validation.make_reference import CASES, Case, load_reference, mesh_size, network

REFERENCE_FILE = Path(__file__).parent / "data" / "opensees_reference.json"
REFERENCE_HEADER, REFERENCE = load_reference(REFERENCE_FILE)
REGENERATE = "regenerate it with `make opensees-reference`"

WHY_NOT = opensees_unavailable()  # None where openseespy loads
REQUIRED = bool(os.environ.get("CI") or os.environ.get("FEMLD_REQUIRE_VALIDATION")) or (
    os.environ.get("HYPOTHESIS_PROFILE") == "ci"
)
# required and not installed: run, so that require_opensees fails with the install hint
needs_opensees = pytest.mark.skipif(
    WHY_NOT is not None and (openseespy_installed() or not REQUIRED),
    reason=WHY_NOT or "",
)
SOURCES = ["committed", pytest.param("live", marks=needs_opensees)]

PATH = (0.02, 0.05, 0.1)  # femld's continuation to gamma = 10 %


@cache
def femld_result(net: str, h: float, frame: str, gamma: float, linear: bool, plate="clamp"):
    path = None if linear else [g for g in PATH if g <= gamma]
    return femld_shear(network(net, h, frame, plate), gamma, linear=linear, path=path)


@cache
def live_result(case: Case):
    return opensees_shear(
        network(case.network, case.h, plate=case.plate),
        case.gamma,
        transformation=case.transformation,
    )


@cache
def femld_mesh(case: Case) -> tuple[int, int]:
    return mesh_size(network(case.network, case.h, plate=case.plate), case.gamma)


def opensees_result(
    source: str, net: str, h: float, transformation: str, gamma: float, plate="clamp"
):
    """OpenSees's solution of one case (``.U``, ``.F``): solved now (``live``) or committed."""
    case = Case(net, h, transformation, gamma, plate)
    if source == "live":
        return live_result(case)
    assert case in REFERENCE, f"{REFERENCE_FILE.name} lacks the case {case}; {REGENERATE}"
    ref = REFERENCE[case]
    mesh = femld_mesh(case)
    assert (ref.n_nodes, ref.n_elements) == mesh, (
        f"{REFERENCE_FILE.name}: {case} was solved on {ref.n_nodes} nodes and {ref.n_elements} "
        f"elements, femld now meshes it with {mesh[0]} and {mesh[1]}; {REGENERATE}"
    )
    return ref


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
    assert not openseespy_installed()
    with pytest.raises(ImportError, match=r"femld\[validation\]"):
        require_opensees()


def test_unloadable_openseespy_names_the_system_library(monkeypatch):
    """openseespy's own RuntimeError hides the linker's message; the reason digs it out."""

    def failing_import():
        raise RuntimeError("Failed to import openseespy on Linux.")

    def failing_import_with_context():
        # what openseespy does: a bare except around the import of its compiled module
        try:
            raise ImportError("libblas.so.3: cannot open shared object file: No such file")
        except ImportError:
            raise RuntimeError("Failed to import openseespy on Linux.")  # noqa: B904

    monkeypatch.setattr(opensees_module, "openseespy_installed", lambda: True)
    monkeypatch.setattr(opensees_module, "_preload_bundled", lambda name: False)
    monkeypatch.setattr(opensees_module, "_import_opensees", failing_import_with_context)
    reason = opensees_unavailable()
    assert reason == (
        "openseespy cannot load (RuntimeError: Failed to import openseespy on Linux.: needs the "
        "system library libblas.so.3; apt-get install libblas3)"
    )
    with pytest.raises(ImportError, match=r"cannot run: openseespy cannot load") as err:
        require_opensees()
    assert err.value.reason == reason
    # without the linker's message in the chain, the reason still names the error
    monkeypatch.setattr(opensees_module, "_import_opensees", failing_import)
    assert opensees_unavailable() == (
        "openseespy cannot load (RuntimeError: Failed to import openseespy on Linux.)"
    )


def test_missing_library_is_taken_from_the_wheel(monkeypatch):
    """A library the wheel bundles is loaded from there and the import retried, once."""
    calls, loaded = [], []

    def preload(name):
        loaded.append(name)
        return True

    def import_once_blas_is_loaded():
        calls.append(1)
        if not loaded:
            raise RuntimeError("Failed") from OSError(
                "libblas.so.3: cannot open shared object file"
            )
        return "ops"

    monkeypatch.setattr(opensees_module, "openseespy_installed", lambda: True)
    monkeypatch.setattr(opensees_module, "_preload_bundled", preload)
    monkeypatch.setattr(opensees_module, "_import_opensees", import_once_blas_is_loaded)
    assert require_opensees() == "ops"
    assert loaded == ["libblas.so.3"] and len(calls) == 2


def test_committed_reference_covers_every_case():
    assert set(REFERENCE) == set(CASES), REGENERATE
    for key in ("openseespy", "date", "generator"):
        assert REFERENCE_HEADER.get(key), f"{REFERENCE_FILE.name} lacks {key!r}; {REGENERATE}"


@needs_opensees
@pytest.mark.parametrize("case", CASES, ids=str)
def test_live_opensees_reproduces_the_committed_reference(case):
    """OpenSees today gives the committed numbers (round-off apart: the Newton tolerance and
    the BLAS build), so a reference left behind by a change to the networks or the export
    fails here rather than passing the comparisons below against outdated numbers."""
    live, ref = live_result(case), opensees_result("committed", *case)
    assert live.U.shape == ref.U.shape, REGENERATE
    assert rel_diff(live.U, ref.U) < 1e-8, REGENERATE
    assert abs(live.F - ref.F) < 1e-8 * abs(ref.F), REGENERATE
    assert live.n_steps == ref.n_steps, REGENERATE


@pytest.mark.parametrize("source", SOURCES)
@pytest.mark.parametrize(
    "net, h, plate",
    [("braced", 0.125, "clamp"), ("braced", 0.125, "hinge"), ("mikado", 0.1, "clamp")],
)
def test_linear_response_matches_opensees(net, h, plate, source):
    gamma = 1e-3
    U, F = femld_result(net, h, "corotational", gamma, True, plate)
    ref = opensees_result(source, net, h, "Linear", gamma, plate)
    assert F > 0 and ref.F > 0  # both: the force the plate exerts, resisting the shear
    assert rel_diff(U, ref.U) < 1e-6
    assert abs(F - ref.F) < 1e-6 * abs(ref.F)


@pytest.mark.parametrize("source", SOURCES)
@pytest.mark.parametrize("net", ["braced", "mikado"])
def test_corotational_10_percent_matches_opensees(net, source):
    h = 1 / 32
    U, F = femld_result(net, h, "corotational", 0.1, False)
    ref = opensees_result(source, net, h, "Corotational", 0.1)
    # measured: braced 6.2e-4 (U) and 1.5e-4 (F); mikado 1.3e-4 and 4.8e-4
    assert rel_diff(U, ref.U) < 1e-3
    assert abs(F - ref.F) < 1e-3 * abs(ref.F)


@pytest.mark.parametrize("source", SOURCES)
def test_corotational_difference_is_the_second_order_arch_term(source):
    """The femld - OpenSees difference falls as h^2 (4x per halving), and it is OpenSees's
    discretisation error: femld's force hardly moves with the mesh while OpenSees's does."""
    d, Ff, Fo = [], [], []
    for h in (1 / 8, 1 / 16):
        U, F = femld_result("braced", h, "corotational", 0.1, False)
        ref = opensees_result(source, "braced", h, "Corotational", 0.1)
        d.append(rel_diff(U, ref.U))
        Ff.append(F)
        Fo.append(ref.F)
    assert 3.0 < d[0] / d[1] < 5.0  # measured 3.98
    assert abs(Ff[1] - Ff[0]) < 1e-4 * abs(Ff[1])  # measured 4e-5
    assert abs(Fo[1] - Fo[0]) > 1e-3 * abs(Fo[1])  # measured 1.7e-3


@pytest.mark.parametrize("source", SOURCES)
@pytest.mark.parametrize("net, h", [("braced", 1 / 16), ("mikado", 1 / 32)])
def test_fixed_frame_is_resolved_as_off_at_10_percent(net, h, source):
    """The fixed (von Karman) frame's error at 10 % strain is far above the corotational one,
    so the comparison tells the two frames apart (measured 0.9 % and 1.6 % in the force)."""
    U, F = femld_result(net, h, "fixed", 0.1, False)
    Uc, Fc = femld_result(net, h, "corotational", 0.1, False)
    ref = opensees_result(source, net, h, "Corotational", 0.1)
    assert abs(F - ref.F) > 5e-3 * abs(ref.F)
    assert abs(F - ref.F) > 5 * abs(Fc - ref.F)
    assert rel_diff(U, ref.U) > 3 * rel_diff(Uc, ref.U)
