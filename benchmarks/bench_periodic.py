"""Periodic networks: step cost on a 3D network of 1e4 elements and a thermal G'/G'' curve in 2D.

Part A (:func:`part_a`): a welded random 3D network in a periodic cube
(:func:`femld.networks.random_network_3d`, density 50 / L^3, box 2.5 L, seed 0: about 9.8e3
``beam3d`` elements, fixed frame, the paper's actin EI = 100, EA = 1e6, rigid crosslinks), with a
bath kT = 1, xi = 1 and the consistent noise, started from its (stress-free) reference.  Timed,
after the set-up (generation, compile, integrator construction and the first step, reported
separately): the ``implicit`` step (theta = 1) with one shared tangent refreshed every 10 steps
for ensembles B = 1 and 8 (each timed repeat is 10 steps, so it contains exactly one refresh),
and with the tangent of every member at every step (B = 1), best of 3 repeats, at the paper's
dt = 2.05e-6 (t* = 8 in 400 steps at EI = 100); the shared-tangent runs go on to 100 steps to
see whether they stay finite, and B = 8 is also run at dt / 10 (it diverged at dt); B = 1 with
the tangent refreshed every 20 steps (repeats of 20 steps) goes on to 200.  Every sparse
factorisation is :func:`femld.linalg.sparse_lu` (minimum degree on A + A^T, diagonal pivots).
``euler-maruyama`` (B = 8) is built where it can be and timed where a step is affordable;
otherwise the row says why, with the explicit stability limit (sparse Lanczos on the condensed
pencil, the one ``euler-maruyama`` uses).  ``metropolis`` (B = 1, theta = 1/2, sparse bordered
LU) is timed over single steps.
Printed: microseconds per step, element-steps per second (B x n_el / time per step) against the
target 3e5, dt and simulated time per wall second; a cProfile of 10 shared-tangent steps
(B = 8 from a fresh start, one factorisation) names what dominates the step.

Part B (:func:`part_b`): the paper's filament density in a periodic cell W = 3 L (20 filaments
of length 2.5 L, ``mikado(..., periodic=True)``, seed 3, elements <= 0.3 L, co-rotational
``beam2d``, EI = 100, EA = 1e6, kT = 1).  The exact zero-temperature spectrum
(:func:`femld.networks.periodic.linear_spectrum`) sets 9 log-spaced frequencies from where the
loss modulus leaves its viscous low-frequency line (G''/omega 10 % below its limit) to 30 times
its peak.  Timed: the exact spectrum; ``oscillatory_moduli`` on the athermal network (no bath;
``implicit`` theta = 1, shared tangent, 200 steps per cycle of the fastest frequency) against
it; a linearity check (G' at amplitudes 0.5, 1 and 2 x the working amplitude at the lowest
frequency); a thermal pilot (B = 8, one cycle, half the amplitude, three frequencies) whose
standard errors fix the one constant of the fluctuation-dissipation estimate
``SE^2 = c G'' / (gamma_0^2 B cycles)`` (c = 2 kT / (pi V) for the exact dynamics); then the
thermal run, each frequency with the cycles that estimate asks for a relative standard error
<= 5 % of G' and G'' (x 1.3 margin).  Where the projected wall time exceeds the budget
(330 s), fewer cycles are run and the standard errors are extrapolated by sqrt(cycles run /
cycles planned), labelled as such.  Then the same curve by the subtraction technique
(``subtraction=True``: B = 4 members, each run at +gamma_0 and -gamma_0 with common noise, one
cycle after one), whose error bars the thermal stress no longer sets.  The Green-Kubo cost is
projected from the slowest relaxation time (not run).

Every BLAS call runs on one thread (``threadpoolctl``), as on the shared 2-core machine the
numbers were taken on.  Writes a CSV, a markdown report (the printed tables and what was
measured) and a figure.

Usage::

    python benchmarks/bench_periodic.py [--quick] [--csv F] [--md F] [--plot F]

``--quick``: a 1.2e3-element 3D network (box 1.25 L) and 5 frequencies, a 15 % error target
and a 45 s thermal budget (about 2 minutes in all).
"""

from __future__ import annotations

import argparse
import cProfile
import csv
import math
import os
import platform
import pstats
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy
import scipy.sparse.linalg as spla
from threadpoolctl import threadpool_limits

import femld
from femld.api import build_integrator
from femld.assembly import tangent_stiffness
from femld.integrators.base import State
from femld.model import ModelError
from femld.networks import mikado, random_network_3d
from femld.networks.paper import paper_material, time_from_tstar
from femld.networks.periodic import linear_spectrum, periodic_modulus
from femld.networks.rheology import oscillatory_moduli
from femld.scene import IntegratorSpec, RunSpec, Scene, ThermalBath
from femld.timestep import slowest_relaxation_time

BATH = ThermalBath(kT=1.0, xi=1.0, noise="consistent")
#: the paper's step: t* = 8 in 400 steps at EI = 100
DT_PAPER = time_from_tstar(8.0, 100.0) / 400
TARGET_RATE = 3e5  # element-steps per second
SHARED = {"theta": 1.0, "tangent": "shared", "tangent_every": 10}
SHARED_20 = {**SHARED, "tangent_every": 20}
PER_MEMBER = {"theta": 1.0, "tangent": "per-member"}
#: dense blocks above this size are not formed (the machine is shared; see the metropolis row)


