"""The linear-solver backends (femld.linalg): the choice, the scene's solver section and its
refusals, and the PatternSolver's factors against a direct solve; the PARDISO path where the
extra femld[mkl] is installed (skipped elsewhere)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

import femld
from femld.cli import main as femld_cli
from femld.linalg import (
    PARDISO_MIN,
    SMALL,
    PatternSolver,
    pardiso_available,
    qdldl_available,
    resolve_backend,
)
from femld.model import ModelError
from femld.scene import IntegratorSpec, SolverSpec


def system(n=300, seed=0):
    """A row-scaled SPD matrix of a model's kind, C + W K with W = dt or 1 by rows."""
    rng = np.random.default_rng(seed)
    K = sp.random(n, n, density=0.02, random_state=seed)
    K = K @ K.T + sp.eye(n) * 5.0
    w = np.where(rng.random(n) < 0.7, 1e-3, 1.0)
    C = sp.diags(np.where(w < 1, 1.0, 0.0))
    return sp.csr_matrix(C + sp.diags(w) @ K), rng.standard_normal(n), w


def thermal_cell():
    """The README's thermal periodic Mikado cell (694 DOFs: the implicit step's sparse path)."""
    from femld.networks import mikado
    from femld.networks.paper import paper_material
    from femld.scene import ThermalBath

    spec = mikado(
        20, length=2.5, box=(3.0, 3.0), seed=3, element_size=0.3,
        material=paper_material("ATP-120nm"), element_options={"frame": "corotational"},
        periodic=True, bath=ThermalBath(kT=1.0, xi=1.0, noise="consistent"),
    )  # fmt: skip
    return femld.Model.from_spec(spec)


def test_the_choice_of_backend():
    assert resolve_backend("sparse-lu", 10**6) == "sparse-lu"
    mid = "qdldl" if qdldl_available() else "sparse-lu"
    assert resolve_backend("auto", SMALL - 1) == "sparse-lu"
    assert resolve_backend("auto", PARDISO_MIN - 1) == mid
    want = "pardiso" if pardiso_available() else mid
    assert resolve_backend("auto", PARDISO_MIN) == want
    with pytest.raises(ValueError, match="use one of auto, sparse-lu, qdldl, pardiso"):
        resolve_backend("umfpack", 10)
    if not pardiso_available():
        with pytest.raises(ValueError, match=r"pip install femld\[mkl\]"):
            resolve_backend("pardiso", 10)


@pytest.mark.parametrize("backend", ["sparse-lu", "qdldl", "pardiso"])
def test_pattern_solver_factors_solve_to_rounding(backend):
    if backend == "pardiso" and not pardiso_available():
        pytest.skip("the extra femld[mkl] is not installed")
    if backend == "qdldl" and not qdldl_available():
        pytest.skip("qdldl is not installed")
    ps = PatternSolver(backend)
    for k in range(3):  # one pattern, three matrices: analysed once (PARDISO, qdldl)
        A, b, w = system(seed=0)
        A = A + sp.diags(w * 0.1 * k)  # C + W (K + 0.1 k I): the same row scaling
        fac = ps.factor(A, row_scale=w)
        x = fac.solve(b)
        ref = np.linalg.solve(A.toarray(), b)
        assert np.abs(x - ref).max() < 1e-10 * np.abs(ref).max()
        X = fac.solve(np.stack([b, 2 * b], axis=1))  # several right-hand sides
        assert np.abs(X[:, 1] - 2 * ref).max() < 1e-10 * np.abs(ref).max()
    assert ps.backend == backend and ps.counts["fallback"] == 0
    if backend != "sparse-lu":
        assert ps.counts == {"analysed": 1, "numeric": 2, "fallback": 0}


