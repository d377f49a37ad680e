r"""What accuracy costs in time: error vs wall time for each integrator, mesh and ensemble.

Every point is one measured run: its wall time (the whole ``femld.run_scene`` call or
simulation, set-up included, BLAS on one thread), its estimate and the standard error (SE) of
that estimate over the ensemble members' time averages.  The *95 % error* of a run is
``|bias| + 1.96 SE`` relative to the true value.  The *time to +/-1 % (95 %)* is the wall time a
run of the same setting needs for ``|bias| + 1.96 SE <= 1 %``, extrapolated from the measured
run with ``SE ∝ 1/sqrt(wall)``, burn-in included: ``t = wall (1.96 SE / (1 % - |bias|))^2``;
it is *not reachable* where ``|bias| >= 1 %``.  The fastest settings are then run for real at
1.2 times the predicted size (``(confirm)`` rows; at exactly the predicted size 1.96 SE lands
on 1 % and misses it half the time by chance): in part B with more members of the same
length, in part C with a longer run of the same members (there the cost per member-step grows
with the ensemble, the dense per-member matrices leaving the cache).  A confirm run meets
+/-1 % when its 1.96 SE fits in what its bias leaves and its deviation from the true value
(part B) or the reference (part C) is within 1 %.

Part A, the Fig. 3 quantity <w(L/2)^2> (hinged, EI/(kT L) = 100, linear path).  For every
point the bias is computed exactly (the stationary covariance of the actual one-step chain,
discrete Lyapunov equation, minus the continuum value kT L^3 / 48 EI) and the statistical error
is measured (standard error over the ensemble members of a run started in equilibrium).  The
time for +/-1 % (95 %) is the measured wall time per step times the number of steps needed,
from the exact asymptotic variance of the chain's time average, ``sigma^2 = sum_k Cov(w^2_0,
w^2_k)`` (Gaussian chain: ``2 sum_k (a^T M^k Sigma a)^2``, summed in closed form over the
eigenvalues of M): ``N B = (1.96 / (1 % - |bias|))^2 sigma^2 / <w^2>^2``.  The best setting is
then run for real to confirm it.

Part B, the Fig. 4 quantity <F> at eps / eps_c0 = 3 (2D, extensible, EA L/kT = 1e6, fast
axial, n = 4 and 6 elements): the bias is measured against the exact discrete mode-sum theory
of the same mesh (:func:`femld.theory.buckling.discrete_axial_force`), for ``euler-maruyama``
(0.3 of its explicit limit), ``implicit`` theta = 1 and 1/2 and ``metropolis`` theta = 1 and
1/2 at several dt.  Every run starts from ``run.start: equilibrium`` (the Laplace draw at the
buckled athermal equilibrium) and discards a burn-in of 8 tau_1: the draw starts <F> about
40 % low and the excess decays over a few tau_1.

Part C, the paper network (:func:`femld.networks.paper.paper_network`, seed 3: 139
co-rotational elements, EI = 100, EA = 1e6, 303 free DOFs, 244 slow) at gamma = 1e-3, two
observables: <energy> and <tau> (``shear_stress``, plainly and with ``estimator:
zero-variance``, key ``shear_stress:zv``).  The reference is a long ``metropolis`` run (theta
= 1) at dt = paper dt / 20 (acceptance about 0.8); the reference of <tau> is its zero-variance
estimate (plain and zero-variance estimates have the same mean under exact sampling).  The
bias of a run is its relative difference from the reference, with SE ``sqrt(SE_run^2 +
SE_ref^2)``.  Points: ``implicit`` theta = 1 and 1/2 at the paper dt (t* / 400 = 2.05e-6) and
``metropolis`` theta = 1 and 1/2 at paper dt / 4, the paper dt and 4 paper dt.
``euler-maruyama`` is timed per step at half its explicit limit and its time to +/-1 % is
projected (it is far beyond any run here).

Part D, stiff filaments and the 1.2 um paper network (the stiff-sampling issue): the
``metropolis`` proposal ``linear`` (the linearised implicit step) against ``auto`` (projected
onto the stretching shells where they are thin, :mod:`femld.stiff`).  (i) The stiff filament:
2D, 10 elements, EI/(kT L) = 100, eps = 1e-3, EA L/kT = 1e7, 1e8 and 1e9, dt = 0.1 tau_1, 32
members, 40 tau_1 with a burn-in of 8 tau_1; the estimate is ``axial_force:zv`` (with the
shells' dilation control) against the exact discrete theory.  (ii) The paper network of the
1.2 um material (EI/(kT L) = 10, EA L/kT = 1e7, 139 co-rotational elements) at gamma = 1e-3
and the paper dt (t*/400 = 2.05e-5): <energy> against the harmonic value U_0 + n_slow kT / 2,
whose difference is the anharmonic correction, and the time to +/-1 % on <energy>.  (iii) The
cost of one proposal of each kind on that network (ms per member-step, B = 4).

How a measured bias enters the time to +/-1 % (parts B and C): a bias larger than twice its
own SE is *resolved* and used as it is; a smaller one cannot be told from noise and is taken
as 0.  For ``metropolis``, whose bias is zero by construction, that is the expected case (its
measured bias is a check of the claim); for a biased integrator the time is then a lower bound
(the true bias may be anything up to about 2 SE).  Rows of parts B and C also give the *drift*,
the mean over the second half of the sampled window minus that over the first half (SE over
the members): a start transient that the burn-in left shows up there, not in the acceptance.

Usage::

    python benchmarks/accuracy_vs_cost.py [--quick] [--parts ABCD] [--csv out.csv]
        [--plot out.png] [--md out.md]
    python benchmarks/accuracy_vs_cost.py --from-csv out.csv [--plot out.png] [--md out.md]
"""

from __future__ import annotations

import argparse
import csv
import datetime
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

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
#: the paper's network time step: t* = 8 in 400 steps at EI = 100 (2.05e-6)
PAPER_DT = 8.0 / (np.pi**4 * EI) / 400
GAMMA = 1e-3
#: confirm runs are this much larger than the predicted size (part A's margin)
CONFIRM_MARGIN = 1.2
#: CSV columns (part A rows leave the part B/C ones empty)
FIELDS = [
    "part",
    "label",
    "integrator",
    "theta",
    "noise",
    "n",
    "dt_over_tau1",
    "dt",
    "ensemble",
    "steps",
    "wall_s",
    "observable",
    "value",
    "reference",
    "value_rel",
    "bias_rel_exact",
    "bias_se_rel",
    "sem_rel",
    "err95_rel",
    "z_vs_chain",
    "acceptance",
    "drift_rel",
    "drift_se_rel",
    "t_for_1pct_s",
    "t_for_1pct_note",
    "sem_rel_predicted",
    "predicted_s",
    "capped",
]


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


