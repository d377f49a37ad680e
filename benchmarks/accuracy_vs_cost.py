"""What accuracy costs in time: error vs wall time for each integrator, mesh and ensemble.

Part A, the Fig. 3 quantity <w(L/2)^2> (hinged, EI/(kT L) = 100, linear path).  For every
point the bias is computed exactly (the stationary covariance of the actual one-step chain,
discrete Lyapunov equation, minus the continuum value kT L^3 / 48 EI) and the statistical error
is measured (standard error over the ensemble members of a run started in equilibrium).  The
95 % error is |bias| + 1.96 SE.  The time for +/-1 % (95 %) is the measured wall time per step
times the number of steps needed, from the exact asymptotic variance of the chain's time
average, ``sigma^2 = sum_k Cov(w^2_0, w^2_k)`` (Gaussian chain: ``2 sum_k (a^T M^k Sigma a)^2``,
summed in closed form over the eigenvalues of M): ``N B = (1.96 / (1 % - |bias|))^2 sigma^2 /
<w^2>^2``.  The best setting is then run for real to confirm it.

Part B, the Fig. 4 quantity <F> at eps / eps_c0 = 3 (extensible, EA L/kT = 1e6, fast axial):
bias against the exact discrete mode-sum theory of the same mesh, measured (with its SE).

Usage::

    python benchmarks/accuracy_vs_cost.py [--quick] [--csv out.csv] [--plot out.png]
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))

import femld  # noqa: E402
from femld.api import build_integrator  # noqa: E402
from femld.integrators.base import State  # noqa: E402
from femld.simulation import Simulation  # noqa: E402
from femld.theory.buckling import discrete_axial_force, hinged_beam_matrices  # noqa: E402
from femld.theory.linear import chain_stationary_covariance, midpoint_w2_exact  # noqa: E402
from femld.timestep import time_scales  # noqa: E402

EI, KT, XI, L = 100.0, 1.0, 1.0, 1.0
TAU1 = XI * L**4 / (np.pi**4 * EI)
W2 = KT * L**3 / (48 * EI)
TARGET = 0.01


def filament(n, noise, integrator, dt, theta=0.5, B=64, t_end=1.0, EA=None):
    mat = {"EI": EI} if EA is None else {"EI": EI, "EA": EA}
    d = {
        "model": {
            "bath": {"kT": KT, "xi": XI, "noise": noise},
            "filaments": [
                {"id": "f", "points": [[0, 0], [L, 0]], "n_elements": n, "material": mat}
            ],
            "supports": [
                {"type": "hinge", "filament": "f", "at": "start"},
                {"type": "hinge", "filament": "f", "at": "end"},
            ],
        },
        "integrator": {"type": integrator, "dt": dt},
        "run": {"t_end": t_end, "ensemble": B, "sample_every": 1, "seed": 1},
        "observe": ["midpoint_w2"],
    }
    if integrator == "implicit":
        d["integrator"]["theta"] = theta
    return d


def asymptotic_variance(model, integ) -> float:
    """``sum_{k=-inf}^{inf} Cov(w^2_0, w^2_k)`` per step for the linear chain (Gaussian)."""
    from femld.observables import midpoint_selectors

    M, _, _ = integ.step_matrices()
    Sigma = chain_stationary_covariance(integ)
    a = model.P.T @ midpoint_selectors(model)[0]
    lam, V = np.linalg.eig(M)
    alpha = a @ V
    beta = np.linalg.solve(V, Sigma @ a)
    g = alpha * beta  # c_k = sum_i g_i lam_i^k
    LL = np.outer(lam, lam)
    s_pos = np.sum(np.outer(g, g) * LL / (1.0 - LL))  # sum_{k >= 1} c_k^2
    c0 = a @ Sigma @ a
    return float(np.real(2 * c0**2 + 4 * s_pos))


def linear_point(label, n, noise, integrator, dt, theta, B, t_sim, seed=1, stationary="plain"):
    """One measured point of part A (run started from the chain's stationary distribution)."""
    d = filament(n, noise, integrator, dt, theta, B, t_sim)
    if integrator == "implicit":
        d["integrator"]["stationary"] = stationary
    sc = femld.Scene.model_validate(d)
    model = sc.compile()
    integ = build_integrator(model, sc.integrator)
    Sigma = chain_stationary_covariance(integ)
    exact_chain = midpoint_w2_exact(model, Sigma)
    rng = np.random.default_rng(seed)
    lam, V = np.linalg.eigh(Sigma)
    q0 = (V @ (np.sqrt(np.clip(lam, 0, None))[:, None] * rng.standard_normal((len(lam), B)))).T
    n_steps = max(1, int(round(t_sim / dt)))
    every = max(1, n_steps // 2000)  # at most ~2000 samples per member
    run = femld.RunSpec(t_end=n_steps * dt, sample_every=every, ensemble=B, seed=seed)
    sim = Simulation(model, integ, run, ["midpoint_w2"])
    t0 = time.perf_counter()
    res = sim.run(State.initial(model, B, seed, q0))
    wall = time.perf_counter() - t0
    o = res.summary["observables"]["midpoint_w2"]
    bias = exact_chain / W2 - 1.0
    rel_sem = o["sem"] / W2
    err95 = abs(bias) + 1.96 * rel_sem
    var_asym = asymptotic_variance(model, integ) / exact_chain**2
    if abs(bias) < TARGET:
        member_steps = (1.96 / (TARGET - abs(bias))) ** 2 * var_asym
        t_target = wall / (n_steps * B) * member_steps
    else:
        t_target = np.inf
    return {
        "part": "A",
        "label": label,
        "integrator": integrator,
        "theta": theta,
        "noise": noise,
        "n": n,
        "dt_over_tau1": dt / TAU1,
        "ensemble": B,
        "steps": n_steps,
        "wall_s": wall,
        "value_rel": o["mean"] / W2,
        "bias_rel_exact": bias,
        "sem_rel": rel_sem,
        "err95_rel": err95,
        "z_vs_chain": (o["mean"] - exact_chain) / o["sem"],
        "t_for_1pct_s": t_target,
        # SE predicted for a run of this length that is much longer than the correlation time
        # (a run shorter than tau_1 has SE ~ sqrt(2 / B) instead)
        "sem_rel_predicted": float(np.sqrt(var_asym / (n_steps * B))),
    }


def part_a(quick: bool) -> list[dict]:
    rows = []
    meshes = (4, 10) if quick else (4, 10, 20, 40)
    ens = (64,) if quick else (64, 1024)
    implicit_cases = [
        (1.0, "plain", (0.01, 0.1)),
        (1.0, "exact", (0.1, 1.0)),
        (0.5, "plain", (0.1, 0.3, 1.0)),
    ]
    for n in meshes:
        sc = femld.Scene.model_validate(filament(n, "element", "euler-maruyama", 1e-30))
        ts = time_scales(sc.compile())
        for B in ens:
            start = len(rows)
            # the paper's scheme: element noise, half the explicit limit, a short run from
            # equilibrium; the cost of +/-1 % follows from the measured cost per step
            dt = 0.5 * ts.explicit_limit
            t_em = min(2 * TAU1, 2e5 * dt) if not quick else min(0.5 * TAU1, 2e4 * dt)
            if B <= 64 or n <= 10:  # B = 1024 explicit runs at n >= 20 take many minutes
                for noise in ("element", "consistent"):
                    label = f"EM {noise}"
                    rows.append(linear_point(label, n, noise, "euler-maruyama", dt, 0.5, B, t_em))
            for theta, stat, dts in implicit_cases:
                for f in dts:
                    t_sim = (20 if quick else 100) * max(f, 0.1) * TAU1
                    label = f"implicit theta={theta:g}" + (" exact" if stat == "exact" else "")
                    rows.append(
                        linear_point(
                            label,
                            n,
                            "consistent",
                            "implicit",
                            f * TAU1,
                            theta,
                            B,
                            t_sim,
                            stationary=stat,
                        )
                    )
            for r in rows[start:]:
                print_row(r)
    return rows


def part_b(quick: bool) -> list[dict]:
    from fig4_buckling import EA, EPS_C, F_C, buckling_scene, explicit_dt

    rows = []
    ratio = 3.0
    meshes = (4,) if quick else (4, 6)
    T = (6 if quick else 20) * TAU1
    for n in meshes:
        Kb, G = hinged_beam_matrices(n, L, EI)
        th = discrete_axial_force(ratio * EPS_C, Kb, G, EA, L, KT, dim=2) / F_C
        cases = [("EM", "euler-maruyama", 0.5, None)]
        cases += [
            (f"implicit theta={t:g}", "implicit", t, f)
            for t in (1.0, 0.5)
            for f in ((0.003,) if quick else (0.001, 0.003, 0.03))
        ]
        for label, kind, theta, f in cases:
            d = buckling_scene(ratio, 2, n, "consistent", 1.0, T, 4 * TAU1, 32, seed=n)
            d["integrator"] = {"type": kind, "dt": 1.0}
            if kind == "implicit":
                d["integrator"].update(theta=theta, dt=f * TAU1)
            else:
                d["integrator"]["dt"] = explicit_dt(d, 0.3)
            dt = d["integrator"]["dt"]
            d["run"]["sample_every"] = max(1, int(0.01 * TAU1 / dt))
            t0 = time.perf_counter()
            res = femld.run_scene(femld.Scene.model_validate(d))
            wall = time.perf_counter() - t0
            o = res.summary["observables"]["axial_force"]
            F, s = o["mean"] / F_C, o["sem"] / F_C
            row = {
                "part": "B",
                "label": label,
                "integrator": kind,
                "theta": theta,
                "noise": "consistent",
                "n": n,
                "dt_over_tau1": dt / TAU1,
                "ensemble": 32,
                "steps": res.summary["steps"],
                "wall_s": wall,
                "value_rel": F / th,
                "bias_rel_exact": F / th - 1.0,
                "sem_rel": s / abs(th),
                "err95_rel": abs(F / th - 1.0) + 1.96 * s / abs(th),
                "z_vs_chain": (F - th) / s,
                "t_for_1pct_s": np.nan,
                "sem_rel_predicted": np.nan,
            }
            rows.append(row)
            print_row(row)
    return rows


def print_row(r):
    print(
        f"{r['part']} {r['label']:20s} n={r['n']:3d} B={r['ensemble']:5d} "
        f"dt={r['dt_over_tau1']:9.3g} tau1 steps={r['steps']:8d} wall={r['wall_s']:8.2f}s "
        f"value={r['value_rel']:.4f} bias={r['bias_rel_exact']:+.4f} sem={r['sem_rel']:.4f} "
        f"(pred {r['sem_rel_predicted']:.4f}) err95={r['err95_rel']:.4f} "
        f"t(1%)={r['t_for_1pct_s']:.3g}s",
        flush=True,
    )


def confirm_best(rows) -> dict:
    """Run the fastest +/-1 % setting of part A for real and report its wall time."""
    cand = [r for r in rows if r["part"] == "A" and np.isfinite(r["t_for_1pct_s"])]
    best = min(cand, key=lambda r: r["t_for_1pct_s"])
    dt = best["dt_over_tau1"] * TAU1
    # run length that the prediction says reaches 1 %, with 20 % margin
    t_sim = best["steps"] * dt * 1.2 * best["t_for_1pct_s"] / best["wall_s"]
    r = linear_point(
        best["label"],
        best["n"],
        best["noise"],
        best["integrator"],
        dt,
        best["theta"],
        best["ensemble"],
        t_sim,
        seed=7,
        stationary="exact" if best["label"].endswith("exact") else "plain",
    )
    r["label"] += " (confirm)"
    print_row(r)
    return r


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--csv", default=None)
    ap.add_argument("--plot", default=None)
    args = ap.parse_args(argv)
    rows = part_a(args.quick)
    best = confirm_best(rows)
    rows.append(best)
    rows += part_b(args.quick)
    print("\nTime for +/-1 % (95 %) on <w(L/2)^2> (extrapolated from the measured runs):")
    for label in sorted({r["label"] for r in rows if r["part"] == "A"} - {best["label"]}):
        sel = [r for r in rows if r["part"] == "A" and r["label"] == label]
        b = min(sel, key=lambda r: r["t_for_1pct_s"])
        how = (
            "not reachable (bias >= 1 %)"
            if not np.isfinite(b["t_for_1pct_s"])
            else (
                f"{b['t_for_1pct_s']:.3g} s (n={b['n']}, B={b['ensemble']}, "
                f"dt={b['dt_over_tau1']:.3g} tau1)"
            )
        )
        print(f"  {label:28s} {how}")
    print(
        f"  confirmed: {best['label']}: err95 = {100 * best['err95_rel']:.2f} % in "
        f"{best['wall_s']:.3f} s"
    )
    if args.csv:
        with open(args.csv, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    if args.plot:
        plot(rows, args.plot)
    return rows


def plot(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6))
    for ax, part, title in (
        (axes[0], "A", r"Fig. 3: $\langle w(L/2)^2\rangle$"),
        (
            axes[1],
            "B",
            r"Fig. 4, $\varepsilon/\varepsilon_{c0}=3$: "
            r"$\langle F\rangle$",
        ),
    ):
        sel = [r for r in rows if r["part"] == part]
        labels = sorted({r["label"] for r in sel})
        for i, lab in enumerate(labels):
            pts = [r for r in sel if r["label"] == lab]
            ax.loglog(
                [r["wall_s"] for r in pts],
                [100 * r["err95_rel"] for r in pts],
                "o^sDv*"[i % 6],
                label=lab,
                alpha=0.8,
            )
        pts = sorted(sel, key=lambda r: r["wall_s"])
        front, best = [], np.inf
        for r in pts:
            if r["err95_rel"] < best:
                best = r["err95_rel"]
                front.append(r)
        ax.step(
            [r["wall_s"] for r in front],
            [100 * r["err95_rel"] for r in front],
            "k-",
            where="post",
            lw=0.8,
            label="Pareto front",
        )
        ax.axhline(100 * TARGET, color="r", ls=":", lw=0.8)
        ax.set_xlabel("wall time [s] (2-core machine)")
        ax.set_ylabel("95 % error [%]  (|bias| + 1.96 SE)")
        ax.set_title(title)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