@dataclass
class Report:
    """Lines printed as they come and kept for the markdown file."""

    lines: list[str] = field(default_factory=list)

    def __call__(self, text: str = "") -> None:
        print(text, flush=True)
        self.lines.append(text)

    def table(self, header: list[str], rows: list[list[str]]) -> None:
        self("| " + " | ".join(header) + " |")
        self("|" + "|".join("---" for _ in header) + "|")
        for r in rows:
            self("| " + " | ".join(r) + " |")
        self()


# -- Part A: 3D step cost -------------------------------------------------------------------------
def network_3d(box: float):
    """The welded 3D network of the benchmark (random3d defaults: L = 1, h = 0.1, d_c = 0.05)."""
    return random_network_3d(density=50.0, box=box, seed=0, bath=BATH)


def explicit_limit(model) -> float:
    """``2 / lambda_max`` of the pencil ``(K_eff, C_ss)`` that ``euler-maruyama`` checks its
    step against (:func:`femld.timestep.linearised_pencil`), by sparse Lanczos: the dense
    eigensolver of the integrator does not reach 1e4 elements.  ``K_eff`` is the Schur complement
    of the reference tangent on the slow DOFs (the drag-free axial ones condensed out)."""
    n = model.n_red
    fast = model.fast_axial
    slow = np.setdiff1d(np.arange(n), fast)
    K = tangent_stiffness(model, np.zeros(n)).tocsc()
    Kss, Ksf, Kfs = (K[a][:, b].tocsr() for a, b in ((slow, slow), (slow, fast), (fast, slow)))
    lu_f = spla.splu(K[fast][:, fast].tocsc())
    C = model.C.tocsc()[slow][:, slow].tocsc()
    lu_c = spla.splu(C)
    ns = len(slow)
    op = spla.LinearOperator(
        (ns, ns), matvec=lambda x: Kss @ x - Ksf @ lu_f.solve(Kfs @ x), dtype=float
    )
    Minv = spla.LinearOperator((ns, ns), matvec=lu_c.solve, dtype=float)
    lam = spla.eigsh(op, k=1, M=C, Minv=Minv, which="LA", tol=1e-6, return_eigenvectors=False)
    return 2.0 / float(lam[0])


def time_case(model, kind, options, B, n_steps, repeats=3, dt=DT_PAPER, soak=0):
    """Set-up, first step and best-of-``repeats`` time per step of ``advance(n_steps)``.

    Then the run goes on, 10 steps at a time, to ``soak`` steps in all, to see whether it stays
    finite: a run that diverges is stopped there and reported (``diverged_at``: the step).
    """
    t0 = time.perf_counter()
    integ = build_integrator(model, IntegratorSpec(type=kind, dt=dt, **options))
    setup = time.perf_counter() - t0
    st = State.initial(model, B, 1)
    t0 = time.perf_counter()
    st = integ.advance(st, 1)  # the first factorisation (and metropolis' start point)
    first = time.perf_counter() - t0
    best = math.inf
    a0 = None if st.accepted is None else st.accepted.copy()
    n_done = 0
    finite = True
    for _ in range(repeats):
        t0 = time.perf_counter()
        st = integ.advance(st, n_steps)
        elapsed = time.perf_counter() - t0
        n_done += n_steps
        finite = bool(np.all(np.isfinite(st.q)))
        if not finite:  # a diverged repeat stops early: its time is no step cost
            break
        best = min(best, elapsed / n_steps)
    acc = None if a0 is None else float((st.accepted - a0).mean() / n_done)
    while finite and st.step < soak:
        st = integ.advance(st, min(10, soak - st.step))
        finite = bool(np.all(np.isfinite(st.q)))
    r = dict(setup_s=setup, first_step_s=first, s_per_step=best if best < math.inf else math.nan)
    r["acceptance"] = acc
    r["diverged_at"] = "" if finite else st.step
    r["steps_run"] = st.step
    return integ, st, r


def profile_steps(integ, st, n_steps=10, top=3):
    """cProfile of ``n_steps`` steps: the ``top`` functions by own time and the femld
    functions by cumulative time (name, share of the total, own and cumulative s per step)."""
    pr = cProfile.Profile()
    t0 = time.perf_counter()
    pr.enable()
    integ.advance(st, n_steps)
    pr.disable()
    wall = time.perf_counter() - t0
    stats = pstats.Stats(pr).stats
    total = sum(v[2] for v in stats.values())

    def name(file, line, func):
        return func if file == "~" else f"{Path(file).name}:{line}({func})"

    own = [
        (name(*key), v[2] / total, v[2] / n_steps, v[3] / n_steps)
        for key, v in sorted(stats.items(), key=lambda kv: -kv[1][2])[:top]
    ]
    # femld's own functions below the advance() wrappers, by what they cost with their callees
    ours = [
        (name(*key), v[3] / total, v[2] / n_steps, v[3] / n_steps)
        for key, v in sorted(stats.items(), key=lambda kv: -kv[1][3])
        if f"femld{os.sep}" in key[0] and v[3] < 0.9 * total
    ][:5]
    return own, ours, wall / n_steps


