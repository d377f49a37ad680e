"""Cost of the implicit step on sheared 2D networks of 1e2, 1e3 and 1e4 elements.

Networks: Mikado networks at a fixed filament density (the paper's, about 2.2 filaments of
length 2.5 L per L^2) in growing square boxes, co-rotational beams of size <= 0.3 L, EI = 100,
EA = 1e6, kT = 1, held at gamma = 1 % from their athermal equilibrium (``--frame fixed``:
the paper's fixed-frame von Karman beams instead).  Timed: the
``implicit`` step (theta = 1) with the tangent of every member at every step
(``tangent: per-member``) and with one shared factorisation refreshed every 10 steps
(``tangent: shared``), for ensembles B = 1 and B = 8.  Printed: microseconds per step,
element-steps per second (B x n_el / time per step) and the fitted exponent of time per step
against the element count.  ``--fig7a`` also times the paper-size Fig. 7a sweep (15 levels,
4 runs of t* = 8, thermal and athermal).

Paper network (:func:`femld.networks.paper.paper_network`, seed 3: 139 co-rotational
elements, 303 free DOFs, 244 slow) at gamma = 1e-3, B = 8, the paper dt (2.05e-6), every
member drawn from ``run.start: equilibrium``: the ``metropolis`` step (theta = 1 and 1/2;
target <= 2.5 x the implicit step) next to the per-member ``implicit`` step (theta = 1).  Each
is timed over ``advance`` calls of 10 steps (metropolis evaluates the current state once per
call, so one call per step would add about half a step), best of 6 interleaved repeats (the
machine is shared), and the ratio to the implicit step is printed.

Usage::

    python benchmarks/bench_network.py [--quick] [--fig7a] [--csv F] [--plot F]
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

import femld
from femld.integrators.base import State
from femld.networks import mikado, network_stats
from femld.networks.shear import athermal_response, sheared
from femld.scene import Material, SimpleShear, ThermalBath

DENSITY = 20 / 9.0  # filaments per L^2, as in the paper-size network (20 in 3 x 3)


def network(target_elements: int, seed: int = 3, frame: str = "corotational"):
    """A sheared network with about ``target_elements`` elements (box side from the count)."""
    side = 3.0 * np.sqrt(target_elements / 139.0)
    n = int(round(DENSITY * side**2))
    spec = mikado(
        n,
        length=2.5,
        box=(side, side),
        seed=seed,
        element_size=0.3,
        material=Material(EI=100.0, EA=1e6),
        bath=ThermalBath(kT=1.0, xi=1.0, noise="consistent"),
        element_options={"frame": frame},
        shear=SimpleShear(gamma=0.0),
    )
    return sheared(spec, 0.01)


def time_steps(model, q0, B, options, n_steps):
    integ = femld.registry.integrators.get("implicit")(model, 2e-6, theta=1.0, **options)
    st = State.initial(model, B, 1, q0)
    st = integ.advance(st, 2)  # warm-up (factorisations, caches)
    t0 = time.perf_counter()
    st = integ.advance(st, n_steps)
    dt = (time.perf_counter() - t0) / n_steps
    if not np.all(np.isfinite(st.q)):
        raise FloatingPointError("the benchmark run went non-finite")
    return dt


def paper_step_costs(B: int = 8, n_steps: int = 10, repeats: int = 6) -> list[dict]:
    """Per-step cost of implicit (per-member) and metropolis on the paper network."""
    from femld.networks.paper import paper_network
    from femld.start import equilibrium_start

    dt = 8.0 / (np.pi**4 * 100.0) / 400  # the paper's t* / 400 at EI = 100
    spec = sheared(paper_network(seed=3), 1e-3)
    model = femld.Model.from_spec(spec)
    q0 = equilibrium_start(model, B, np.random.default_rng(0))
    cases = [
        ("implicit per-member", "implicit", {"theta": 1.0, "tangent": "per-member"}),
        ("metropolis theta=1", "metropolis", {"theta": 1.0}),
        ("metropolis theta=0.5", "metropolis", {"theta": 0.5}),
    ]
    # the repeats interleave the three steps, so that a change of load on the shared machine
    # reaches all of them alike; each keeps its best repeat
    states, integs = [], []
    for _, kind, opts in cases:
        integ = femld.registry.integrators.get(kind)(model, dt, **opts)
        integs.append(integ)
        states.append(integ.advance(State.initial(model, B, 1, q0), 2))  # warm-up
    best = [np.inf] * len(cases)
    acc = [np.nan] * len(cases)
    for _ in range(repeats):
        for i, integ in enumerate(integs):
            st = states[i]
            a0 = None if st.accepted is None else st.accepted.copy()
            t0 = time.perf_counter()
            new = integ.advance(st, n_steps)
            best[i] = min(best[i], (time.perf_counter() - t0) / n_steps)
            if a0 is not None:
                acc[i] = float((new.accepted - a0).mean() / n_steps)
            if not np.all(np.isfinite(new.q)):
                raise FloatingPointError("the benchmark run went non-finite")
            states[i] = new
    rows = [
        dict(
            network="paper",
            elements=model.n_elements,
            dofs=model.n_red,
            tangent=label,
            B=B,
            us_per_step=t * 1e6,
            el_steps_per_s=B * model.n_elements / t,
            acceptance=a,
        )
        for (label, _, _), t, a in zip(cases, best, acc, strict=True)
    ]
    t_imp = rows[0]["us_per_step"]
    print(
        f"\npaper network ({model.n_elements} elements, {model.n_red} DOFs), B = {B}, "
        f"dt = {dt:.3g}:"
    )
    for r in rows:
        r["ratio_to_implicit"] = r["us_per_step"] / t_imp
        acc = "" if not np.isfinite(r["acceptance"]) else f", acceptance {r['acceptance']:.2f}"
        print(
            f"  {r['tangent']:>22}: {r['us_per_step'] / 1e3:7.1f} ms/step, "
            f"{r['ratio_to_implicit']:.2f} x implicit{acc}"
        )
    print("  (target: metropolis <= 2.5 x the per-member implicit step)")
    return rows


def plot(rows, paper, cases, path):
    """Time per step against the element count, the paper-network steps as single points."""
    try:
        import matplotlib
    except ImportError:
        return
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for label, B in cases:
        sel = [r for r in rows if r["tangent"] == label and int(r["B"]) == B]
        ax.loglog(
            [int(r["elements"]) for r in sel],
            [float(r["us_per_step"]) for r in sel],
            "o-",
            label=f"implicit, {label}, B = {B}",
        )
    for r, mk in zip(paper, "Dsv", strict=True):
        ax.loglog(
            [int(r["elements"])],
            [float(r["us_per_step"])],
            mk,
            mfc="none",
            ms=8,
            label=f"paper network, {r['tangent']}, B = {r['B']}",
        )
    ax.set_xlabel("elements")
    ax.set_ylabel("time per step [us]")
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def fig7a_sweep():
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
    from network_common import STRAINS

    from femld.networks.paper import paper_network, paper_scene
    from femld.networks.shear import strain_sweep

    net = paper_network()
    scene = paper_scene(net, tstar=8.0, steps=400, ensemble=4)
    t0 = time.perf_counter()
    table = strain_sweep(scene, STRAINS)
    wall = time.perf_counter() - t0
    st = network_stats(net)
    print(
        f"\nFig. 7a sweep: {st.n_elements} elements, {len(STRAINS)} levels x 4 runs x t* = 8 "
        f"(400 implicit steps each) + athermal: {wall:.1f} s (target <= 300 s); thermal "
        f"{table.meta['thermal_wall_s']:.1f} s, athermal {table.meta['athermal_wall_s']:.1f} s"
    )
    return wall


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1e2 and 1e3 elements only")
    ap.add_argument("--fig7a", action="store_true", help="also time the Fig. 7a sweep")
    ap.add_argument("--frame", choices=["corotational", "fixed"], default="corotational")
    ap.add_argument("--csv", default="benchmarks/bench_network.csv")
    ap.add_argument("--plot", default="benchmarks/bench_network.png")
    ap.add_argument("--paper-only", action="store_true", help="only the paper-network step costs")
    args = ap.parse_args(argv)
    if args.paper_only:
        with threadpool_limits(limits=1, user_api="blas"):
            paper_step_costs()
        return
    sizes = [100, 1000] if args.quick else [100, 1000, 10000]
    cases = [
        ("per-member", {"tangent": "per-member"}, 1),
        ("shared/10", {"tangent": "shared", "tangent_every": 10}, 1),
        ("shared/10", {"tangent": "shared", "tangent_every": 10}, 8),
    ]
    rows = []
    print(
        f"{'elements':>8} {'DOFs':>7} {'tangent':>11} {'B':>3} {'us/step':>10} {'el-steps/s':>11}"
    )
    with threadpool_limits(limits=1, user_api="blas"):
        for target in sizes:
            spec = network(target, frame=args.frame)
            t0 = time.perf_counter()
            model = femld.Model.from_spec(spec)
            build = time.perf_counter() - t0
            ((_, _, _, q0),) = athermal_response(spec.model_copy(update={"bath": None}), [0.01])
            n_el = model.n_elements
            for label, opts, B in cases:
                n_steps = max(3, int(2e5 / n_el))
                if label == "per-member" and n_el > 3000:
                    n_steps = 3
                dt = time_steps(model, q0, B, opts, n_steps)
                rate = B * n_el / dt
                rows.append(
                    dict(
                        network="mikado",
                        elements=n_el,
                        dofs=model.n_red,
                        tangent=label,
                        B=B,
                        us_per_step=dt * 1e6,
                        el_steps_per_s=rate,
                        build_s=build,
                    )
                )
                print(
                    f"{n_el:8d} {model.n_red:7d} {label:>11} {B:3d} {dt * 1e6:10.1f} {rate:11.3g}"
                )
    print("\nscaling of time per step with the element count (log-log fit):")
    for label, _, B in cases:
        sel = [r for r in rows if r["tangent"] == label and r["B"] == B]
        x = np.log([r["elements"] for r in sel])
        y = np.log([r["us_per_step"] for r in sel])
        slope = np.polyfit(x, y, 1)[0]
        print(f"  {label:>11}, B = {B}: exponent {slope:.2f}")
        for r in sel:
            r["exponent"] = slope
    with threadpool_limits(limits=1, user_api="blas"):
        paper = paper_step_costs()
    big = [r for r in rows if r["elements"] == max(r2["elements"] for r2 in rows)]
    best = max(big, key=lambda r: r["el_steps_per_s"])
    print(
        f"best at {best['elements']} elements: {best['el_steps_per_s']:.3g} element-steps/s "
        f"({best['tangent']}, B = {best['B']}; target >= 1e6 at 1e4 elements)"
    )
    Path(args.csv).parent.mkdir(parents=True, exist_ok=True)
    fields = list(rows[0]) + [k for k in paper[0] if k not in rows[0]] + ["ratio_to_implicit"]
    fields = list(dict.fromkeys(fields))
    with open(args.csv, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields, restval="")
        w.writeheader()
        w.writerows(rows + paper)
    plot(rows, paper, [(label, B) for label, _, B in cases], args.plot)
    if args.fig7a:
        fig7a_sweep()


if __name__ == "__main__":
    main()