def time_to_target(wall, sem_rel, bias_rel, bias_se_rel):
    """Wall time for ``|bias| + 1.96 SE <= 1 %`` from one run (``SE ∝ 1/sqrt(wall)``).

    Returns ``(t, note)``.  The bias counts only where it is resolved (``|bias| > 2 SE`` of the
    bias); an unresolved bias is taken as 0 (module docstring).
    """
    resolved = abs(bias_rel) > 2.0 * bias_se_rel
    b = abs(bias_rel) if resolved else 0.0
    if b >= TARGET:
        return np.inf, "not reachable (bias >= 1 %)"
    t = wall * (1.96 * sem_rel / (TARGET - b)) ** 2
    return t, "bias resolved" if resolved else "bias within 2 SE of 0"


def half_drift(res, key: str, burn_in: float) -> tuple[float, float]:
    """Mean of the second half of the sampled window minus that of the first half, and its SE
    over the members: a start transient that the burn-in did not remove shows up here."""
    t = np.asarray(res.times)
    x = np.asarray(res.samples[key])[t >= burn_in]
    h = len(x) // 2
    if h < 1 or x.shape[1] < 2:
        return np.nan, np.nan
    d = x[len(x) - h :].mean(axis=0) - x[:h].mean(axis=0)
    return float(d.mean()), float(d.std(ddof=1) / np.sqrt(len(d)))


def exact_sampler(kind: str) -> bool:
    return kind == "metropolis"


def lower_bound(r) -> bool:
    """A biased integrator whose bias was not resolved: its time to +/-1 % is a lower bound."""
    return not exact_sampler(r["integrator"]) and r["t_for_1pct_note"] == "bias within 2 SE of 0"


def fig4_point(label, n, kind, theta, f, B, T, burn, seed):
    """One measured run of the Fig. 4 point; ``f`` is dt / tau_1 (EM: fraction of its limit)."""
    from fig4_buckling import EPS_C, F_C, buckling_scene, explicit_dt

    Kb, G = hinged_beam_matrices(n, L, EI)
    th = discrete_axial_force(3.0 * EPS_C, Kb, G, 1e6, L, KT, dim=2) / F_C
    d = buckling_scene(3.0, 2, n, "consistent", 1.0, T * TAU1, burn * TAU1, B, seed=seed)
    d["observe"] = ["axial_force"]
    if kind == "euler-maruyama":
        d["integrator"] = {"type": kind, "dt": 1.0}
        dt = explicit_dt(d, f)
    else:
        dt = f * TAU1
    d["integrator"] = {"type": kind, "dt": dt}
    if kind != "euler-maruyama":
        d["integrator"]["theta"] = theta
    if exact_sampler(kind):
        # every call of metropolis' advance re-evaluates the current state's tangent and
        # factors (about half a step); a sample per tau_1 (at least every 2 steps) keeps that
        # small and loses nothing, <F> being correlated over ~2.5 tau_1
        every = max(2, int(round(TAU1 / dt)))
    else:
        every = max(1, int(round(0.02 * TAU1 / dt)))
    d["run"]["sample_every"] = every
    t0 = time.perf_counter()
    res = femld.run_scene(femld.Scene.model_validate(d))
    wall = time.perf_counter() - t0
    o = res.summary["observables"]["axial_force"]
    F, s = o["mean"] / F_C, o["sem"] / F_C
    bias, sem = F / th - 1.0, s / abs(th)
    dr, dr_se = half_drift(res, "axial_force", burn * TAU1)
    t1, note = time_to_target(wall, sem, bias, sem)
    row = {
        "part": "B",
        "label": label,
        "integrator": kind,
        "theta": theta,
        "noise": "consistent",
        "n": n,
        "dt_over_tau1": dt / TAU1,
        "dt": dt,
        "ensemble": B,
        "steps": res.summary["steps"],
        "wall_s": wall,
        "observable": "axial_force",
        "value": F,
        "reference": th,
        "value_rel": F / th,
        "bias_rel_exact": bias,
        "bias_se_rel": sem,
        "sem_rel": sem,
        "err95_rel": abs(bias) + 1.96 * sem,
        "z_vs_chain": (F - th) / s,
        "acceptance": res.summary.get("acceptance", np.nan),
        "drift_rel": dr / F_C / abs(th),
        "drift_se_rel": dr_se / F_C / abs(th),
        "t_for_1pct_s": t1,
        "t_for_1pct_note": note,
        "sem_rel_predicted": np.nan,
    }
    print_row(row)
    return row


#: part B runs: T and burn-in in tau_1 (the Laplace start's transient needs ~8 tau_1)
B_T, B_BURN = 40.0, 8.0
#: EM runs ~55000 steps per tau_1 at n = 6: a shorter run (its SE only bounds its bias)
B_T_EM = 24.0
#: the --quick lengths
B_T_QUICK, B_T_EM_QUICK = 16.0, 12.0


def part_b(quick: bool) -> list[dict]:
    rows = []
    T, burn = (B_T_QUICK, B_BURN) if quick else (B_T, B_BURN)
    # (n, implicit dt / tau_1, metropolis dt / tau_1); n = 6 is the target point
    grid = [(6, (0.003, 0.03), (0.3, 1.0))]
    if not quick:
        grid = [
            (4, (0.003, 0.03), (0.1, 0.3)),
            (6, (0.003, 0.01, 0.03), (0.05, 0.1, 0.2, 0.3, 1.0)),
        ]
    for n, imp, met in grid:
        seeds = iter(range(100 * n, 100 * n + 100))  # independent start draws and streams
        # the biased schemes: few members suffice to show their bias; the exact sampler is
        # cheap per member-step, so its runs use many members (less Python per member)
        T_em = B_T_EM_QUICK if quick else B_T_EM
        rows.append(fig4_point("EM", n, "euler-maruyama", 0.5, 0.3, 32, T_em, burn, next(seeds)))
        for th in (1.0, 0.5):
            for f in imp:
                label = f"implicit theta={th:g}"
                rows.append(fig4_point(label, n, "implicit", th, f, 32, T, burn, next(seeds)))
        for th in (1.0, 0.5):
            for f in met:
                B = (256 if quick else 1024) if f >= 0.2 else 512
                label = f"metropolis theta={th:g}"
                rows.append(fig4_point(label, n, "metropolis", th, f, B, T, burn, next(seeds)))
    return rows


def confirm_b(rows) -> list[dict]:
    """Run the fastest metropolis settings of part B (n = 6) at their predicted size: the
    fastest, and the next one too if the first misses +/-1 % (a start transient that the
    shorter run could not resolve shows up here)."""
    cand = [
        r
        for r in rows
        if r["part"] == "B"
        and r["n"] == 6
        and exact_sampler(r["integrator"])
        and np.isfinite(r["t_for_1pct_s"])
    ]
    out = []
    for i, best in enumerate(sorted(cand, key=lambda r: r["t_for_1pct_s"])[:2]):
        # same run length and burn-in, more members: SE ∝ 1/sqrt(B) (independent members);
        # 20 % above the predicted size, as in part A: at exactly the predicted size 1.96 SE
        # lands on 1 % and the measured SE falls on either side of it by chance
        B = int(np.ceil(CONFIRM_MARGIN * best["ensemble"] * best["t_for_1pct_s"] / best["wall_s"]))
        T = best["steps"] * best["dt"] / TAU1
        r = fig4_point(
            best["label"] + " (confirm)",
            6,
            best["integrator"],
            best["theta"],
            best["dt_over_tau1"],
            B,
            T,
            B_BURN,
            seed=7 + i,
        )
        r["predicted_s"] = best["t_for_1pct_s"]
        out.append(r)
        if confirm_verdict(r).startswith("met"):
            break
    return out


