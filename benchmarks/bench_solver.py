"""The linear-solver backends on the implicit step's matrices: SuperLU, qdldl and PARDISO.

For the 3D welded networks of ``bench_periodic.py`` (cubes of side 1.5 and 2 L) the script
times, on one thread:

* the step's matrix ``C + diag(w) K_t`` scattered into its fixed layout
  (``TangentAssembler.shifted_sparse``) against the sparse sum it replaces;
* one factorisation through ``femld.linalg.PatternSolver`` (with its backward-error check) per
  backend, the first (with PARDISO's or qdldl's analysis) apart from the later ones;
* whole implicit member-steps (theta = 1, 2 members, 8 steps) per backend, and how far apart
  the backends' states are at the end (largest difference to SuperLU's, relative).

PARDISO needs the extra ``femld[mkl]``; without it only SuperLU's rows are printed.

Usage::

    python benchmarks/bench_solver.py [--sizes 1.5,2.0] [--csv benchmarks/bench_solver.csv]
"""

from __future__ import annotations

import argparse
import csv
import time

import numpy as np
import scipy.sparse as sp
from bench_periodic import network_3d
from threadpoolctl import threadpool_limits

from femld.api import build_integrator
from femld.assembly import TangentAssembler
from femld.integrators.base import State
from femld.linalg import PatternSolver, pardiso_available, qdldl_available
from femld.model import Model
from femld.scene import IntegratorSpec, SolverSpec


def best(fn, n=3) -> float:
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return min(out)


def one_size(box: float, backends: list[str]) -> list[dict]:
    model = Model.from_spec(network_3d(box))
    ta = TangentAssembler(model)
    rng = np.random.default_rng(0)
    q = 1e-4 * rng.standard_normal((1, model.n_red))
    w = np.where(np.asarray(model.C.diagonal()) > 0, 1e-5, 1.0)
    t_sum = best(lambda: [model.C + sp.diags(w) @ K for K in ta.sparse(q)])
    t_fix = best(lambda: ta.shifted_sparse(q, model.C, w))
    (A,) = ta.shifted_sparse(q, model.C, w)
    rows, ends = [], {}
    for backend in backends:
        ps = PatternSolver(backend)
        t0 = time.perf_counter()
        ps.factor(A, row_scale=w)
        first = time.perf_counter() - t0
        later = best(lambda ps=ps: ps.factor(A * 1.0, row_scale=w))
        integ = build_integrator(
            model, IntegratorSpec(type="implicit", dt=1e-5, theta=1.0), SolverSpec(backend=backend)
        )
        st = State.initial(model, 2, 3)
        t0 = time.perf_counter()
        st = integ.advance(st, 8)
        step = (time.perf_counter() - t0) / 16
        ends[backend] = st.q
        rows.append(
            {
                "box": box,
                "n_dofs": model.n_red,
                "nnz": A.nnz,
                "backend": backend,
                "sum_ms": 1e3 * t_sum,
                "fixed_layout_ms": 1e3 * t_fix,
                "first_factor_ms": 1e3 * first,
                "factor_ms": 1e3 * later,
                "member_step_ms": 1e3 * step,
            }
        )
    if len(ends) > 1:
        a = ends["sparse-lu"]
        diff = max(float(np.abs(a - b).max() / np.abs(a).max()) for b in ends.values())
        for r in rows:
            r["backends_apart"] = diff
    return rows


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1.5,2.0", help="cube sides [L] of the networks")
    ap.add_argument("--csv", default=None, help="write the rows to this CSV file")
    args = ap.parse_args(argv)
    backends = ["sparse-lu"] + (["qdldl"] if qdldl_available() else [])
    backends += ["pardiso"] if pardiso_available() else []
    if not pardiso_available():
        print("PARDISO is not installed (pip install femld[mkl]): no PARDISO rows")
    rows = []
    with threadpool_limits(limits=1):
        for box in map(float, args.sizes.split(",")):
            rows += one_size(box, backends)
    head = (
        f"{'box':>5} {'DOFs':>7} {'backend':>10} {'sum ms':>7} {'fixed ms':>8} "
        f"{'1st fac':>8} {'factor':>7} {'step ms':>8} {'apart':>9}"
    )
    print(head)
    for r in rows:
        print(
            f"{r['box']:5.2g} {r['n_dofs']:7d} {r['backend']:>10} {r['sum_ms']:7.1f} "
            f"{r['fixed_layout_ms']:8.1f} {r['first_factor_ms']:8.1f} {r['factor_ms']:7.1f} "
            f"{r['member_step_ms']:8.1f} {r.get('backends_apart', float('nan')):9.2g}"
        )
    if args.csv:
        with open(args.csv, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=sorted({k for r in rows for k in r}))
            w.writeheader()
            w.writerows(rows)
        print(f"rows written to {args.csv}")


if __name__ == "__main__":
    main()
