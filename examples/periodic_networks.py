"""Periodic (Lees--Edwards) networks: a sheared 2D Mikado cell and the viscoelastic spectrum.

(a) ``docs/periodic_network.png``: a periodic Mikado cell at the paper's density (20
filaments of length 2.5 L per 3L x 3L, EI = 100, EA = 1e6, co-rotational beams), relaxed at
Lees--Edwards strain gamma = 0.1, drawn unwrapped and folded into the cell; its linear modulus
``G0`` and the virial stress at the relaxed state are printed.

(b) ``docs/periodic_moduli.png``: ``G'(omega)``, ``G''(omega)`` of a small thermal periodic
network (a jittered triangular lattice of welded beams, 36 elements, EI = 0.01, EA = 10,
kT = 1e-3, consistent noise) by oscillatory shear (``implicit``, theta = 1/2, 16 members,
gamma_0 = 0.03) and by Green--Kubo (``metropolis`` equilibrium run, 16 members), with the
exact zero-temperature spectrum of the same network as a line (:func:`linear_spectrum`).

Usage::

    python examples/periodic_networks.py [--quick] [--out figures]   (README: --out docs)
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from femld.model import Model
from femld.networks import mikado, network_stats
from femld.networks.draw import draw_network
from femld.networks.lattice import periodic_triangular_lattice
from femld.networks.paper import paper_material
from femld.networks.periodic import linear_spectrum, periodic_modulus
from femld.networks.rheology import green_kubo_moduli, oscillatory_moduli
from femld.observables import stress_tensor
from femld.scene import Material, Scene, ThermalBath
from femld.static import solve_static


def sheared_cell(out: Path, gamma: float = 0.1, seed: int = 3) -> None:
    spec = mikado(
        20,
        length=2.5,
        box=(3.0, 3.0),
        seed=seed,
        element_size=0.3,
        material=paper_material("ATP-120nm"),
        element_options={"frame": "corotational"},
        periodic=True,
    )
    print(network_stats(spec))
    G0 = periodic_modulus(spec)
    sheared = spec.model_copy(
        update={"periodic": spec.periodic.model_copy(update={"gamma": gamma})}
    )
    m = Model.from_spec(sheared)
    t0 = time.perf_counter()
    q = solve_static(m, tol=1e-10).q
    x = m.full(q)
    sig = stress_tensor(m, x[None])[0]
    print(
        f"periodic Mikado cell 3L x 3L: {m.n_elements} elements, G0 = {G0:.5g} kT/L^2; "
        f"relaxed at gamma = {gamma}: sigma_xy = {sig[0, 1]:.5g} (sigma_xy / (gamma G0) = "
        f"{sig[0, 1] / (gamma * G0):.3f}), sigma_xx = {sig[0, 0]:.4g}, sigma_yy = "
        f"{sig[1, 1]:.4g} ({time.perf_counter() - t0:.1f} s)"
    )
    fig, axs = plt.subplots(1, 2, figsize=(10, 4.8))
    draw_network(m, axs[0], x=x, show_reference=True)
    axs[0].set_title(rf"unwrapped, relaxed at $\gamma$ = {gamma} (grey: reference)", fontsize=9)
    draw_network(m, axs[1], x=x, wrap=True)
    axs[1].set_title(
        "folded into the Lees-Edwards cell (wrapped across its sides)",
        fontsize=9,
    )
    for ax in axs:
        ax.set_xlabel(r"$x$ [$L$]")
        ax.set_ylabel(r"$y$ [$L$]")
    fig.suptitle(
        rf"periodic Mikado network, paper density: $G_0$ = {G0:.4g} $k_BT/L^2$, "
        rf"$\sigma_{{xy}}$ = {sig[0, 1]:.4g} $k_BT/L^2$ at $\gamma$ = {gamma} "
        r"($L$ = 120 nm, $EI$ = 100 $k_BT L$, $EA$ = $10^6 k_BT/L$)",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(out / "periodic_network.png", dpi=130)
    plt.close(fig)


def spectrum(out: Path, quick: bool) -> None:
    bath = ThermalBath(kT=1e-3, xi=1.0, noise="consistent")
    spec = periodic_triangular_lattice(
        1.0, 3, 4, material=Material(EI=0.01, EA=10.0), jitter=0.25, seed=1, bath=bath
    )
    w = np.geomspace(0.3, 100.0, 4 if quick else 7)
    B = 8 if quick else 16

    def scene(integrator, t_end, seed):
        return Scene.model_validate(
            {
                "model": spec.model_dump(),
                "integrator": integrator,
                "run": {"t_end": t_end, "ensemble": B, "seed": seed},
            }
        )

    t0 = time.perf_counter()
    osc = oscillatory_moduli(
        scene({"type": "implicit", "dt": 0.002, "theta": 0.5}, 1.0, 4),
        w,
        amplitude=0.03,
        cycles=4 if quick else 8,
        transient=1,
        steps_per_cycle=100,
    )
    t_osc = time.perf_counter() - t0
    t0 = time.perf_counter()
    gk = green_kubo_moduli(
        scene({"type": "metropolis", "dt": 0.002}, 4.0 if quick else 8.0, 3), w, t_max=1.0
    )
    t_gk = time.perf_counter() - t0
    table = osc.extend(gk)
    m = Model.from_spec(spec)
    wl = np.geomspace(w.min() / 2, w.max() * 2, 80)
    ex = linear_spectrum(m, wl)
    table.info["exact_zero_temperature"] = {
        "omega": wl.tolist(),
        "G_storage": ex.real.tolist(),
        "G_loss": ex.imag.tolist(),
    }
    print(f"{'omega':>8} {'method':>12} {'G_storage':>18} {'G_loss':>18} {'exact T=0':>20}")
    exw = linear_spectrum(m, table.omega)
    for r, e in zip(table.rows(), exw, strict=True):
        print(
            f"{r['omega']:8.3g} {r['method']:>12} {r['G_storage']:9.4f} +- "
            f"{r['G_storage_sem']:6.4f} {r['G_loss']:9.4f} +- {r['G_loss_sem']:6.4f} "
            f"{e.real:9.4f} {e.imag:9.4f}"
        )
    print(f"oscillatory: {t_osc:.0f} s, Green-Kubo: {t_gk:.0f} s ({B} members each)")
    table.plot(
        out / "periodic_moduli.png",
        "36-element periodic network, kT = 1e-3: oscillatory (implicit theta = 1/2) and\n"
        f"Green-Kubo (metropolis), {B} members each; black lines: exact T = 0",
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer frequencies and members")
    ap.add_argument("--out", default="figures", help="figure directory (docs: the README figures)")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    sheared_cell(out)
    spectrum(out, args.quick)


if __name__ == "__main__":
    main()