def part_a(quick: bool, say: Report) -> tuple[list[dict], dict]:
    box = 1.25 if quick else 2.5
    t0 = time.perf_counter()
    spec = network_3d(box)
    t_gen = time.perf_counter() - t0
    t0 = time.perf_counter()
    model = femld.Model.from_spec(spec)
    t_compile = time.perf_counter() - t0
    n_el, n = model.n_elements, model.n_red
    n_slow = n - len(model.fast_axial)
    say(
        f"## Part A: 3D periodic network, {n_el} elements, {n} DOFs ({n_slow} with drag), "
        f"kT = 1\n\nset-up: generation {t_gen:.2f} s, compile (Model.from_spec) "
        f"{t_compile:.2f} s; dt = {DT_PAPER:.3g} (the paper's t* / 400)\n"
    )
    # the shared tangent is also run at a tenth of the step: with thermal members it diverged
    # at the paper's dt (each member's tangent departs from the ensemble mean's)
    soak = 100
    cases = [
        ("implicit theta=1, shared/10", "implicit", SHARED, 1, 10, DT_PAPER, soak),
        ("implicit theta=1, shared/10", "implicit", SHARED, 8, 10, DT_PAPER, soak),
        ("implicit theta=1, shared/10", "implicit", SHARED, 8, 10, 0.1 * DT_PAPER, soak),
        ("implicit theta=1, per-member", "implicit", PER_MEMBER, 1, 3, DT_PAPER, 0),
        # a staler tangent halves the factorisations per step: does the step stay stable?
        ("implicit theta=1, shared/20", "implicit", SHARED_20, 1, 20, DT_PAPER, 2 * soak),
    ]
    rows, prof = [], None
    for label, kind, opts, B, n_steps, dt, n_soak in cases:
        integ, st, r = time_case(model, kind, opts, B, n_steps, dt=dt, soak=n_soak)
        rows.append(dict(case=label, B=B, dt=dt, steps_per_repeat=n_steps, soak=n_soak, **r))
        if B == 8 and prof is None:
            prof = integ
    # euler-maruyama: its nonlinear path is dense, and its step must stay below 2 / lambda_max
    t0 = time.perf_counter()
    limit = explicit_limit(model)
    t_limit = time.perf_counter() - t0
    try:
        integ, st, r = time_case(model, "euler-maruyama", {}, 8, 10, dt=0.5 * limit)
        note = ""
    except ModelError as exc:
        r = dict(s_per_step=math.nan)
        note = f"not timed: refused ({str(exc).split(';')[0]})"
    rows.append(
        dict(case="euler-maruyama", B=8, dt=0.5 * limit, explicit_limit=limit, note=note, **r)
    )
    # metropolis (theta = 1/2 on the sparse path): a bordered sparse LU per member and
    # factorisation (C_ss stays sparse); one step per repeat, it is the slowest step here
    _, _, r = time_case(model, "metropolis", {}, 1, 1)
    rows.append(dict(case="metropolis theta=1/2", B=1, dt=DT_PAPER, **r))
    table = []
    for r in rows:
        r.update(part="A", elements=n_el, dofs=n)
        t = r["s_per_step"]
        r["us_per_step"] = t * 1e6
        r["el_steps_per_s"] = r["B"] * n_el / t
        r["meets_target"] = bool(r["el_steps_per_s"] >= TARGET_RATE) if np.isfinite(t) else ""
        r["sim_time_per_wall_s"] = r["dt"] / t  # one trajectory
        timed = np.isfinite(t)
        if not r.get("note") and r.get("soak"):
            r["note"] = (
                f"diverged (non-finite) at step {r['diverged_at']}"
                if r["diverged_at"] != ""
                else f"finite over {r['steps_run']} steps"
            )
        table.append(
            [
                r["case"],
                str(r["B"]),
                f"{r['dt']:.3g}",
                f"{t * 1e6:,.0f}" if timed else "-",
                f"{r['el_steps_per_s']:.3g}" if timed else "-",
                ("yes" if r["meets_target"] else "no") if timed else "-",
                f"{r['sim_time_per_wall_s']:.3g}" if timed else "-",
                f"{r['B'] * r['sim_time_per_wall_s']:.3g}" if timed else "-",
                f"{r['setup_s']:.2f} + {r['first_step_s']:.2f}" if "setup_s" in r else "-",
                "" if r.get("acceptance") is None else f"{r['acceptance']:.2f}",
                r.get("note", ""),
            ]
        )
    say.table(
        [
            "integrator",
            "B",
            "dt",
            "us/step",
            "element-steps/s",
            ">= 3e5",
            "sim. time / wall s",
            "member time / wall s",
            "set-up + 1st step [s]",
            "acceptance",
            "note",
        ],
        table,
    )
    em = next(r for r in rows if r["case"] == "euler-maruyama")
    say(
        f"euler-maruyama: explicit stability limit 2/lambda_max = {limit:.3g} (Lanczos, "
        f"{t_limit:.1f} s), {DT_PAPER / limit:.2g} x below the implicit dt; at half the limit "
        f"it needs {DT_PAPER / em['dt']:.2g} steps per implicit step.\n"
    )
    # a fresh ensemble: the first 10 steps (one factorisation at step 0) stay finite even where
    # the run diverged later
    integ_p = prof
    prof, ours, wall = profile_steps(integ_p, State.initial(model, 8, 2))
    say(
        f"cProfile of 10 steps (one tangent refresh), implicit shared/10, B = 8, dt = "
        f"{integ_p.dt:.3g} ({wall:.3f} s/step under the profiler), top 3 by own time:\n"
    )
    say.table(
        ["function", "share of own time", "own s/step", "cumulative s/step"],
        [[f"`{w}`", f"{s:.0%}", f"{o:.3f}", f"{c:.3f}"] for w, s, o, c in prof],
    )
    say("femld functions in that profile by cumulative time (with their callees):\n")
    say.table(
        ["function", "share of the total", "own s/step", "cumulative s/step"],
        [[f"`{w}`", f"{s:.0%}", f"{o:.3f}", f"{c:.3f}"] for w, s, o, c in ours],
    )
    return rows, dict(n_el=n_el, n=n, t_gen=t_gen, t_compile=t_compile, profile=prof, ours=ours)


