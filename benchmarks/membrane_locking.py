"""Membrane locking: element-averaged vs pointwise ("full") membrane strain, measured.

With linear axial and cubic transverse interpolation, ``u' + w'^2/2`` cannot be constant inside
an element.  The ``full`` discretisation of Eq. 12 therefore carries the extra energy
``EA/2 sum_e int (w'^2/2 - mean_e(w'^2/2))^2 dx``, which stiffens the thermal fluctuations; the
``averaged`` option (femld's default) drops it.  This script runs both at EI/(kT L) = 100,
EA L/kT = 1e6 (consistent noise, fast-axial scheme) and compares <F> and <w(L/2)^2> with the
exact discrete theory of the averaged model (:mod:`femld.theory.buckling`).

Usage::

    python benchmarks/membrane_locking.py [--csv out.csv]
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))

from fig4_buckling import EA, EI, EPS_C, F_C, KT, TAU1, L, buckling_scene, explicit_dt  # noqa: E402

import femld  # noqa: E402
from femld.theory.buckling import discrete_axial_force, hinged_beam_matrices  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--csv", default=None)
    ap.add_argument("--ensemble", type=int, default=64)
    args = ap.parse_args(argv)
    rows = []
    print(
        f"{'n':>3s} {'eps/eps_c':>9s} {'membrane':>9s} {'<F>/F_c0':>10s} {'sem':>7s} "
        f"{'theory':>8s} {'z':>6s} {'<w^2>48EI/kTL^3':>16s} {'sem':>7s}"
    )
    for n in (4, 6):
        Kb, G = hinged_beam_matrices(n, L, EI)
        for ratio in (0.0, 3.0):
            th = discrete_axial_force(ratio * EPS_C, Kb, G, EA, L, KT, dim=2) / F_C
            for membrane in ("averaged", "full"):
                d = buckling_scene(
                    ratio,
                    2,
                    n,
                    "consistent",
                    1.0,
                    16 * TAU1,
                    4 * TAU1,
                    args.ensemble,
                    seed=n + int(10 * ratio),
                )
                d["model"]["element_options"] = {"membrane": membrane}
                d["integrator"]["dt"] = explicit_dt(d, 0.2)
                o = femld.run_scene(femld.Scene.model_validate(d)).summary["observables"]
                F, w = o["axial_force"], o["midpoint_w2"]
                row = {
                    "n": n,
                    "eps_ratio": ratio,
                    "membrane": membrane,
                    "F": F["mean"] / F_C,
                    "F_sem": F["sem"] / F_C,
                    "theory_averaged": th,
                    "z": (F["mean"] / F_C - th) / (F["sem"] / F_C),
                    "w2": w["mean"] * 48 * EI / (KT * L**3),
                    "w2_sem": w["sem"] * 48 * EI,
                }
                rows.append(row)
                print(
                    f"{n:3d} {ratio:9.1f} {membrane:>9s} {row['F']:+10.4f} {row['F_sem']:7.4f} "
                    f"{th:+8.4f} {row['z']:+6.2f} {row['w2']:16.4f} {row['w2_sem']:7.4f}",
                    flush=True,
                )
    if args.csv:
        with open(args.csv, "w", newline="") as fh:
            wr = csv.DictWriter(fh, fieldnames=list(rows[0]))
            wr.writeheader()
            wr.writerows(rows)
    return rows


if __name__ == "__main__":
    main()