# -- part C: the paper network ---------------------------------------------------------------------
C_OBS = ("energy", "shear_stress", "shear_stress:zv")


def network_spec():
    from femld.networks.paper import paper_network
    from femld.networks.shear import sheared

    return sheared(paper_network(seed=3), GAMMA)


def network_run(spec, label, kind, theta, dt, B, steps, seed, burn=0.2):
    """One run of the sheared paper network: ``{observable key: (mean, sem)}``, wall, summary."""
    from femld.scene import IntegratorSpec, ObservableSpec, RunSpec, Scene

    opts = {} if kind == "euler-maruyama" else {"theta": theta}
    # metropolis re-evaluates the current state at every advance call (about half a step);
    # sampling every 5 steps keeps that small (successive samples are correlated anyway)
    every = 5 if exact_sampler(kind) else 1
    sc = Scene(
        model=spec,
        integrator=IntegratorSpec(type=kind, dt=dt, **opts),
        run=RunSpec(
            t_end=steps * dt,
            burn_in=burn * steps * dt,
            sample_every=every,
            ensemble=B,
            seed=seed,
        ),
        observe=[
            "energy",
            "shear_stress",
            ObservableSpec(name="shear_stress", estimator="zero-variance"),
        ],
    )
    t0 = time.perf_counter()
    res = femld.run_scene(sc)
    wall = time.perf_counter() - t0
    obs = res.summary["observables"]
    summary = dict(res.summary)
    summary["drift"] = {k: half_drift(res, k, burn * steps * dt) for k in C_OBS}
    return {k: (obs[k]["mean"], obs[k]["sem"]) for k in C_OBS}, wall, summary


def network_rows(label, kind, theta, dt, B, vals, wall, summary, ref):
    """Part C rows of one run, bias against ``ref`` = {key: (mean, sem)}."""
    rows = []
    for k in C_OBS:
        m, s = vals[k]
        # the plain and the zero-variance estimates of <tau> share one reference: the
        # zero-variance estimate of the reference run (same mean, far smaller SE)
        rm, rs = ref["shear_stress:zv" if k.startswith("shear_stress") else k]
        bias = m / rm - 1.0
        sem = s / abs(rm)
        # the reference against itself: its own SE (it is not independent of itself)
        bse = sem if vals is ref else np.hypot(s, rs) / abs(rm)
        t1, note = time_to_target(wall, sem, bias, bse)
        row = {
            "part": "C",
            "label": label,
            "integrator": kind,
            "theta": theta,
            "noise": "consistent",
            "n": 139,
            "dt_over_tau1": np.nan,
            "dt": dt,
            "ensemble": B,
            "steps": summary["steps"],
            "wall_s": wall,
            "observable": k,
            "value": m,
            "reference": rm,
            "value_rel": m / rm,
            "bias_rel_exact": bias,
            "bias_se_rel": bse,
            "sem_rel": sem,
            "err95_rel": abs(bias) + 1.96 * sem,
            "z_vs_chain": bias / bse,
            "acceptance": summary.get("acceptance", np.nan),
            "drift_rel": summary["drift"][k][0] / abs(rm),
            "drift_se_rel": summary["drift"][k][1] / abs(rm),
            "t_for_1pct_s": t1,
            "t_for_1pct_note": note,
            "sem_rel_predicted": np.nan,
        }
        print_row(row)
        rows.append(row)
    return rows


def em_projection(spec, quick, rows_c):
    """Time one EM step on the network and project its time to +/-1 %.

    EM simulates the same overdamped dynamics as the small-dt reference (acceptance ~0.8, so
    close to the unadjusted dynamics), so it needs at least the physical member-time the
    reference run needs for +/-1 %, in steps of half its explicit limit.
    """
    from femld.integrators.base import State
    from femld.start import equilibrium_start

    model = femld.Model.from_spec(spec)
    ts = time_scales(model)
    dt = 0.5 * ts.explicit_limit
    B = 8
    integ = femld.registry.integrators.get("euler-maruyama")(model, dt)
    q0 = equilibrium_start(model, B, np.random.default_rng(0))
    st = State.initial(model, B, 0, q0)
    st = integ.advance(st, 5)
    n = 100 if quick else 500
    t0 = time.perf_counter()
    st = integ.advance(st, n)
    c = (time.perf_counter() - t0) / (n * B)  # per member-step
    finite = bool(np.all(np.isfinite(st.q)))
    ref = [r for r in rows_c if r["label"].startswith("reference")]
    out = []
    for r in ref:
        # member-time of the reference run times the factor its SE must shrink by
        member_time = r["ensemble"] * r["steps"] * r["dt"]
        t_phys = member_time * (1.96 * r["sem_rel"] / TARGET) ** 2
        t_em = t_phys / dt * c
        row = {
            "part": "C",
            "label": "EM (projected)",
            "integrator": "euler-maruyama",
            "theta": np.nan,
            "noise": "consistent",
            "n": 139,
            "dt_over_tau1": dt / ts.tau_1,
            "dt": dt,
            "ensemble": B,
            "steps": n,
            "wall_s": c * n * B,
            "observable": r["observable"],
            "value": np.nan,
            "reference": r["reference"],
            "value_rel": np.nan,
            "bias_rel_exact": np.nan,
            "bias_se_rel": np.nan,
            "sem_rel": np.nan,
            "err95_rel": np.nan,
            "z_vs_chain": np.nan,
            "acceptance": np.nan,
            "t_for_1pct_s": t_em,
            "t_for_1pct_note": (
                f"projected: {c * 1e6:.0f} us per member-step at dt = {dt:.3g} "
                f"({PAPER_DT / dt:.3g} steps per paper dt){'' if finite else ', went non-finite'}"
            ),
            "sem_rel_predicted": np.nan,
        }
        out.append(row)
    print(
        f"C EM: explicit limit {ts.explicit_limit:.3g} "
        f"(paper dt / {PAPER_DT / ts.explicit_limit:.3g}),"
        f" {c * 1e6:.0f} us per member-step at half of it; projected time to +/-1 %: "
        + ", ".join(f"{r['observable']} {r['t_for_1pct_s']:.3g} s" for r in out),
        flush=True,
    )
    return out