# -- Part B: the moduli ---------------------------------------------------------------------------
def network_2d(seed: int = 3):
    """The paper's density (20 filaments of 2.5 L in 3 L x 3 L) in a periodic cell W = 3 L."""
    return mikado(
        20,
        length=2.5,
        box=(3.0, 3.0),
        seed=seed,
        element_size=0.3,
        material=paper_material(),
        bath=BATH,
        element_options={"frame": "corotational"},
        periodic=True,
    )


def _fmt_g(x: float) -> str:
    return f"{x:.4g}"


def _thermal_point(spec, integ, w, g, case, B, seed, amp, cycles, transient, subtraction=False):
    """One thermal frequency by ``oscillatory_moduli``, timed: its CSV row (``g`` the exact
    zero-temperature G* there)."""
    sc = Scene(model=spec, integrator=integ, run=RunSpec(t_end=1.0, ensemble=B, seed=seed))
    t0 = time.perf_counter()
    tab = oscillatory_moduli(
        sc, [w], amplitude=amp, cycles=cycles, transient=transient, subtraction=subtraction
    )
    wall = time.perf_counter() - t0
    gp, gpp = tab.G_storage[0], tab.G_loss[0]
    sp, spp = tab.G_storage_sem[0], tab.G_loss_sem[0]
    return dict(
        part="B",
        case=case,
        omega=w,
        G_storage=gp,
        G_loss=gpp,
        G_storage_sem=sp,
        G_loss_sem=spp,
        G_storage_exact=g.real,
        G_loss_exact=g.imag,
        amplitude=amp,
        B=B,
        cycles=cycles,
        wall_s=wall,
        rel_se_storage=sp / abs(gp),
        rel_se_loss=spp / abs(gpp),
    )


