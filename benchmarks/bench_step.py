"""Cost of one integrator step: microseconds per step and element-steps per second.

Sweeps the number of elements n and the ensemble width B for the linear hinged filament with
thermal noise (element noise, the paper's Euler-Maruyama step at half its stability limit) and
prints a table; ``--csv`` and ``--plot`` write the table and a figure.

Targets (linear path, Euler-Maruyama): >= 5e6 element-steps/s for n = 10 with B = 1024 and
>= 2e5 for a single trajectory of n = 10.

Usage::

    python benchmarks/bench_step.py [--budget 0.5] [--csv out.csv] [--plot out.png]
"""

from __future__ import annotations

import argparse
import csv
import time

import femld
from femld.api import build_integrator
from femld.timestep import time_scales


def scene(
    n: int,
    B: int,
    noise: str = "element",
    integrator: str = "euler-maruyama",
    dim: int = 2,
    EA: float | None = None,
    **opts,
):
    mat = {"EI": 100.0} if EA is None else {"EI": 100.0, "EA": EA}
    return femld.Scene.model_validate(
        {
            "model": {
                "dimension": dim,
                "element": "beam2d" if dim == 2 else "beam3d",
                "bath": {"kT": 1.0, "xi": 1.0, "noise": noise},
                "filaments": [
                    {
                        "id": "f",
                        "points": [[0.0] * dim, [1.0] + [0.0] * (dim - 1)],
                        "n_elements": n,
                        "material": mat,
                    }
                ],
                "supports": [
                    {"type": "hinge", "filament": "f", "at": "start"},
                    {"type": "hinge", "filament": "f", "at": "end"},
                ],
            },
            "integrator": {"type": integrator, "dt": 1.0, **opts},
            "run": {"t_end": 1.0, "ensemble": B},
        }
    )


def time_steps(integ, model, B: int, budget: float) -> float:
    """Seconds per step, from repeated advances totalling at least ``budget`` seconds."""
    from femld.integrators.base import State

    st = State.initial(model, B, seed=0)
    st = integ.advance(st, 10)  # warm-up
    n, elapsed = 10, 0.0
    while elapsed < budget:
        t0 = time.perf_counter()
        st = integ.advance(st, n)
        elapsed_n = time.perf_counter() - t0
        elapsed += elapsed_n
        per = elapsed_n / n
        n = min(max(int(0.3 * budget / max(per, 1e-9)), 10), 200_000)
    return per


def measure(
    n: int, B: int, budget: float, integrator="euler-maruyama", frac=0.5, dim=2, EA=None
) -> dict:
    sc = scene(n, B, integrator=integrator, dim=dim, EA=EA)
    model = sc.compile()
    ts = time_scales(model)
    # explicit schemes at frac x their limit; the implicit one at 0.1 tau_1
    dt = frac * ts.explicit_limit if integrator != "implicit" else 0.1 * ts.tau_1
    spec = sc.integrator.model_copy(update={"dt": dt})
    integ = build_integrator(model, spec)
    per = time_steps(integ, model, B, budget)
    return {
        "integrator": integrator,
        "path": "linear" if EA is None else "von Karman",
        "dim": dim,
        "n_elements": n,
        "ensemble": B,
        "us_per_step": per * 1e6,
        "element_steps_per_s": n * B / per,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=float, default=0.5, help="seconds of timing per cell")
    ap.add_argument("--csv", default=None)
    ap.add_argument("--plot", default=None)
    args = ap.parse_args(argv)
    rows = []
    print(
        f"{'integrator':16s} {'path':11s} {'dim':>3s} {'n':>6s} {'B':>6s} {'us/step':>12s} "
        f"{'element-steps/s':>16s} {'vs linear':>9s}"
    )
    em = "euler-maruyama"
    cases = [(em, 2, None, n, B) for n in (10, 100, 1000) for B in (1, 64, 1024)]
    cases += [(em, d, 1e6, n, B) for d in (2, 3) for n in (10, 100) for B in (1, 1024)]
    cases += [("implicit", 2, None, n, B) for n in (10, 100, 1000) for B in (1, 1024)]
    cases += [("implicit", d, 1e6, 10, B) for d in (2, 3) for B in (1, 64)]
    linear = {}
    for integ, dim, EA, n, B in cases:
        r = measure(n, B, args.budget, integrator=integ, dim=dim, EA=EA)
        if EA is None and integ == em:
            linear[(n, B)] = r["us_per_step"]
        r["ratio_to_linear"] = r["us_per_step"] / linear[(n, B)]
        rows.append(r)
        print(
            f"{r['integrator']:16s} {r['path']:11s} {dim:3d} {n:6d} {B:6d} "
            f"{r['us_per_step']:12.1f} {r['element_steps_per_s']:16.3e} "
            f"{r['ratio_to_linear']:9.2f}"
        )
    if args.csv:
        with open(args.csv, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5.5, 4))
        for B in (1, 64, 1024):
            sel = [
                r
                for r in rows
                if r["ensemble"] == B and r["path"] == "linear" and r["integrator"] == em
            ]
            ax.loglog(
                [r["n_elements"] for r in sel],
                [r["element_steps_per_s"] for r in sel],
                "o-",
                label=f"ensemble {B}",
            )
        ax.axhline(5e6, color="k", ls=":", lw=0.8)
        ax.set_xlabel("elements n")
        ax.set_ylabel("element-steps / s")
        ax.set_title("Euler-Maruyama step throughput (linear path)")
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
    return rows


if __name__ == "__main__":
    main()
