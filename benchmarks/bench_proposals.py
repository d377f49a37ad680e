r"""The exact sampler's proposals side by side on stiff filaments: acceptance, cost, ESS per second.

The stiff filament of the stiff-sampling issue (``tests/test_stiff_sampling.py``: 10 elements,
EI/(kT L) = 100, fast axial motion, hinged at the start, the end shortened by eps L), at
EA L/kT = 1e9 in three states:

* ``2D taut`` and ``3D taut``: eps = 3 eps_c0, where the thermal stored length exceeds the
  imposed shortening many times: a straight filament under ~30-100 F_c0 of entropic tension,
  storing a few shell widths of length;
* ``2D buckled-thin``: eps = 1e-3, a stored length ~30 shell widths (thin shells).

For each, ``metropolis`` with ``proposal: linear`` (the linearised implicit step, theta = 1),
``projected`` (theta = 1) and ``implicit`` (the theta step solved by Newton's method, at theta
= 1/2 and 1), at
dt = 0.1 tau_1, from the run's own start (the taut start where it applies), ``B`` members,
``steps`` steps, every step sampled after a burn-in of a fifth.  Columns: acceptance, wall time
per member-step [ms] (the run's, set-up excluded: pilots and start), and the bulk effective
sample size of the axial force and of the energy per second of run (``ess / wall``; the ESS is
that of
``summary.json``, Vehtari et al. 2021, over members x time).  Single thread.

    python benchmarks/bench_proposals.py [--steps 200] [--members 8]

Prints a table and writes ``bench_proposals.csv`` and ``bench_proposals.md`` beside this file.
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

from femld.api import build_simulation  # noqa: E402

CASES = [("2D taut", 2, "taut"), ("3D taut", 3, "taut"), ("2D buckled-thin", 2, "1e-3")]


def main() -> None:
    from test_stiff_sampling import F_C, eps_c0, stiff_scene, theory

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=200, help="steps per run (default 200)")
    ap.add_argument("--members", type=int, default=8, help="ensemble members (default 8)")
    ap.add_argument(
        "--proposals",
        default="linear:1,projected:1,implicit:0.5,implicit:1",
        help="proposal:theta pairs (default linear:1,projected:1,implicit:0.5,implicit:1)",
    )
    ap.add_argument("--cases", default="all", help="comma-separated case labels, or all")
    args = ap.parse_args()
    EA, dt = 1e9, 0.1
    rows = []
    props = [(p.split(":")[0], float(p.split(":")[1])) for p in args.proposals.split(",")]
    cases = [c for c in CASES if args.cases == "all" or c[0] in args.cases.split(",")]
    for label, dim, which in cases:
        eps = 3 * eps_c0(EA) if which == "taut" else 1e-3
        th = theory(EA, eps, dim)
        for prop, theta in props:
            sc = stiff_scene(
                EA,
                eps,
                dim,
                dt=dt,
                t=args.steps * dt,
                ensemble=args.members,
                seed=3,
                proposal=prop,
                theta=theta,
            )
            sc = sc.model_copy(update={"run": sc.run.model_copy(update={"sample_every": 1})})
            model = sc.compile()
            sim = build_simulation(sc, model)
            t0 = time.perf_counter()
            res = sim.run()
            wall = time.perf_counter() - t0
            s = res.summary
            o = s["observables"]["axial_force"]
            oe = s["observables"]["energy"]
            row = {
                "case": label,
                "proposal": s["proposal"],
                "theta": theta,
                "acceptance": s["acceptance"],
                "ms_per_member_step": 1e3 * wall / (args.steps * args.members),
                "ess": o["ess"],
                "ess_per_s": o["ess"] / wall,
                "ess_energy": oe["ess"],
                "ess_energy_per_s": oe["ess"] / wall,
                "F_over_Fc": o["mean"] / F_C,
                "F_sem_over_Fc": o["sem"] / F_C,
                "theory_over_Fc": th / F_C,
                "rhat": o["rhat"],
                "steps": args.steps,
                "members": args.members,
            }
            rows.append(row)
            print(
                f"{label:16s} {row['proposal']:9s} theta={theta:<4g} acc {row['acceptance']:.3f}"
                f"  {row['ms_per_member_step']:6.2f} ms/member-step  ESS {row['ess']:7.1f}"
                f"  ESS/s {row['ess_per_s']:7.2f} (energy {row['ess_energy_per_s']:7.2f})"
                f"  <F>/F_c0 {row['F_over_Fc']:7.2f} +/- "
                f"{row['F_sem_over_Fc']:.2f} (theory {row['theory_over_Fc']:.2f}, R-hat "
                f"{row['rhat']:.3f})",
                flush=True,
            )
    with open(HERE / "bench_proposals.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    lines = [
        f"EA L/kT = 1e9, dt = 0.1 tau_1, {args.members} members x {args.steps} steps, one thread.",
        "",
        "| case | proposal | acceptance | ms / member-step | ESS(F) / s | ESS(U) / s | <F>/F_c0 "
        "| theory | R-hat(F) |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['case']} | {r['proposal']} (θ = {r['theta']:g}) | {r['acceptance']:.3f} | "
            f"{r['ms_per_member_step']:.2f} | {r['ess_per_s']:.2f} | {r['ess_energy_per_s']:.2f} | "
            f"{r['F_over_Fc']:.2f} ± "
            f"{r['F_sem_over_Fc']:.2f} | {r['theory_over_Fc']:.2f} | {r['rhat']:.3f} |"
        )
    (HERE / "bench_proposals.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
