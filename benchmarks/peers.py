"""femld against established Brownian-dynamics simulators, same machine, same run.

Case (Fig. 3): a hinged-hinged filament, L = 1, EI = 100, kT = 1 (Lp = 100 L), transverse drag
per length xi = 1; observable <w(L/2)^2>, theory kT L^3 / (48 EI) = 1/4800.  For each simulator:
the measured value against theory, and the wall time to reach +/-2 % (95 %) on it, i.e.
|bias| + 1.96 SE <= 2 %, extrapolated from a measured run with SE ~ 1/sqrt(T).

Simulators (the peers are optional and never femld dependencies):

* femld, its best setting from ``accuracy_vs_cost.py`` (implicit theta = 0.5, consistent noise,
  dt = tau_1, n = 10, ensemble 1024) and its paper scheme (Euler-Maruyama, element noise,
  dt = 0.5 x explicit limit, n = 10).  Bias exact (discrete Lyapunov), time from the exact
  asymptotic variance of the chain (see ``accuracy_vs_cost.linear_point``).
* OpenMM ``BrownianIntegrator`` (CPU platform, 1 thread) on a bead-spring worm-like chain: N + 1
  beads, b = L / N, harmonic bonds, bending energy (EI / b)(1 + cos theta) per joint
  (= EI theta_dev^2 / (2 b) for small deflection), bead friction xi b, bead 0 fixed (mass 0),
  bead N a roller (restrained in y, z, free along x: the linear hinged-hinged problem without
  the tension a fixed end-to-end distance would induce).  Run in 3D; both transverse
  components, relative to the chord, give two samples of the 2D quantity.  Units: nm, ps,
  kJ/mol with T chosen so kT = 1 kJ/mol; mass m_i = friction_i (amu) and friction 1/ps so that
  OpenMM's m gamma equals the bead drag.  Replicas are independent chains in one System; the
  SE comes from the spread of the replicas' time averages.  Runs start from the bead model's
  exact linear equilibrium (plus a 0.2 tau_1 burn-in), like femld's runs.
* Cytosim: only its import is checked (``cytosim2D``); see peers_results.md for why no run.

Usage (run with the peers venv; femld parts run in a subprocess with femld's venv)::

    PEERS_VENV/bin/python benchmarks/peers.py [--quick] [--femld-python PATH]

PEERS_VENV is a separate environment with ``openmm`` (and optionally ``cytosim``); the peers are
never femld dependencies.  The femld parts run in a subprocess with ``--femld-python``
(default: the repository's ``.venv``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
EI, KT, XI, L = 100.0, 1.0, 1.0, 1.0
TAU1 = XI * L**4 / (np.pi**4 * EI)
W2 = KT * L**3 / (48 * EI)
TARGET = 0.02
# Fig. 4
EA4 = 1e6
EPS_C0 = np.pi**2 * EI / (EA4 * L**2)
F_C0 = np.pi**2 * EI / L**2
F4_THEORY = {2: 1.2555, 3: 0.7784}


def t_target(wall, sem_rel, bias):
    """Wall time for |bias| + 1.96 SE <= TARGET, from a run of `wall` seconds with SE sem_rel."""
    if not np.isfinite(bias) or abs(bias) >= TARGET:
        return np.inf
    return wall * (1.96 * sem_rel / (TARGET - abs(bias))) ** 2


# --------------------------------------------------------------------------- femld worker
def femld_worker(quick: bool) -> list[dict]:
    sys.path.insert(0, str(HERE))
    import accuracy_vs_cost as avc

    import femld
    from femld.timestep import time_scales

    avc.TARGET = TARGET  # its t_for_1pct_s is then the time for +/-2 %
    rows = []
    n = 10
    B = 256 if quick else 1024
    t_sim = (20 if quick else 100) * TAU1
    r = avc.linear_point("femld implicit th=0.5", n, "consistent", "implicit", TAU1, 0.5, B, t_sim)
    rows.append(r)
    sc = femld.Scene.model_validate(avc.filament(n, "element", "euler-maruyama", 1e-30))
    dt = 0.5 * time_scales(sc.compile()).explicit_limit
    B = 64
    t_em = (0.05 if quick else 0.2) * TAU1
    r = avc.linear_point("femld EM (paper)", n, "element", "euler-maruyama", dt, 0.5, B, t_em)
    rows.append(r)
    # one-off setup cost of the best setting (scene validation, compile, integrator factorization)
    from femld.api import build_integrator

    t0 = time.perf_counter()
    sc = femld.Scene.model_validate(avc.filament(n, "consistent", "implicit", TAU1, 0.5, 1024))
    build_integrator(sc.compile(), sc.integrator)
    setup = time.perf_counter() - t0
    out = []
    for r in rows:
        out.append(
            {
                "sim": r["label"],
                "n": n,
                "ensemble": r["ensemble"],
                "dt_over_tau1": r["dt_over_tau1"],
                "steps": r["steps"],
                "T_member_tau1": r["steps"] * r["dt_over_tau1"],
                "wall_s": r["wall_s"],
                "value_rel": r["value_rel"],
                "sem_rel": r["sem_rel"],
                "bias_rel": r["bias_rel_exact"],
                "bias_kind": "exact (discrete Lyapunov)",
                "t2_s": r["t_for_1pct_s"],
                "t2_how": "exact asymptotic variance x measured cost/step",
                "setup_s": setup,
            }
        )
    return out


def femld_fig4_worker(quick: bool) -> list[dict]:
    """Fig. 4 point with femld: implicit theta = 0.5, dt = 0.003 tau_1 (accuracy_vs_cost part B)."""
    sys.path.insert(0, str(HERE.parent / "examples"))
    from fig4_buckling import buckling_scene

    import femld
    from femld.theory.buckling import discrete_axial_force, hinged_beam_matrices

    out = []
    n, B = 4, 32
    T, burn = (6 if quick else 20) * TAU1, 4 * TAU1
    Kb, G = hinged_beam_matrices(n, L, EI)
    for dim in (2, 3):
        d = buckling_scene(3.0, dim, n, "consistent", 1.0, T, burn, B, seed=11 + dim)
        dt = 0.003 * TAU1
        d["integrator"] = {"type": "implicit", "theta": 0.5, "dt": dt}
        d["run"]["sample_every"] = max(1, int(0.01 * TAU1 / dt))
        t0 = time.perf_counter()
        res = femld.run_scene(femld.Scene.model_validate(d))
        wall = time.perf_counter() - t0
        o = res.summary["observables"]["axial_force"]
        th_d = discrete_axial_force(3.0 * EPS_C0, Kb, G, EA4, L, KT, dim=dim) / F_C0
        out.append(
            {
                "sim": f"femld implicit th=0.5 n={n} Fig.4 {dim}D",
                "dim": dim,
                "n": n,
                "ensemble": B,
                "dt_over_tau1": dt / TAU1,
                "steps": res.summary["steps"],
                "T_burn_tau1": burn / TAU1,
                "T_member_tau1": (T - burn) / TAU1 if T > burn else T / TAU1,
                "wall_s": wall,
                "F_over_Fc0": o["mean"] / F_C0,
                "sem": o["sem"] / F_C0,
                "theory": F4_THEORY[dim],
                "theory_discrete": th_d,
                "rel_err": o["mean"] / F_C0 / F4_THEORY[dim] - 1.0,
            }
        )
    return out


# --------------------------------------------------------------------------- OpenMM worker
def bead_w2_theory(N: int, dt: float = 0.0) -> float:
    """<w_mid^2> of the linear bead model, K = EI / b^3 D^T D, D = tridiag(1,-2,1), including the
    Euler-Maruyama step's stationary variance kT / (zeta lam (1 - lam dt / 2)) per mode."""
    b = L / N
    D = np.diag(-2.0 * np.ones(N - 1)) + np.diag(np.ones(N - 2), 1) + np.diag(np.ones(N - 2), -1)
    zeta = XI * b
    lam, V = np.linalg.eigh(EI / b**3 * D.T @ D / zeta)
    var = KT / (zeta * lam * (1 - lam * dt / 2))
    return float((V[N // 2 - 1] ** 2 * var).sum())


def openmm_worker(N: int, R: int, t_prod_tau1: float, seed: int = 1, dt_frac: float = 0.5):
    import openmm as mm
    import openmm.unit as u

    R_gas = u.MOLAR_GAS_CONSTANT_R.value_in_unit(u.kilojoule_per_mole / u.kelvin)
    T_K = KT / R_gas  # kT = 1 kJ/mol
    b = L / N
    zeta = XI * b
    ks = 4 * EI / b**3  # axial rate 4 ks / zeta = bending rate 16 EI / (xi b^4)
    kr = ks  # roller restraint kr (y^2 + z^2) on bead N (friction zeta / 2): same rate
    lam = max(16 * EI / (XI * b**4), 4 * ks / zeta, 4 * kr / zeta)
    dt = dt_frac / lam  # 1/4 of Euler-Maruyama's stability limit 2 / lam
    system = mm.System()
    for _r in range(R):
        for i in range(N + 1):
            system.addParticle(0.0 if i == 0 else (zeta / 2 if i == N else zeta))
    bonds = mm.HarmonicBondForce()
    bend = mm.CustomCompoundBondForce(
        3,
        "kb*(1+((x1-x2)*(x3-x2)+(y1-y2)*(y3-y2)+(z1-z2)*(z3-z2))"
        "/(distance(p1,p2)*distance(p2,p3)))",
    )
    bend.addGlobalParameter("kb", EI / b)
    roll = mm.CustomExternalForce("kr*(y^2+z^2)")
    roll.addGlobalParameter("kr", kr)
    for r in range(R):
        o = r * (N + 1)
        for i in range(N):
            bonds.addBond(o + i, o + i + 1, b, ks)
        for i in range(1, N):
            bend.addBond([o + i - 1, o + i, o + i + 1], [])
        roll.addParticle(o + N, [])
    for f in (bonds, bend, roll):
        system.addForce(f)
    integ = mm.BrownianIntegrator(T_K, 1.0, dt)
    integ.setRandomNumberSeed(seed)
    plat = mm.Platform.getPlatformByName("CPU")
    ctx = mm.Context(system, integ, plat, {"Threads": "1"})
    # start from the bead model's exact linear equilibrium (transverse), straight axially
    rng = np.random.default_rng(seed)
    Dm = np.diag(-2.0 * np.ones(N - 1)) + np.diag(np.ones(N - 2), 1) + np.diag(np.ones(N - 2), -1)
    C = KT * b**3 / EI * np.linalg.inv(Dm.T @ Dm)
    Lc = np.linalg.cholesky(C)
    pos = np.zeros((R, N + 1, 3))
    pos[:, :, 0] = np.arange(N + 1) * b
    for c in (1, 2):
        pos[:, 1:N, c] = (Lc @ rng.standard_normal((N - 1, R))).T
    ctx.setPositions(pos.reshape(-1, 3))
    m = N // 2
    stride = max(1, int(round(0.1 * TAU1 / dt)))
    n_burn = max(1, int(round(0.2 * TAU1 / dt)))
    n_samp = max(2, int(round(t_prod_tau1 * TAU1 / (stride * dt))))
    t0 = time.perf_counter()
    integ.step(n_burn)
    t_burn = time.perf_counter() - t0
    acc = np.zeros(R)
    t0 = time.perf_counter()
    for _ in range(n_samp):
        integ.step(stride)
        p = ctx.getState(getPositions=True).getPositions(asNumpy=True)._value
        p = np.asarray(p).reshape(R, N + 1, 3)
        w = p[:, m, 1:] - 0.5 * (p[:, 0, 1:] + p[:, N, 1:])
        acc += 0.5 * (w**2).sum(axis=1)
    wall = time.perf_counter() - t0
    means = acc / n_samp
    val = means.mean() / W2
    sem = means.std(ddof=1) / np.sqrt(R) / W2
    disc = bead_w2_theory(N, dt) / W2 - 1.0
    return {
        "sim": f"OpenMM Brownian N={N}",
        "n": N,
        "ensemble": R,
        "dt_over_tau1": dt / TAU1,
        "steps": n_samp * stride,
        "T_member_tau1": n_samp * stride * dt / TAU1,
        "wall_s": wall,
        "burn_in_wall_s": t_burn,
        "value_rel": val,
        "sem_rel": sem,
        "bias_rel": disc,
        "bias_kind": "exact for the linear bead model (bead discretization + EM step)",
        "t2_s": t_target(wall, sem, disc),
        "t2_how": "measured SE (replica time averages) x sqrt(T) extrapolation",
        "openmm": mm.__version__,
        "ks": ks,
        "EA": ks * b,
    }


def openmm_fig4_worker(dim: int, N: int, R: int, t_burn_tau1: float, t_prod_tau1: float, seed=2):
    """Fig. 4 point: both ends fixed at distance L (1 - 3 eps_c0), EA L / kT = 1e6 bonds."""
    import openmm as mm
    import openmm.unit as u

    R_gas = u.MOLAR_GAS_CONSTANT_R.value_in_unit(u.kilojoule_per_mole / u.kelvin)
    b = L / N
    zeta = XI * b
    ks = EA4 / b
    lam = max(16 * EI / (XI * b**4), 4 * ks / zeta)
    dt = 0.5 / lam
    eps = 3 * EPS_C0
    system = mm.System()
    for _r in range(R):
        for i in range(N + 1):
            system.addParticle(0.0 if i in (0, N) else zeta)
    bonds = mm.HarmonicBondForce()
    bend = mm.CustomCompoundBondForce(
        3,
        "kb*(1+((x1-x2)*(x3-x2)+(y1-y2)*(y3-y2)+(z1-z2)*(z3-z2))"
        "/(distance(p1,p2)*distance(p2,p3)))",
    )
    bend.addGlobalParameter("kb", EI / b)
    for r in range(R):
        o = r * (N + 1)
        for i in range(N):
            bonds.addBond(o + i, o + i + 1, b, ks)
        for i in range(1, N):
            bend.addBond([o + i - 1, o + i, o + i + 1], [])
    system.addForce(bonds)
    system.addForce(bend)
    if dim == 2:  # keep the chain in the x-y plane: the 2D problem
        zr = mm.CustomExternalForce("kz*z^2")
        zr.addGlobalParameter("kz", ks)
        for p in range(R * (N + 1)):
            zr.addParticle(p, [])
        system.addForce(zr)
    integ = mm.BrownianIntegrator(KT / R_gas, 1.0, dt)
    integ.setRandomNumberSeed(seed)
    ctx = mm.Context(system, integ, mm.Platform.getPlatformByName("CPU"), {"Threads": "1"})
    # start buckled in the first mode with the amplitude that conserves the contour length
    s = np.arange(N + 1) * b
    amp = 2 * L / np.pi * np.sqrt(max(eps - EPS_C0, 0.0))
    rng = np.random.default_rng(seed)
    pos = np.zeros((R, N + 1, 3))
    pos[:, :, 0] = s * (1 - eps)
    phi = rng.uniform(0, 2 * np.pi, R) if dim == 3 else rng.choice([0.0, np.pi], R)
    shape = amp * np.sin(np.pi * s / L)
    pos[:, :, 1] = np.cos(phi)[:, None] * shape
    pos[:, :, 2] = np.sin(phi)[:, None] * shape
    ctx.setPositions(pos.reshape(-1, 3))
    n_burn = int(round(t_burn_tau1 * TAU1 / dt))
    stride = max(1, int(round(0.02 * TAU1 / dt)))
    n_samp = max(2, int(round(t_prod_tau1 * TAU1 / (stride * dt))))
    t0 = time.perf_counter()
    integ.step(n_burn)
    acc = np.zeros(R)
    for _ in range(n_samp):
        integ.step(stride)
        fr = ctx.getState(getForces=True).getForces(asNumpy=True)._value
        fr = np.asarray(fr).reshape(R, N + 1, 3)
        acc += 0.5 * (fr[:, N, 0] - fr[:, 0, 0])  # outward push on the ends = compression
    wall = time.perf_counter() - t0
    means = acc / n_samp / F_C0
    val, sem = means.mean(), means.std(ddof=1) / np.sqrt(R)
    th = F4_THEORY[dim]
    return {
        "sim": f"OpenMM Brownian N={N} Fig.4 {dim}D",
        "dim": dim,
        "n": N,
        "ensemble": R,
        "dt_over_tau1": dt / TAU1,
        "steps": n_burn + n_samp * stride,
        "T_burn_tau1": t_burn_tau1,
        "T_member_tau1": n_samp * stride * dt / TAU1,
        "wall_s": wall,
        "F_over_Fc0": val,
        "sem": sem,
        "theory": th,
        "rel_err": val / th - 1.0,
        "theory_discrete": np.nan,
    }


# --------------------------------------------------------------------------- Cytosim
def cytosim_worker() -> dict:
    """Cytosim's pip package installs the modules ``cytosim2D`` / ``cytosim3D``."""
    try:
        import cytosim2D  # noqa: F401
    except Exception as exc:  # pragma: no cover - depends on the optional install
        return {"sim": "Cytosim", "error": f"import cytosim2D failed: {exc!r}"}
    return {
        "sim": "Cytosim",
        "error": "cytosim2D imports, but no working measurement harness was finished in the "
        "time box (see peers_results.md)",
    }


# --------------------------------------------------------------------------- driver
def run_sub(python: str, args: list[str]) -> list[dict]:
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    cmd = [python, str(Path(__file__).resolve()), *args]
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    if out.returncode != 0:
        return [{"sim": " ".join(args), "error": out.stderr.strip().splitlines()[-1:]}]
    return json.loads(out.stdout.strip().splitlines()[-1])


def fmt(x, f="{:.3g}"):
    return "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f.format(x)


def print_table(rows):
    hdr = (
        f"{'simulator':24s} {'n':>3s} {'B':>5s} {'dt/tau1':>9s} {'T/tau1':>7s} {'wall s':>8s} "
        f"{'<w2>/theory':>12s} {'SE':>7s} {'bias':>8s} {'t(+/-2%) s':>11s}"
    )
    print(hdr)
    print("-" * len(hdr))
    lines = [hdr, "-" * len(hdr)]
    for r in rows:
        if "error" in r:
            line = f"{r['sim']:24s}  not run: {r['error']}"
        else:
            line = (
                f"{r['sim']:24s} {r['n']:3d} {r['ensemble']:5d} {r['dt_over_tau1']:9.3g} "
                f"{r['T_member_tau1']:7.3g} {r['wall_s']:8.2f} {r['value_rel']:12.4f} "
                f"{r['sem_rel']:7.4f} {r['bias_rel']:+8.4f} {fmt(r['t2_s']):>11s}"
            )
        print(line)
        lines.append(line)
    return lines


def plot(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sel = [r for r in rows if "error" not in r and np.isfinite(r["t2_s"])]
    fig, ax = plt.subplots(figsize=(8, 3.8))
    ax.barh([r["sim"] for r in sel], [r["t2_s"] for r in sel], color="C0")
    for i, r in enumerate(sel):
        ax.text(r["t2_s"], i, f" {r['t2_s']:.3g} s", va="center", fontsize=8)
    ax.set_xscale("log")
    ax.set_xlabel(r"wall time to $\pm 2\,\%$ (95 %) on $\langle w(L/2)^2\rangle$ [s], 1 core")
    ax.set_title("Fig. 3 filament (Lp = 100 L), same machine, same run", fontsize=10)
    skipped = [r["sim"] for r in rows if "error" in r or not np.isfinite(r["t2_s"])]
    if skipped:
        ax.text(
            0.01,
            -0.28,
            "not reachable / not run: " + ", ".join(skipped),
            transform=ax.transAxes,
            fontsize=7,
        )
    ax.invert_yaxis()
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    default_py = HERE.parent / ".venv" / "bin" / "python"
    ap.add_argument(
        "--femld-python", default=str(default_py) if default_py.exists() else sys.executable
    )
    ap.add_argument("--no-fig4", action="store_true")
    ap.add_argument("--plot", default=str(HERE / "peers.png"))
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    q = a.quick
    if a.worker == "femld":
        print(json.dumps(femld_worker(q)))
        return
    if a.worker == "openmm":
        res = [openmm_worker(10, 32 if q else 128, 5 if q else 20)]
        res.append(openmm_worker(20, 16 if q else 64, 1 if q else 3))
        print(json.dumps(res))
        return
    if a.worker == "femld4":
        print(json.dumps(femld_fig4_worker(q)))
        return
    if a.worker == "openmm4":
        res = [
            openmm_fig4_worker(d, 10, 8 if q else 32, 0.5 if q else 1.0, 0.5 if q else 2)
            for d in (2, 3)
        ]
        print(json.dumps(res))
        return
    if a.worker == "cytosim":
        print(json.dumps([cytosim_worker()]))
        return
    flag = ["--quick"] if q else []
    print(
        f"# {platform.node()} {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"
    )
    rows = run_sub(a.femld_python, ["--worker", "femld", *flag])
    rows += run_sub(sys.executable, ["--worker", "openmm", *flag])
    rows += run_sub(sys.executable, ["--worker", "cytosim", *flag])
    lines = print_table(rows)
    rows4 = []
    if not a.no_fig4:
        rows4 = run_sub(a.femld_python, ["--worker", "femld4", *flag])
        rows4 += run_sub(sys.executable, ["--worker", "openmm4", *flag])
    if rows4:
        print(
            "\nFig. 4 point, eps = 3 eps_c0, EA L/kT = 1e6; t(2%) = production wall x "
            "(1.96 SE / 2 %)^2, statistics only:"
        )
        for r in rows4:
            if "error" in r:
                print(f"  {r['sim']}: not run: {r['error']}")
                continue
            tb, tp = r["T_burn_tau1"], r["T_member_tau1"]
            r["t2_s"] = (
                r["wall_s"] * tp / (tb + tp) * (1.96 * r["sem"] / r["F_over_Fc0"] / TARGET) ** 2
            )
            print(
                f"  {r['sim']:34s} <F>/F_c0 = {r['F_over_Fc0']:.4f} +/- {r['sem']:.4f} "
                f"(theory {r['theory']}, discrete {fmt(r['theory_discrete'], '{:.4f}')}) "
                f"rel err {r['rel_err']:+.3f}; B={r['ensemble']} "
                f"dt={r['dt_over_tau1']:.3g} tau1, burn {tb:g} + {tp:.3g} tau1, "
                f"wall {r['wall_s']:.1f} s, t(2%) {r['t2_s']:.3g} s"
            )
    if a.json:
        Path(a.json).write_text(json.dumps({"fig3": rows, "fig4": rows4}, indent=1))
    if a.plot:
        plot(rows, a.plot)
    return rows, rows4, lines


if __name__ == "__main__":
    main()