@pytest.mark.skipif(not qdldl_available(), reason="qdldl is not installed")
def test_qdldl_hands_what_it_cannot_factor_to_superlu():
    """qdldl factors the symmetric form only and does not pivot: a row-scaled matrix given
    without its scaling (asymmetric), and a symmetric indefinite one whose leading pivot is
    zero, are solved by SuperLU instead (counted), to rounding."""
    A, b, w = system(seed=1)
    ps = PatternSolver("qdldl")
    x = ps.factor(A).solve(b)  # no row_scale: A itself is not symmetric
    assert ps.counts["fallback"] == 1
    assert np.abs(A @ x - b).max() < 1e-10 * np.abs(b).max()
    n = 300
    J = sp.csr_matrix(np.kron(np.eye(n // 2), np.array([[0.0, 1.0], [1.0, 0.0]])))
    x = ps.factor(J).solve(b)
    assert ps.counts["fallback"] == 2
    assert np.abs(J @ x - b).max() < 1e-10 * np.abs(b).max()


def test_the_scene_section_is_checked_before_any_work(tmp_path, capsys):
    from scenes import filament_scene

    d = filament_scene(n=4, dt=2e-9, t_end=2e-8)
    d["solver"] = {"backend": "umfpack"}
    p = tmp_path / "s.yaml"
    import yaml

    p.write_text(yaml.safe_dump(d))
    assert femld_cli(["validate", str(p)]) == 2
    assert "solver.backend" in capsys.readouterr().err
    # a setting without effect: euler-maruyama does not factorise through the backends
    d["solver"] = {"backend": "sparse-lu"}
    p.write_text(yaml.safe_dump(d))
    assert femld_cli(["run", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "does not factorise through the solver backends" in err and "Traceback" not in err
    if not pardiso_available():
        d["integrator"] = {"type": "implicit", "dt": 1e-6}
        d["solver"] = {"backend": "pardiso"}
        p.write_text(yaml.safe_dump(d))
        assert femld_cli(["run", str(p), "--out", str(tmp_path / "o")]) == 2
        assert "pip install femld[mkl]" in capsys.readouterr().err


def test_the_implicit_sparse_path_runs_through_the_pattern_solver():
    """A 694-DOF thermal Mikado cell (sparse path): the step's factorisations go through the
    integrator's PatternSolver, and sparse-lu named explicitly is the same run as the default
    (bitwise where auto is SuperLU, to rounding where it is qdldl)."""
    from femld.api import build_integrator
    from femld.integrators.base import State

    model = thermal_cell()
    assert model.n_red > 400, model.n_red  # beyond the dense path
    out = []
    for backend in ("auto", "sparse-lu"):
        integ = build_integrator(
            model, IntegratorSpec(type="implicit", dt=1e-6, theta=1.0), SolverSpec(backend=backend)
        )
        assert integ.sparse_factorisations()
        st = integ.advance(State.initial(model, 2, 5), 3)
        out.append(st.q)
        assert (
            integ.pattern_solver().counts["numeric"] + integ.pattern_solver().counts["analysed"]
            >= 6
        )
    if resolve_backend("auto", model.n_red) == "sparse-lu":
        assert np.array_equal(out[0], out[1])
    else:  # qdldl: the same steps to the factorisations' rounding
        assert np.abs(out[0] - out[1]).max() < 1e-10 * np.abs(out[1]).max()
    with pytest.raises(ModelError, match="metropolis"):
        build_integrator(
            model, IntegratorSpec(type="metropolis", dt=1e-6), SolverSpec(backend="sparse-lu")
        )


def test_the_fixed_layout_gives_the_matrices_of_the_sparse_sum():
    """TangentAssembler.shifted_sparse scatters C + diag(w) K_t (and the Newton step's
    C + diag(w) (K_t + s I)) into one CSC layout: entry by entry the values of the sparse
    expression (bitwise), at thermal states, with the layout kept from call to call (a fixed
    pattern: one symbolic analysis per run)."""
    from femld.assembly import TangentAssembler

    model = thermal_cell()
    ta = TangentAssembler(model)
    rng = np.random.default_rng(4)
    w = np.where(np.asarray(model.C.diagonal()) > 0, 1e-5, 1.0) * (1 + rng.random(model.n_red))
    layouts = set()
    for _ in range(2):
        q = 1e-3 * rng.standard_normal((3, model.n_red))
        for K, A in zip(ta.sparse(q), ta.shifted_sparse(q, model.C, w), strict=True):
            ref = (model.C + sp.diags(w) @ K).toarray()
            assert np.array_equal(A.toarray(), ref)
            layouts.add((A.indptr.tobytes(), A.indices.tobytes()))
        # the Newton step's regularised matrices, C + W (K_t + s I), members with and without
        shift = np.array([0.0, 3.7, 1e-3])
        for K, A, s in zip(
            ta.sparse(q), ta.shifted_sparse(q, model.C, w, shift), shift, strict=True
        ):
            Ks = K + s * sp.eye(K.shape[0], format="csc") if s > 0 else K
            assert np.array_equal(A.toarray(), (model.C + sp.diags(w) @ Ks).toarray())
            layouts.add((A.indptr.tobytes(), A.indices.tobytes()))
    assert len(layouts) == 1