def part_c(quick: bool) -> list[dict]:
    spec = network_spec()
    rows = []
    # few members, longer runs: the per-member cost of the dense 244-DOF proposal grows with
    # the ensemble (cache), measured 5.7 ms per member-step at B = 8 and 8.5 ms at B = 96
    B = 8 if quick else 12
    # reference: theta = 1 (its stiff modes decorrelate in one step) at paper dt / 20
    n_ref, B_ref = (150, 8) if quick else (2400, 12)
    vals, wall, s = network_run(
        spec, "reference", "metropolis", 1.0, PAPER_DT / 20, B_ref, n_ref, 1
    )
    ref = vals
    rows += network_rows(
        "reference metropolis theta=1", "metropolis", 1.0, PAPER_DT / 20, B_ref, vals, wall, s, ref
    )
    print(
        f"C reference: <energy> = {ref['energy'][0]:.3f} +/- {ref['energy'][1]:.3f}, "
        f"<tau> = {ref['shear_stress:zv'][0]:.4f} +/- {ref['shear_stress:zv'][1]:.4f} (zero-"
        f"variance; plain {ref['shear_stress'][0]:.2f} +/- {ref['shear_stress'][1]:.2f}), "
        f"acceptance {s['acceptance']:.3f}, {wall:.1f} s",
        flush=True,
    )
    steps = 100 if quick else 240
    cases = [(f"implicit theta={th:g}", "implicit", th, PAPER_DT) for th in (1.0, 0.5)]
    facs = (1.0,) if quick else (0.25, 1.0, 4.0)
    cases += [
        (f"metropolis theta={th:g}", "metropolis", th, f * PAPER_DT)
        for th in (1.0, 0.5)
        for f in facs
    ]
    for i, (label, kind, th, dt) in enumerate(cases):
        vals, wall, s = network_run(spec, label, kind, th, dt, B, steps, 2 + i)
        rows += network_rows(label, kind, th, dt, B, vals, wall, s, ref)
    rows += em_projection(spec, quick, rows)
    return rows


def confirm_c(rows, quick: bool) -> list[dict]:
    """Run the fastest metropolis setting for <energy> and for <tau> (zero-variance) at its
    predicted size (capped: the cap is reported)."""
    spec = network_spec()
    ref_rows = {r["observable"]: r for r in rows if r["label"].startswith("reference")}
    ref = {
        k: (ref_rows[k]["value"], ref_rows[k]["sem_rel"] * abs(ref_rows[k]["reference"]))
        for k in C_OBS
    }
    cap = 15.0 if quick else 240.0
    out = []
    for seed, key in ((98, "energy"), (99, "shear_stress:zv")):
        cand = [
            r
            for r in rows
            if r["part"] == "C"
            and r["observable"] == key
            and exact_sampler(r["integrator"])
            and not r["label"].startswith("reference")
            and np.isfinite(r["t_for_1pct_s"])
        ]
        if not cand:
            continue
        best = min(cand, key=lambda r: r["t_for_1pct_s"])
        # a longer run with the same members and burn-in fraction (more members would cost
        # more per member-step, see part_c): SE ∝ 1/sqrt(length) for runs much longer than
        # the correlation time (tau_1 is 18 paper dt)
        scale = min(CONFIRM_MARGIN * best["t_for_1pct_s"], cap) / best["wall_s"]
        B = best["ensemble"]
        steps = max(best["steps"], int(np.ceil(best["steps"] * scale)))
        vals, wall, s = network_run(
            spec, best["label"], "metropolis", best["theta"], best["dt"], B, steps, seed
        )
        label = best["label"] + f" (confirm {key})"
        rs = network_rows(label, "metropolis", best["theta"], best["dt"], B, vals, wall, s, ref)
        for r in rs:
            r["predicted_s"] = best["t_for_1pct_s"]
            r["capped"] = CONFIRM_MARGIN * best["t_for_1pct_s"] > cap
        out += rs
    return out


# -- part D: stiff filaments and the 1.2 um network (linear against projected proposal) ----------
D_EA = (1e7, 1e8, 1e9)
D_T, D_BURN = 40.0, 8.0


def stiff_filament(EA, proposal, B, T, burn, seed, dt=0.1):
    """The issue's stiff filament (2D, n = 10, eps = 1e-3) as a scene."""
    return femld.Scene.model_validate(
        {
            "model": {
                "bath": {"kT": KT, "xi": XI, "noise": "consistent"},
                "filaments": [
                    {
                        "id": "f1",
                        "points": [[0.0, 0.0], [L, 0.0]],
                        "n_elements": 10,
                        "material": {"EI": EI, "EA": EA},
                    }
                ],
                "supports": [
                    {"type": "hinge", "filament": "f1", "at": "start"},
                    {
                        "type": "prescribed",
                        "filament": "f1",
                        "at": "end",
                        "displacement": [-1e-3 * L, 0.0],
                    },
                ],
            },
            "integrator": {"type": "metropolis", "dt": dt * TAU1, "proposal": proposal},
            "run": {
                "t_end": T * TAU1,
                "burn_in": burn * TAU1,
                "sample_every": 1,
                "ensemble": B,
                "seed": seed,
            },
            "observe": [{"name": "axial_force", "estimator": "zero-variance"}],
        }
    )


def _d_row(label, n, dt_tau, dt, B, res, wall, key, value, ref, sem):
    bias = value / ref - 1.0
    sem_rel = sem / abs(ref)
    t1, note = time_to_target(wall, sem_rel, bias, sem_rel)
    if res.summary.get("acceptance", 1.0) < 0.05:  # the members sit at their start draws
        t1, note = np.inf, "not reachable (chain stuck)"
    row = {
        "part": "D",
        "label": label,
        "integrator": "metropolis",
        "theta": 1.0,
        "noise": "consistent",
        "n": n,
        "dt_over_tau1": dt_tau,
        "dt": dt,
        "ensemble": B,
        "steps": res.summary["steps"],
        "wall_s": wall,
        "observable": key,
        "value": value,
        "reference": ref,
        "value_rel": value / ref,
        "bias_rel_exact": bias,
        "bias_se_rel": sem_rel,
        "sem_rel": sem_rel,
        "err95_rel": abs(bias) + 1.96 * sem_rel,
        "z_vs_chain": (value - ref) / sem,
        "acceptance": res.summary.get("acceptance", np.nan),
        "t_for_1pct_s": t1,
        "t_for_1pct_note": note,
        "sem_rel_predicted": np.nan,
    }
    print_row(row)
    return row