def part_b(quick: bool, say: Report) -> tuple[list[dict], dict]:
    n_omega = 5 if quick else 9
    target = 0.15 if quick else 0.05
    budget = 45.0 if quick else 600.0
    B = 4 if quick else 8
    N = 200  # steps per cycle
    amp = 0.01
    spec = network_2d()
    ath = spec.model_copy(update={"bath": None})
    m_ath = femld.Model.from_spec(ath)
    m_th = femld.Model.from_spec(spec)
    V = m_th.periodic.volume
    say(
        f"## Part B: 2D periodic network W = 3 L at the paper's density, {m_th.n_elements} "
        f"elements, {m_th.n_red} DOFs\n"
    )
    # exact spectrum: where the relaxation happens
    t0 = time.perf_counter()
    w_grid = np.geomspace(1e-1, 1e11, 97)
    G_grid = linear_spectrum(m_ath, w_grid)
    t_exact_grid = time.perf_counter() - t0
    G0 = periodic_modulus(m_ath)
    k_peak = int(np.argmax(G_grid.imag))
    w_peak = w_grid[k_peak]
    eta = G_grid.imag / w_grid
    k_lo = int(np.flatnonzero(eta < 0.9 * eta[0])[0])
    w_lo, w_hi = w_grid[k_lo], 30.0 * w_peak
    omegas = np.geomspace(w_lo, w_hi, n_omega)
    t0 = time.perf_counter()
    G_ex = linear_spectrum(m_ath, omegas)
    t_exact = time.perf_counter() - t0
    say(
        f"exact T = 0 spectrum (linear_spectrum): {len(w_grid)} frequencies in "
        f"{t_exact_grid:.2f} s; G0 = {G0:.4g}, G'' peaks at omega = {w_peak:.3g}, leaves its "
        f"viscous line at {w_lo:.3g}: {n_omega} frequencies {w_lo:.3g} .. {w_hi:.3g} "
        f"(exact values at them: {t_exact:.3f} s)\n"
    )
    # the finest step: N steps per cycle at the fastest frequency (a hair below, so that the
    # floor() in oscillatory_moduli gives N and not N - 1 at w_hi)
    dt = 2 * math.pi / (w_hi * N) * (1 - 1e-9)
    integ_ath = IntegratorSpec(type="implicit", dt=dt, **SHARED)
    sc_ath = Scene(model=ath, integrator=integ_ath)
    t0 = time.perf_counter()
    tab_ath = oscillatory_moduli(sc_ath, omegas, amplitude=amp, cycles=2, transient=2)
    t_ath = time.perf_counter() - t0
    rows = []
    table = []
    for w, g, gp, gpp in zip(omegas, G_ex, tab_ath.G_storage, tab_ath.G_loss, strict=True):
        rows.append(
            dict(
                part="B",
                case="athermal oscillatory",
                omega=w,
                G_storage=gp,
                G_loss=gpp,
                G_storage_exact=g.real,
                G_loss_exact=g.imag,
                amplitude=amp,
                B=1,
                cycles=2,
            )
        )
        table.append(
            [
                f"{w:.3g}",
                _fmt_g(g.real),
                _fmt_g(g.imag),
                _fmt_g(gp),
                _fmt_g(gpp),
                f"{gp / g.real - 1:+.2%}",
                f"{gpp / g.imag - 1:+.2%}",
            ]
        )
    say(
        f"athermal oscillatory_moduli (implicit theta = 1, shared/10, amplitude {amp}, "
        f"2 + 2 cycles of {N} steps, dt <= {dt:.3g}): {t_ath:.1f} s for {n_omega} frequencies\n"
    )
    say.table(
        ["omega", "G' exact", "G'' exact", "G' osc.", "G'' osc.", "dG'/G'", "dG''/G''"], table
    )
    # linearity: the lowest frequency, where the quasi-static (buckling-prone) response is largest
    lin = []
    for a in (0.5 * amp, amp, 2 * amp):
        try:
            t = oscillatory_moduli(sc_ath, [w_lo], amplitude=a, cycles=1, transient=2)
            lin.append((a, t.G_storage[0], t.G_loss[0], ""))
        except Exception as exc:  # a diverged run is the answer for that amplitude
            lin.append((a, math.nan, math.nan, f"{type(exc).__name__}: {str(exc)[:80]}"))
    ref = lin[0]
    say(f"linearity at omega = {w_lo:.3g} (athermal, 1 cycle after 2):\n")
    say.table(
        ["amplitude", "G'", "G''", "G' / G'(a/2) - 1", "G'' / G''(a/2) - 1", "note"],
        [
            [
                f"{a:g}",
                _fmt_g(gp),
                _fmt_g(gpp),
                f"{gp / ref[1] - 1:+.3%}",
                f"{gpp / ref[2] - 1:+.3%}",
                note,
            ]
            for a, gp, gpp, note in lin
        ],
    )
    for a, gp, gpp, _ in lin:
        rows.append(
            dict(part="B", case="linearity", omega=w_lo, amplitude=a, G_storage=gp, G_loss=gpp)
        )
    # the shared tangent with thermal members (one cycle at the lowest frequency)
    run = RunSpec(t_end=1.0, ensemble=B, seed=7)
    sc_shared = Scene(model=spec, integrator=integ_ath, run=run)
    try:
        t0 = time.perf_counter()
        oscillatory_moduli(sc_shared, [w_lo], amplitude=amp, cycles=1, transient=0)
        shared_note = f"ran ({time.perf_counter() - t0:.1f} s)"
    except Exception as exc:
        shared_note = f"failed: {type(exc).__name__}: {str(exc)[:120]}"
    say(
        f"thermal run with the shared tangent (B = {B}, omega = {w_lo:.3g}, 1 cycle): "
        f"{shared_note}; the thermal runs below linearise every member at every step.\n"
    )
    # pilot: half the amplitude, one cycle, at three frequencies
    integ_th = IntegratorSpec(type="implicit", dt=dt, theta=1.0, tangent="per-member")
    k_pilot = [0, n_omega - 1] if quick else [0, n_omega // 2, n_omega - 1]
    amp_p = 0.5 * amp
    sc_p = Scene(model=spec, integrator=integ_th, run=RunSpec(t_end=1.0, ensemble=B, seed=11))
    t0 = time.perf_counter()
    tab_p = oscillatory_moduli(sc_p, omegas[k_pilot], amplitude=amp_p, cycles=1, transient=1)
    t_pilot = time.perf_counter() - t0
    member_step = t_pilot / (len(k_pilot) * 2 * N * B)
    cs = []
    for j, k in enumerate(k_pilot):
        for se in (tab_p.G_storage_sem[j], tab_p.G_loss_sem[j]):
            cs.append(se**2 * B * amp_p**2 / G_ex[k].imag)
    # the mean: SE^2 is an unbiased variance estimate, its median is not (chi-square, B - 1 dof)
    c = float(np.mean(cs))
    c_fdt = 2 * BATH.kT / (math.pi * V)
    say(
        f"thermal pilot (per-member implicit theta = 1, B = {B}, amplitude {amp_p:g}, 1 cycle "
        f"after 1, omega = {', '.join(f'{omegas[k]:.3g}' for k in k_pilot)}): {t_pilot:.1f} s, "
        f"{member_step * 1e3:.2f} ms per member-step; SE^2 = c G''/(gamma_0^2 B cycles) with "
        f"c = {c:.3g} (mean of {len(cs)}; range {min(cs):.2g} .. {max(cs):.2g}; exact "
        f"dynamics: 2 kT / (pi V) = {c_fdt:.3g})\n"
    )
    # plan every frequency for the target, with a margin for the scatter of the SE estimate
    need = [1.3 * c * max(1 / g.imag, g.imag / g.real**2) / (amp * target) ** 2 for g in G_ex]
    cyc_plan = [max(1, math.ceil(x / B)) for x in need]
    transient = 1
    projected = sum((cy + transient) * N * B * member_step for cy in cyc_plan)
    reduced = projected > budget
    if reduced:
        # fewer cycles everywhere, the same share of each; the transient stays
        avail = budget - len(cyc_plan) * transient * N * B * member_step
        f = max(avail, 0.0) / (projected - len(cyc_plan) * transient * N * B * member_step)
        cyc_run = [max(1, int(cy * f)) for cy in cyc_plan]
    else:
        cyc_run = list(cyc_plan)
    say(
        f"plan for a relative SE <= {target:.0%}: cycles {cyc_plan} x B = {B}; projected "
        f"{projected:.0f} s"
        + (
            f" > budget {budget:.0f} s: ran cycles {cyc_run}, SE extrapolated by "
            "sqrt(cycles run / cycles planned)\n"
            if reduced
            else " (within the budget: run as planned)\n"
        )
    )
    t_th = 0.0
    table = []
    for k, (w, g) in enumerate(zip(omegas, G_ex, strict=True)):
        r = _thermal_point(
            spec, integ_th, w, g, "thermal oscillatory", B, 100 + k, amp, cyc_run[k], transient
        )
        wall, gp, gpp = r["wall_s"], r["G_storage"], r["G_loss"]
        sp, spp = r["G_storage_sem"], r["G_loss_sem"]
        t_th += wall
        scale = math.sqrt(cyc_run[k] / cyc_plan[k])
        r.update(
            cycles_planned=cyc_plan[k],
            wall_planned_s=wall * (cyc_plan[k] + transient) / (cyc_run[k] + transient),
            rel_se_storage_extrapolated=sp * scale / abs(gp) if reduced else "",
            rel_se_loss_extrapolated=spp * scale / abs(gpp) if reduced else "",
        )
        rows.append(r)
        table.append(
            [
                f"{w:.3g}",
                f"{gp:.4g} +- {sp:.2g}",
                f"{gpp:.4g} +- {spp:.2g}",
                f"{r['rel_se_storage']:.1%}",
                f"{r['rel_se_loss']:.1%}",
                f"{sp * scale / abs(gp):.1%}" if reduced else "-",
                f"{spp * scale / abs(gpp):.1%}" if reduced else "-",
                f"{B} x {cyc_run[k]}",
                f"{wall:.1f}",
                f"{r['wall_planned_s']:.1f}" if reduced else "-",
            ]
        )
    say(f"thermal oscillatory_moduli (amplitude {amp}, kT = 1): {t_th:.1f} s\n")
    say.table(
        [
            "omega",
            "G' +- SE",
            "G'' +- SE",
            "SE/G'",
            "SE/G''",
            "SE/G' extrap.",
            "SE/G'' extrap.",
            "B x cycles",
            "wall [s]",
            "wall planned [s] (extrap.)",
        ],
        table,
    )
    # the same curve by the subtraction technique: B_sub members, each run at +amplitude and
    # -amplitude with common noise, one cycle after one
    B_sub = 4
    t_sub = 0.0
    table = []
    for k, (w, g) in enumerate(zip(omegas, G_ex, strict=True)):
        r = _thermal_point(
            spec,
            integ_th,
            w,
            g,
            "thermal oscillatory, subtraction",
            B_sub,
            200 + k,
            amp,
            1,
            transient,
            subtraction=True,
        )
        wall, gp, gpp = r["wall_s"], r["G_storage"], r["G_loss"]
        sp, spp = r["G_storage_sem"], r["G_loss_sem"]
        t_sub += wall
        rows.append(r)
        table.append(
            [
                f"{w:.3g}",
                f"{gp:.4g} +- {sp:.2g}",
                f"{gpp:.4g} +- {spp:.2g}",
                f"{sp / abs(gp):.2%}",
                f"{spp / abs(gpp):.2%}",
                f"{wall:.1f}",
            ]
        )
    say(
        f"thermal oscillatory_moduli with subtraction=True (B = {B_sub}, +-{amp} with common "
        f"noise, 1 cycle after {transient}): {t_sub:.1f} s\n"
    )
    say.table(["omega", "G' +- SE", "G'' +- SE", "SE/G'", "SE/G''", "wall [s]"], table)
    sub = [r for r in rows if r["case"] == "thermal oscillatory, subtraction"]
    worst_sub = max(max(r["rel_se_storage"], r["rel_se_loss"]) for r in sub)
    th = [r for r in rows if r["case"] == "thermal oscillatory"]
    planned_total = sum(r["wall_planned_s"] for r in th)
    worst = max(
        max(r["rel_se_storage"], r["rel_se_loss"]) * math.sqrt(r["cycles"] / r["cycles_planned"])
        for r in th
    )
    # thermal linearity: the pilot at half the amplitude against the run, where both exist
    lin_th = []
    for j, k in enumerate(k_pilot):
        a, b = tab_p.G_storage[j], th[k]["G_storage"]
        se = math.hypot(tab_p.G_storage_sem[j], th[k]["G_storage_sem"])
        lin_th.append(f"omega = {omegas[k]:.3g}: {b / a - 1:+.2%} ({(b - a) / se:+.1f} SE)")
    say(
        f"thermal G' at amplitude {amp} against the pilot at {amp_p:g}: " + "; ".join(lin_th) + "\n"
    )
    # Green-Kubo: the correlation must be sampled at the fastest frequency's step and run for
    # many slowest relaxation times; a lower bound on its cost for one member
    tau1 = slowest_relaxation_time(m_th)
    gk = ""
    if tau1:
        steps = 20 * tau1 / dt
        gk = (
            f"Green-Kubo (not run): tau_1 = {tau1:.3g}; a run of 20 tau_1 (t_max = 5 tau_1) at "
            f"dt = {dt:.3g} is {steps:.2g} steps, {steps * member_step / 3600:.2g} h per member "
            "at the measured member-step cost, before any error-bar sizing"
        )
        say(gk + "\n")
    info = dict(
        omegas=omegas,
        w_grid=w_grid,
        G_grid=G_grid,
        dt=dt,
        t_exact=t_exact_grid,
        t_ath=t_ath,
        t_pilot=t_pilot,
        t_thermal=t_th,
        t_sub=t_sub,
        worst_sub=worst_sub,
        B_sub=B_sub,
        planned_total=planned_total,
        reduced=reduced,
        worst=worst,
        target=target,
        c=c,
        c_fdt=c_fdt,
        member_step=member_step,
        shared_note=shared_note,
        gk=gk,
        n_el=m_th.n_elements,
        B=B,
        amp=amp,
    )
    return rows, info


# -- outputs --------------------------------------------------------------------------------------
def plot(rows_a, rows_b, info_b, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11.5, 4.6))
    timed = [r for r in rows_a if np.isfinite(r["s_per_step"])]
    labels = [
        f"{r['case'].replace('implicit theta=1, ', 'implicit ')}\nB = {r['B']}, dt = {r['dt']:.2g}"
        for r in timed
    ]
    colors = ["0.7" if r.get("diverged_at") not in ("", None) else "C0" for r in timed]
    ax1.bar(range(len(timed)), [r["el_steps_per_s"] for r in timed], color=colors)
    ax1.axhline(TARGET_RATE, color="C3", ls="--", label="target 3e5")
    ax1.bar([0], [0], color="0.7", label="diverged (non-finite) within 100 steps")
    ax1.set_xticks(range(len(timed)), labels, fontsize=6.5, rotation=20, ha="right")
    ax1.set_yscale("log")
    ax1.set_ylabel("element-steps / s")
    ax1.set_title(f"3D periodic network, {rows_a[0]['elements']} elements, kT = 1", fontsize=9)
    ax1.legend(fontsize=7)
    w, G = info_b["w_grid"], info_b["G_grid"]
    ax2.loglog(w, G.real, color="0.4", lw=1, label="G' exact (T = 0)")
    ax2.loglog(w, G.imag, color="0.4", lw=1, ls=":", label="G'' exact (T = 0)")
    ath = [r for r in rows_b if r["case"] == "athermal oscillatory"]
    th = [r for r in rows_b if r["case"] == "thermal oscillatory"]
    for key, col, name in (("G_storage", "C0", "G'"), ("G_loss", "C3", "G''")):
        ax2.plot(
            [r["omega"] for r in ath],
            [r[key] for r in ath],
            "x",
            color=col,
            label=f"{name} oscillatory, T = 0",
        )
    ext = info_b["reduced"]
    for key, col, name in (("storage", "C0", "G'"), ("loss", "C3", "G''")):
        se = [
            r[f"G_{key}_sem"] * (math.sqrt(r["cycles"] / r["cycles_planned"]) if ext else 1.0)
            for r in th
        ]
        ax2.errorbar(
            [r["omega"] for r in th],
            [r[f"G_{key}"] for r in th],
            yerr=se,
            fmt="o",
            mfc="none",
            color=col,
            capsize=3,
            label=f"{name} oscillatory, kT = 1" + (" (SE extrapolated)" if ext else ""),
        )
    sub = [r for r in rows_b if r["case"] == "thermal oscillatory, subtraction"]
    for key, col, name in (("storage", "C0", "G'"), ("loss", "C3", "G''")):
        ax2.errorbar(
            [r["omega"] * 1.08 for r in sub],
            [r[f"G_{key}"] for r in sub],
            yerr=[r[f"G_{key}_sem"] for r in sub],
            fmt="s",
            ms=3,
            color=col,
            capsize=2,
            label=f"{name} subtraction, kT = 1, B = {info_b['B_sub']} (shifted x1.08)",
        )
    ax2.set_xlim(info_b["omegas"][0] / 10, info_b["omegas"][-1] * 10)
    shown = (w > info_b["omegas"][0] / 10) & (w < info_b["omegas"][-1] * 10)
    ax2.set_ylim(0.5 * min(G.real[shown].min(), G.imag[shown].min()), 2 * G.real.max())
    ax2.set_xlabel(r"$\omega$ [rad / time]")
    ax2.set_ylabel("G', G'' [kT / L^2]")
    ax2.set_title(
        f"2D periodic network W = 3 L, {info_b['n_el']} elements, amplitude {info_b['amp']}",
        fontsize=9,
    )
    ax2.legend(fontsize=6.5)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_csv(rows, path):
    fields = list(dict.fromkeys(k for r in rows for k in r))
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields, restval="")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


def summary(rows_a, info_a, info_b, quick, wall) -> list[str]:
    """The paragraph of the markdown report: what was measured, where, and the verdicts."""
    shared1 = rows_a[0]
    best = max(
        (r for r in rows_a if np.isfinite(r["s_per_step"]) and r.get("diverged_at") == ""),
        key=lambda r: r["el_steps_per_s"],
    )
    top = ", ".join(f"`{w}` ({s:.0%})" for w, s, _, _ in info_a["profile"])
    met = best["el_steps_per_s"] >= TARGET_RATE
    verdict = (
        f"meets the 3e5 element-steps/s target ({best['el_steps_per_s']:.3g})"
        if met
        else f"misses the 3e5 element-steps/s target by a factor "
        f"{TARGET_RATE / best['el_steps_per_s']:.2f} ({best['el_steps_per_s']:.3g})"
    )
    b = info_b
    thermal = (
        f"the thermal curve at amplitude {b['amp']} with B = {b['B']} took {b['t_thermal']:.0f} s "
        f"(plus a {b['t_pilot']:.0f} s pilot); its largest relative SE is {b['worst']:.1%}"
        if not b["reduced"]
        else f"the thermal curve for SE <= {b['target']:.0%} was projected at "
        f"{b['planned_total']:.0f} s, over the budget, so a reduced run ({b['t_thermal']:.0f} s) "
        f"was made and its SE extrapolated to the planned cycles (largest: {b['worst']:.1%}; "
        "extrapolated, not measured)"
    )
    em = next(r for r in rows_a if r["case"] == "euler-maruyama")
    mh = next(r for r in rows_a if r["case"].startswith("metropolis"))
    # cost per unit of simulated time decides, not cost per step: member time per wall second
    rec = max(
        (r for r in rows_a if np.isfinite(r["s_per_step"]) and r.get("diverged_at") == ""),
        key=lambda r: r["B"] * r["sim_time_per_wall_s"],
    )
    others = (
        f"euler-maruyama needs dt <= {em['explicit_limit']:.2g}, "
        f"{DT_PAPER / (0.5 * em['explicit_limit']):.2g} x more steps at half its limit"
        + (f" ({em['note']})" if em.get("note") else "")
        + "; metropolis: "
        + (mh["note"] if mh.get("note") else f"{mh['s_per_step']:.2f} s/step")
    )
    s8 = next(r for r in rows_a if r["B"] == 8 and r["dt"] == DT_PAPER)
    s8_small = next(r for r in rows_a if r["B"] == 8 and r["dt"] < DT_PAPER)
    cost8 = s8 if np.isfinite(s8["s_per_step"]) else s8_small
    s8_note = (
        f"The shared tangent with B = 8 costs {cost8['s_per_step'] / shared1['s_per_step']:.2f}"
        f" x the B = 1 step ({cost8['el_steps_per_s']:.3g} element-steps/s, "
        f"{cost8['el_steps_per_s'] / TARGET_RATE:.2f} x the target), but at the paper's dt it "
        + (
            f"diverged at step {s8['diverged_at']} (each thermal member's tangent departs from "
            "the ensemble mean's, and the difference is treated explicitly); at a tenth of it "
            + (
                f"it diverged at step {s8_small['diverged_at']}."
                if s8_small["diverged_at"] != ""
                else f"it stayed finite over {s8_small['steps_run']} steps."
            )
            if s8["diverged_at"] != ""
            else f"stayed finite over {s8['steps_run']} steps."
        )
    )
    return [
        f"Machine: {os.cpu_count()} CPU cores ({platform.machine()}, shared with other work), "
        f"no GPU; one BLAS thread; Python {platform.python_version()}, numpy "
        f"{np.__version__}, scipy {scipy.__version__}, femld {femld.__version__}"
        + (" (--quick)" if quick else "")
        + f"; {wall / 60:.1f} min in all.",
        "",
        f"Part A times one step of each integrator on a {info_a['n_el']}-element welded 3D "
        "periodic network with a bath (best of 3 repeats of a few steps, set-up reported "
        f"apart). The best throughput among runs that stayed finite, {best['case']} with "
        f"B = {best['B']} at dt = {best['dt']:.3g}, {verdict}. {s8_note} "
        f"Recommended, by member time per wall second (cost per simulated time, not per "
        f"step): {rec['case']} with B = {rec['B']} at dt = {rec['dt']:.3g} "
        f"({rec['B'] * rec['sim_time_per_wall_s']:.3g} time units per wall second, "
        f"{rec['el_steps_per_s']:.3g} element-steps/s). {others}. "
        f"What dominates the shared step (cProfile, own time): {top}.",
        "",
        f"Part B measures G', G'' at {len(b['omegas'])} frequencies on the paper's density in a "
        f"periodic cell: the exact T = 0 spectrum ({b['t_exact']:.2f} s), athermal oscillatory "
        f"shear against it ({b['t_ath']:.1f} s), a linearity check, and {thermal}. "
        f"With the subtraction technique (each member at +-amplitude with common noise, "
        f"B = {b['B_sub']}, one cycle) the same curve took {b['t_sub']:.0f} s with a largest "
        f"relative SE of {b['worst_sub']:.1%}. "
        f"Thermal member-step: {b['member_step'] * 1e3:.2f} ms (per-member tangent; the shared "
        f"tangent with thermal members: {b['shared_note'][:70]}).",
    ]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1.2e3-element 3D network, 5 frequencies")
    ap.add_argument("--csv", default="benchmarks/bench_periodic.csv")
    ap.add_argument("--md", default="benchmarks/bench_periodic.md")
    ap.add_argument("--plot", default="benchmarks/bench_periodic.png")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    say = Report()
    with threadpool_limits(limits=1, user_api="blas"):
        rows_a, info_a = part_a(args.quick, say)
        rows_b, info_b = part_b(args.quick, say)
    wall = time.perf_counter() - t_start
    say(f"total wall time {wall:.0f} s")
    for p in (args.csv, args.md, args.plot):
        Path(p).parent.mkdir(parents=True, exist_ok=True)
    write_csv(rows_a + rows_b, args.csv)
    plot(rows_a, rows_b, info_b, args.plot)
    head = [
        "# Periodic networks: step cost in 3D and a thermal G'/G'' curve in 2D",
        "",
        "Written by `benchmarks/bench_periodic.py`"
        + (" --quick" if args.quick else "")
        + " (what is timed: see its docstring).",
        "",
    ]
    text = head + summary(rows_a, info_a, info_b, args.quick, wall) + [""] + say.lines
    Path(args.md).write_text("\n".join(text) + "\n")


if __name__ == "__main__":
    main()