def part_d(quick: bool) -> list[dict]:
    from femld.networks.paper import paper_network, paper_scene
    from femld.start import athermal_equilibrium

    rows = []
    T, burn = (16.0, 4.0) if quick else (D_T, D_BURN)
    Kb, G = hinged_beam_matrices(10, L, EI)
    for EA in D_EA:
        th = discrete_axial_force(1e-3, Kb, G, EA, L, KT, dim=2)
        for prop in ("linear", "auto"):
            sc = stiff_filament(EA, prop, 32, T, burn, seed=int(np.log10(EA)))
            t0 = time.perf_counter()
            res = femld.run_scene(sc)
            wall = time.perf_counter() - t0
            o = res.summary["observables"]["axial_force:zv"]
            label = f"EA L/kT={EA:.0e} " + (
                prop if prop == "linear" else f"auto:{res.summary['proposal']}"
            )
            rows.append(
                _d_row(
                    label,
                    10,
                    0.1,
                    0.1 * TAU1,
                    32,
                    res,
                    wall,
                    "axial_force:zv",
                    o["mean"],
                    th,
                    o["sem"],
                )
            )
    # the 1.2 um network at gamma = 1e-3, the paper dt
    net = paper_network(seed=3, material="ATP-1.2um")
    net = net.model_copy(update={"shear": net.shear.model_copy(update={"gamma": GAMMA})})
    steps, B = (200, 4) if quick else (800, 8)
    base = paper_scene(net, steps=400, ensemble=B)
    dt = base.integrator.dt
    model = base.compile()
    n_slow = model.n_red - len(model.fast_axial)
    from femld.assembly import total_energy

    U0 = float(total_energy(model, athermal_equilibrium(model)[None])[0])
    harmonic = U0 + 0.5 * n_slow * KT
    for prop in ("linear", "auto"):
        d = base.model_dump()
        d["integrator"]["proposal"] = prop
        d["run"].update(t_end=steps * dt, burn_in=0.25 * steps * dt, sample_every=2)
        d["observe"] = ["energy"]
        sc = femld.Scene.model_validate(d)
        t0 = time.perf_counter()
        res = femld.run_scene(sc, model=model)
        wall = time.perf_counter() - t0
        o = res.summary["observables"]["energy"]
        label = "1.2um network " + (prop if prop == "linear" else f"auto:{res.summary['proposal']}")
        rows.append(
            _d_row(label, 139, np.nan, dt, B, res, wall, "energy", o["mean"], harmonic, o["sem"])
        )
    # the cost of one proposal of each kind (the same states, 20 steps, B = 4)
    from femld.integrators.metropolis import Metropolis
    from femld.start import initial_states

    q0 = initial_states(model, base.run)[:4]
    for prop in ("linear", "projected"):
        integ = Metropolis(model, dt, proposal=prop)
        st = integ.advance(State.initial(model, 4, 0, q0), 2)
        t0 = time.perf_counter()
        st = integ.advance(st, 20)
        ms = 1000 * (time.perf_counter() - t0) / (20 * 4)
        print(f"D proposal cost {prop:10s} {ms:.2f} ms per member-step", flush=True)
        rows.append(
            {
                "part": "D",
                "label": f"proposal cost {prop}",
                "integrator": "metropolis",
                "n": 139,
                "dt": dt,
                "ensemble": 4,
                "steps": 20,
                "wall_s": ms / 1000,
                "observable": "ms_per_member_step",
                "value": ms,
                "acceptance": float(st.accepted.mean() / st.step),
            }
        )
    return rows


def print_row(r):
    if r["part"] == "A":
        print(
            f"{r['part']} {r['label']:20s} n={r['n']:3d} B={r['ensemble']:5d} "
            f"dt={r['dt_over_tau1']:9.3g} tau1 steps={r['steps']:8d} wall={r['wall_s']:8.2f}s "
            f"value={r['value_rel']:.4f} bias={r['bias_rel_exact']:+.4f} "
            f"sem={r['sem_rel']:.4f} (pred {r['sem_rel_predicted']:.4f}) "
            f"err95={r['err95_rel']:.4f} t(1%)={r['t_for_1pct_s']:.3g}s",
            flush=True,
        )
        return
    dt = f"dt={r['dt_over_tau1']:7.3g} tau1" if r["part"] in "BD" else f"dt={r['dt']:9.3g}"
    acc = r["acceptance"]
    print(
        f"{r['part']} {r['label']:26s} {r['observable']:15s} n={r['n']:3d} B={r['ensemble']:5d} "
        f"{dt} steps={r['steps']:8d} wall={r['wall_s']:7.2f}s "
        f"value={r['value']:.5g} ref={r['reference']:.5g} bias={r['bias_rel_exact']:+.4f} "
        f"+/- {r['bias_se_rel']:.4f} sem={r['sem_rel']:.4f} err95={r['err95_rel']:.4f} "
        f"acc={acc:.3f} drift={r.get('drift_rel', np.nan):+.4f} +/- "
        f"{r.get('drift_se_rel', np.nan):.4f} t(1%)={r['t_for_1pct_s']:.3g}s "
        f"({r['t_for_1pct_note']})",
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


def confirm_verdict(r) -> str:
    """Whether a confirm run met +/-1 % (95 %): its 95 % half-width ``1.96 SE`` fits in what
    the bias leaves, and its actual deviation from the reference is inside +/-1 %."""
    _, note = time_to_target(r["wall_s"], r["sem_rel"], r["bias_rel_exact"], r["bias_se_rel"])
    b = abs(r["bias_rel_exact"]) if note == "bias resolved" else 0.0
    ok = 1.96 * r["sem_rel"] <= TARGET - b and abs(r["bias_rel_exact"]) <= TARGET
    return (
        f"{'met' if ok else 'NOT met'}: deviation {100 * r['bias_rel_exact']:+.2f} % "
        f"(+/- {100 * r['bias_se_rel']:.2f} % incl. the reference), 1.96 SE = "
        f"{100 * 1.96 * r['sem_rel']:.2f} %, measured 95 % error |bias| + 1.96 SE = "
        f"{100 * r['err95_rel']:.2f} %, in {r['wall_s']:.1f} s"
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--parts", default="ABCD", help="which parts to run (default ABCD)")
    ap.add_argument("--csv", default=None)
    ap.add_argument("--plot", default=None)
    ap.add_argument("--md", default=None, help="write the results tables (markdown)")
    ap.add_argument(
        "--from-csv", default=None, help="redraw the plot and tables from a CSV; run nothing"
    )
    args = ap.parse_args(argv)
    if args.from_csv:
        rows, total = read_csv(args.from_csv), np.nan
    else:
        t_start = time.perf_counter()
        # one BLAS thread throughout: on a 2-core machine shared with other work, threaded
        # BLAS on these small dense systems is slower by orders of magnitude (oversubscription)
        with threadpool_limits(limits=1, user_api="blas"):
            rows = run_parts(args)
        total = time.perf_counter() - t_start
        print(f"\ntotal wall time {total:.0f} s")
    if args.csv:
        with open(args.csv, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=FIELDS, extrasaction="ignore", restval="")
            w.writeheader()
            w.writerows(rows)
    if args.plot:
        plot(rows, args.plot)
    if args.md:
        write_md(rows, args.md, argv if argv is not None else sys.argv[1:], total)
    return rows


def read_csv(path) -> list[dict]:
    """Rows of a CSV this script wrote, with numbers as numbers."""
    ints = {"n", "ensemble", "steps"}
    text = {"part", "label", "integrator", "noise", "observable", "t_for_1pct_note"}
    rows = []
    for r in csv.DictReader(open(path)):
        out = {}
        for k, v in r.items():
            if k in text:
                out[k] = v
            elif k == "capped":
                out[k] = v == "True"
            elif k in ints:
                out[k] = int(v)
            else:
                out[k] = float(v) if v not in ("", None) else np.nan
        rows.append(out)
    return rows


def run_parts(args) -> list[dict]:
    rows = []
    if "A" in args.parts:
        rows = part_a(args.quick)
        best = confirm_best(rows)
        rows.append(best)
    if "B" in args.parts:
        rows += part_b(args.quick)
        rows += confirm_b(rows)
    if "C" in args.parts:
        rows_c = part_c(args.quick)
        rows += rows_c
        rows += confirm_c(rows_c, args.quick)
    if "D" in args.parts:
        rows += part_d(args.quick)
    if "A" in args.parts:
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
    for part, what in (("B", "<F> at eps = 3 eps_c0"), ("C", "the paper network")):
        sel = [r for r in rows if r["part"] == part]
        if not sel:
            continue
        print(f"\nTime for +/-1 % (95 %), {what} (fastest setting per integrator):")
        for obs in sorted({r["observable"] for r in sel}):
            for label in sorted({r["label"] for r in sel if "confirm" not in r["label"]}):
                pts = [
                    r
                    for r in sel
                    if r["label"] == label and r["observable"] == obs and r["n"] in (6, 139)
                ]
                if not pts:
                    continue
                b = min(pts, key=lambda r: r["t_for_1pct_s"])
                print(f"  {obs:16s} {label:28s} {fmt_time(b)}")
        for r in sel:
            if "confirm" in r["label"] and (
                part == "B" or r["label"].endswith(f"{r['observable']})")
            ):
                print(f"  confirmed: {r['label']} {r['observable']}: {confirm_verdict(r)}")
    return rows


def fmt_time(r) -> str:
    t = r["t_for_1pct_s"]
    if not np.isfinite(t):
        return "not reachable (bias >= 1 %)"
    if r["label"] == "EM (projected)":
        return f"{t:.2g} s (projected)"
    s = f"{t:.3g} s"
    if r["part"] == "B":
        s += f" (dt = {r['dt_over_tau1']:.3g} tau1)"
    else:
        s += f" (dt = {r['dt']:.3g})"
    return (">= " + s) if lower_bound(r) else s


def _front(ax, pts):
    """Pareto front (best 95 % error reached within a wall time) of measured runs."""
    pts = sorted((r for r in pts if np.isfinite(r["err95_rel"])), key=lambda r: r["wall_s"])
    front, best = [], np.inf
    for r in pts:
        if r["err95_rel"] < best:
            best = r["err95_rel"]
            front.append(r)
    if front:
        ax.step(
            [r["wall_s"] for r in front],
            [100 * r["err95_rel"] for r in front],
            "k-",
            where="post",
            lw=0.8,
            label="Pareto front",
        )


def plot(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.ticker import NullFormatter

    parts = [
        p
        for p in "ABCD"
        if any(r["part"] == p and r.get("observable") != "ms_per_member_step" for r in rows)
    ]
    fig, axes = plt.subplots(1, len(parts), figsize=(6.2 * len(parts), 5.4), squeeze=False)
    axes = dict(zip(parts, axes[0], strict=True))
    ylabel = "95 % error [%]  (|bias| + 1.96 SE)"
    xlabel = "wall time of the run [s] (2-core machine, 1 BLAS thread)"
    extra = {}  # per panel: legend proxies after the data entries
    if "A" in axes:
        ax = axes["A"]
        sel = [r for r in rows if r["part"] == "A"]
        for i, lab in enumerate(sorted({r["label"] for r in sel})):
            pts = [r for r in sel if r["label"] == lab]
            ax.loglog(
                [r["wall_s"] for r in pts],
                [100 * r["err95_rel"] for r in pts],
                "o^sDv*"[i % 6],
                label=lab,
                alpha=0.8,
            )
        _front(ax, sel)
        ax.set_title(r"A. Fig. 3: $\langle w(L/2)^2\rangle$ (exact chain bias)")
    if "B" in axes:
        ax = axes["B"]
        sel = [r for r in rows if r["part"] == "B"]
        labels = sorted({r["label"].removesuffix(" (confirm)") for r in sel})
        for i, lab in enumerate(labels):
            for n, fill in ((6, True), (4, False)):
                pts = [r for r in sel if r["label"] == lab and r["n"] == n]
                if pts:
                    ax.loglog(
                        [r["wall_s"] for r in pts],
                        [100 * r["err95_rel"] for r in pts],
                        "o^sDv"[i % 5],
                        color=f"C{i}",
                        mfc=f"C{i}" if fill else "none",
                        label=lab if fill else None,
                        alpha=0.85,
                    )
            conf = [r for r in sel if r["label"] == lab + " (confirm)"]
            if conf:
                ax.loglog(
                    [r["wall_s"] for r in conf],
                    [100 * r["err95_rel"] for r in conf],
                    "*",
                    color=f"C{i}",
                    ms=15,
                    mec="k",
                )
        _front(ax, [r for r in sel if r["n"] == 6])
        extra["B"] = [
            Line2D([], [], color="0.4", marker="o", ls="", label="n = 6"),
            Line2D([], [], color="0.4", marker="o", mfc="none", ls="", label="n = 4"),
            Line2D([], [], color="0.4", marker="*", mec="k", ms=12, ls="", label="confirm run"),
        ]
        ax.set_title(
            r"B. Fig. 4, $\varepsilon/\varepsilon_{c0}=3$: $\langle F\rangle$ vs the exact "
            "discrete theory\n(Pareto front: n = 6)"
        )
    if "C" in axes:
        ax = axes["C"]
        sel = [r for r in rows if r["part"] == "C" and np.isfinite(r["err95_rel"])]
        labels = sorted({r["label"].split(" (confirm")[0] for r in sel})
        marks = {"energy": "o", "shear_stress": "x", "shear_stress:zv": "s"}
        for i, lab in enumerate(labels):
            for obs, mk in marks.items():
                pts = [r for r in sel if r["label"] == lab and r["observable"] == obs]
                if pts:
                    ax.loglog(
                        [r["wall_s"] for r in pts],
                        [100 * r["err95_rel"] for r in pts],
                        mk,
                        color=f"C{i}",
                        mfc="none" if mk == "s" else f"C{i}",
                        ms=7,
                        label=lab if obs == "energy" else None,
                        alpha=0.85,
                    )
            for obs in marks:
                # a confirm run is plotted for the observable it was sized for
                conf = [
                    r
                    for r in sel
                    if r["label"].startswith(lab + " (confirm")
                    and r["label"].endswith(f"{obs})")
                    and r["observable"] == obs
                ]
                if conf:
                    ax.loglog(
                        [r["wall_s"] for r in conf],
                        [100 * r["err95_rel"] for r in conf],
                        "*",
                        color=f"C{i}",
                        ms=15,
                        mec="k",
                    )
        extra["C"] = [
            Line2D([], [], color="0.4", marker="o", ls="", label=r"$\langle U\rangle$"),
            Line2D([], [], color="0.4", marker="x", ls="", label=r"$\langle\tau\rangle$ plain"),
            Line2D(
                [],
                [],
                color="0.4",
                marker="s",
                mfc="none",
                ls="",
                label=r"$\langle\tau\rangle$ zero-variance",
            ),
            Line2D([], [], color="0.4", marker="*", mec="k", ms=12, ls="", label="confirm run"),
        ]
        ax.set_title(
            r"C. paper network, $\gamma = 10^{-3}$, bias vs the reference run"
            "\n(the reference's own error included)"
        )
    if "D" in axes:
        ax = axes["D"]
        sel = [r for r in rows if r["part"] == "D" and r["observable"] != "ms_per_member_step"]
        for i, case in enumerate(sorted({r["label"].rsplit(" ", 1)[0] for r in sel})):
            for prop, mk in (("linear", "x"), ("projected", "o")):
                pts = [r for r in sel if r["label"] == f"{case} {prop}"]
                if pts:
                    ax.loglog(
                        [float(r["wall_s"]) for r in pts],
                        [100 * float(r["err95_rel"]) for r in pts],
                        mk,
                        color=f"C{i}",
                        ms=8,
                        label=f"{case}, {prop}",
                    )
        ax.set_title(
            "D. stiff filaments (F vs the discrete theory) and the 1.2 µm network\n"
            r"($\langle U\rangle$ vs harmonic), linear vs projected proposal"
        )
    for part, ax in axes.items():
        ax.axhline(100 * TARGET, color="r", ls=":", lw=0.8, label="±1 % target")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.xaxis.set_minor_formatter(NullFormatter())
        h, _ = ax.get_legend_handles_labels()
        ax.legend(
            handles=h + extra.get(part, []),
            fontsize=6.5,
            title="95 % error = |bias| + 1.96 SE",
            title_fontsize=7,
            loc="best",
        )
    fig.tight_layout()
    fig.savefig(path, dpi=120)


NOTES_MARKER = "<!-- notes: kept when the tables are regenerated -->"


def _pct(x, nd=2):
    return "–" if not np.isfinite(x) else f"{100 * x:+.{nd}f} %"


def _target(conf, limit) -> str:
    """Verdict on a wall-time target from its confirm runs."""
    ok = [r for r in conf if confirm_verdict(r).startswith("met")]
    if any(r["wall_s"] <= limit for r in ok):
        r = min(ok, key=lambda r: r["wall_s"])
        return f"met (±1 % reached in {r['wall_s']:.1f} s)"
    close = [r for r in ok if r["t_for_1pct_s"] <= limit]
    if close:
        r = min(close, key=lambda r: r["t_for_1pct_s"])
        return (
            f"not met by the run itself (±1 % reached in {r['wall_s']:.1f} s, sized 20 % above "
            f"the prediction); by that run's own SE ±1 % takes {r['t_for_1pct_s']:.1f} s, within "
            "the target"
        )
    return "not met"


def _drift(r):
    d, se = r.get("drift_rel", np.nan), r.get("drift_se_rel", np.nan)
    return "–" if not np.isfinite(d) else f"{100 * d:+.2f} ± {100 * se:.2f} %"


def _pooled(sel, key):
    """Inverse-variance mean of every metropolis estimate of ``key`` (reference included)."""
    pts = [r for r in sel if exact_sampler(r["integrator"]) and r["observable"] == key]
    if not pts:
        return f"`{key}` –"
    v = np.array([r["value"] for r in pts])
    se = np.array([r["sem_rel"] * abs(r["reference"]) for r in pts])
    w = 1.0 / se**2
    m, s = float(np.sum(w * v) / np.sum(w)), float(1.0 / np.sqrt(np.sum(w)))
    chi2 = float(np.sum(w * (v - m) ** 2))
    return (
        f"`{key}` = {m:.4g} ± {s:.2g} ({len(pts)} runs, chi² = {chi2:.1f} for {len(pts) - 1} dof)"
    )


def _t(r):
    return fmt_time(r).replace(" (projected)", " (proj.)").split(" (dt")[0]


def write_md(rows, path, argv, total):
    """Markdown tables of parts B and C (and the network step-cost ratio, from
    ``benchmarks/bench_network.csv`` when it has the metropolis rows)."""
    import subprocess

    root = Path(__file__).resolve().parents[1]
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True
        ).stdout.strip()
    except OSError:
        commit = "?"
    old = Path(path).read_text() if Path(path).exists() else ""
    notes = old.split(NOTES_MARKER, 1)[1] if NOTES_MARKER in old else "\n"
    now = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    out = [
        "# Accuracy vs cost: measured results",
        "",
        f"Measured {now} on {os.cpu_count()} cores ({platform.machine()}, "
        f"{platform.python_implementation()} {platform.python_version()}, numpy "
        f"{np.__version__}), one BLAS thread, at commit {commit} plus the working tree; the "
        "machine was shared with other work, so wall times move with its load."
        + (f" Total wall time of the benchmark: {total:.0f} s." if np.isfinite(total) else ""),
        "",
        "Commands:",
        "",
        "```",
        "python benchmarks/accuracy_vs_cost.py " + " ".join(argv),
        "python benchmarks/bench_network.py --csv benchmarks/bench_network.csv "
        "--plot benchmarks/bench_network.png",
        "```",
        "",
        "Method (module docstring of `benchmarks/accuracy_vs_cost.py`): the 95 % error of a run is "
        "|bias| + 1.96 SE; the time to ±1 % (95 %) is the wall time at which |bias| + 1.96 SE = "
        "1 %, extrapolated from the run with SE ∝ 1/√wall, burn-in included. A bias within 2 "
        "of its SEs of zero is taken as 0: for `metropolis` "
        "(exact by construction) that is the expected case; for a biased integrator the time is "
        "then a lower bound (≥). '(confirm)' rows are real runs at 1.2 times the predicted "
        "size (a run of exactly the predicted size lands on 1.96 SE = 1 % and misses it half "
        "the time by chance).",
        "",
    ]
    sel = [r for r in rows if r["part"] == "B"]
    quick = "--quick" in argv
    T, T_em = (B_T_QUICK, B_T_EM_QUICK) if quick else (B_T, B_T_EM)
    if sel:
        out += [
            "## Part B: Fig. 4, ⟨F⟩ at ε/ε_c0 = 3 (2D, EA L/kT = 10⁶, fast axial)",
            "",
            f"Runs of {T:g} τ₁ (EM {T_em:g} τ₁) with a burn-in of {B_BURN:g} τ₁ from `run.start: "
            "equilibrium`; bias against the exact discrete theory of the same mesh.",
            "",
            "| n | integrator | dt / τ₁ | B | steps | wall [s] | acceptance | bias ± SE | "
            "drift ± SE | 95 % error | time to ±1 % |",
            "|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for r in sel:
            acc = "–" if not np.isfinite(r["acceptance"]) else f"{r['acceptance']:.2f}"
            out.append(
                f"| {r['n']} | {r['label']} | {r['dt_over_tau1']:.3g} | {r['ensemble']} | "
                f"{r['steps']} | {r['wall_s']:.2f} | {acc} | {_pct(r['bias_rel_exact'])} ± "
                f"{100 * r['sem_rel']:.2f} % | {_drift(r)} | {100 * r['err95_rel']:.2f} % | "
                f"{_t(r)} |"
            )
        out += [
            "",
            "drift: mean over the second half of the sampled window minus the first half "
            "(relative, SE over the members); a nonzero drift marks a start transient that the "
            "burn-in did not remove.",
        ]
        conf = [r for r in sel if "confirm" in r["label"]]
        out.append("")
        for r in conf:
            out += [
                f"Confirm run ({r['label']}, n = 6, B = {r['ensemble']}, predicted "
                f"{r['predicted_s']:.1f} s): {confirm_verdict(r)}.",
                "",
            ]
        out += [f"**Target (metropolis ±1 % in ≤ 10 s, n = 6): {_target(conf, 10.0)}.**", ""]
    sel = [r for r in rows if r["part"] == "C"]
    if sel:
        ref = [r for r in sel if r["label"].startswith("reference")]
        out += [
            "## Part C: paper network (139 co-rotational elements, 244 slow DOFs), γ = 10⁻³",
            "",
            f"Paper dt = t*/400 = {PAPER_DT:.3g} (t* = 8). Reference: metropolis θ = 1 at "
            f"dt = {ref[0]['dt']:.3g}, B = {ref[0]['ensemble']}, {ref[0]['steps']} steps, "
            f"acceptance {ref[0]['acceptance']:.2f}, {ref[0]['wall_s']:.0f} s: "
            + "; ".join(
                f"`{r['observable']}` = {r['value']:.4g} ± {r['sem_rel'] * abs(r['reference']):.2g}"
                for r in ref
            )
            + ". The bias of every ⟨τ⟩ estimate is taken against the reference's zero-variance "
            "value; its SE includes the reference's.",
            "",
            "Cross-check, all metropolis runs pooled (inverse-variance weights; every one samples "
            "the same distribution): "
            + "; ".join(_pooled(sel, k) for k in ("energy", "shear_stress:zv"))
            + ".",
            "",
            "| integrator | dt | B | steps | wall [s] | acceptance | observable | value ± SE | "
            "bias ± SE | drift ± SE | 95 % error | time to ±1 % |",
            "|---|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|",
        ]
        for r in sel:
            if r["label"] == "EM (projected)":
                continue
            acc = "–" if not np.isfinite(r["acceptance"]) else f"{r['acceptance']:.2f}"
            se = r["sem_rel"] * abs(r["reference"])
            out.append(
                f"| {r['label']} | {r['dt']:.3g} | {r['ensemble']} | {r['steps']} | "
                f"{r['wall_s']:.1f} | {acc} | `{r['observable']}` | {r['value']:.4g} ± {se:.2g} | "
                f"{_pct(r['bias_rel_exact'])} ± {100 * r['bias_se_rel']:.2f} % | {_drift(r)} | "
                f"{100 * r['err95_rel']:.2f} % | {_t(r)} |"
            )
        em = [r for r in sel if r["label"] == "EM (projected)"]
        if em:
            out += [
                "",
                f"`euler-maruyama`: explicit limit {2 * em[0]['dt']:.3g} (paper dt / "
                f"{PAPER_DT / (2 * em[0]['dt']):.3g}); {em[0]['t_for_1pct_note']}. Projected "
                "time to ±1 % (the reference run's physical member-time scaled to ±1 %, in EM "
                "steps): "
                + ", ".join(f"`{r['observable']}` {r['t_for_1pct_s']:.2g} s" for r in em)
                + ": not feasible.",
            ]
        out.append("")
        targets = {"energy": 60.0, "shear_stress:zv": 120.0}
        for r in sel:
            if "confirm" not in r["label"] or not r["label"].endswith(f"{r['observable']})"):
                continue
            lim = targets[r["observable"]]
            cap = " (capped: predicted size not run)" if r.get("capped") else ""
            out += [
                f"Confirm run for `{r['observable']}` ({r['label']}, dt = {r['dt']:.3g}, B = "
                f"{r['ensemble']}, {r['steps']} steps, predicted {r['predicted_s']:.0f} s{cap}): "
                f"{confirm_verdict(r)}; the time to ±1 % extrapolated from this run: {_t(r)}.",
                "",
                f"**Target (metropolis `{r['observable']}` ±1 % in ≤ {lim:g} s): "
                f"{_target([r], lim)}.**",
                "",
            ]
    sel = [r for r in rows if r["part"] == "D"]
    if sel:
        out += [
            "## Part D: stiff filaments and the 1.2 µm network, linear against projected",
            "",
            "The stiff filament (2D, 10 elements, ε = 10⁻³, dt = 0.1 τ₁, 32 members, "
            f"{D_T:g} τ₁, burn-in {D_BURN:g} τ₁), `axial_force:zv` against the discrete theory; "
            "the 1.2 µm paper network at γ = 10⁻³ and the paper dt, ⟨energy⟩ against the harmonic "
            "U₀ + n_slow kT/2 (the difference is the anharmonic correction).",
            "",
            "| case | proposal | B | steps | wall [s] | acceptance | value | reference | "
            "difference ± SE | time to ±1 % |",
            "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for r in sel:
            if r["observable"] == "ms_per_member_step":
                continue
            case, prop = r["label"].rsplit(" ", 1)
            out.append(
                f"| {case} | {prop} | {r['ensemble']} | {r['steps']} | {float(r['wall_s']):.1f} | "
                f"{float(r['acceptance']):.3f} | {float(r['value']):.5g} | "
                f"{float(r['reference']):.5g} | {_pct(float(r['bias_rel_exact']))} ± "
                f"{100 * float(r['sem_rel']):.2f} % | {_t(r)} |"
            )
        cost = {
            r["label"].split()[-1]: float(r["value"])
            for r in sel
            if r["observable"] == "ms_per_member_step"
        }
        if len(cost) == 2:
            out += [
                "",
                f"One proposal on the 1.2 µm network: linear {cost['linear']:.1f} ms, projected "
                f"{cost['projected']:.1f} ms per member-step (ratio "
                f"{cost['projected'] / cost['linear']:.2f}; target ≤ 4).",
            ]
        out.append("")
    bn = root / "benchmarks" / "bench_network.csv"
    if bn.exists():
        net = [r for r in csv.DictReader(bn.open()) if r.get("network") == "paper"]
        if net:
            out += [
                "## Step cost on the paper network (B = 8, `benchmarks/bench_network.py`)",
                "",
                "| step | ms / step | ratio to implicit per-member |",
                "|---|---:|---:|",
            ]
            for r in net:
                out.append(
                    f"| {r['tangent']} | {float(r['us_per_step']) / 1e3:.1f} | "
                    f"{float(r['ratio_to_implicit']):.2f} |"
                )
            out.append("")
    out += [NOTES_MARKER + notes.rstrip("\n"), ""]
    Path(path).write_text("\n".join(out))


if __name__ == "__main__":
    main()
