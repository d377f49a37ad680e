"""Cost of recording a run: rerun ``.rrd`` at ``every = 100`` (and checkpoints) vs no reporter.

The Fig. 3 scene (``examples/fig3_single_filament.yaml``: 10 elements, ensemble 256) with a
shortened run.  Runs alternate between the variants and the minimum wall time of ``--repeat``
runs of each is compared (the minimum is the least disturbed by other load on the machine).

    python benchmarks/bench_recording.py [--t-end 2e-5] [--repeat 3] [--every 100]

Target: recording at ``every = 100`` costs <= 10 % of the run time.  Besides the wall and CPU
times (CPU: all threads, so rerun's encoder and writer threads count), the time spent inside the
reporter's own calls is printed: it is the least noisy number on a busy machine.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _timed(fn, acc):
    def wrapper(*a, **k):
        t0 = time.perf_counter()
        try:
            return fn(*a, **k)
        finally:
            acc[0] += time.perf_counter() - t0

    return wrapper


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=2e-5, help="simulated time (default 2e-5)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--every", type=int, default=100)
    ap.add_argument("--checkpoint-every", type=int, default=10000)
    args = ap.parse_args(argv)

    import femld
    from femld.api import build_integrator
    from femld.recording.checkpoint import CheckpointReporter
    from femld.reporters.rerun import RerunReporter

    scene = femld.Scene.from_yaml(ROOT / "examples" / "fig3_single_filament.yaml")
    d = scene.to_dict()
    d["run"].update(t_end=args.t_end, burn_in=0.0)
    scene = femld.Scene.model_validate(d)
    model = scene.compile()
    tmp = Path(tempfile.mkdtemp(prefix="femld-bench-"))
    inside: dict[str, float] = {}

    def run(kind: str) -> tuple[float, int]:
        reps, path = [], None
        if kind == "rerun":
            path = tmp / "run.rrd"
            reps = [RerunReporter(path, args.every, scene=scene)]
        elif kind == "checkpoint":
            path = tmp / "ck.npz"
            reps = [CheckpointReporter(path, args.checkpoint_every, scene=scene)]
        spent = [0.0]
        for rep in reps:  # time spent inside the reporter's calls (main thread)
            for name in ("start", "report", "close"):
                setattr(rep, name, _timed(getattr(rep, name), spent))
        integ = build_integrator(model, scene.integrator)
        sim = femld.Simulation(model, integ, scene.run, scene.observe, reporters=reps)
        t0, c0 = time.perf_counter(), time.process_time()
        sim.run()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        inside[kind] = min(inside.get(kind, float("inf")), spent[0])
        return wall, cpu, (os.path.getsize(path) if path else 0)

    run("none")  # warm up (imports, BLAS, caches)
    run("rerun")
    kinds = ["none", "rerun", "checkpoint"]
    best = {k: float("inf") for k in kinds}
    cpu = {k: float("inf") for k in kinds}
    size = {}
    for _ in range(args.repeat):
        for k in kinds:
            w, c, s = run(k)
            best[k] = min(best[k], w)
            cpu[k] = min(cpu[k], c)
            size[k] = s
    n_steps = int(round(scene.run.t_end / scene.integrator.dt))
    B, n = scene.run.ensemble, model.n_red
    print(
        f"Fig. 3 scene, {n_steps} steps x ensemble {B} ({n} DOFs), sample_every "
        f"{scene.run.sample_every}; best of {args.repeat}"
    )
    base = best["none"]
    print(f"  {'no reporter':<24}: wall {base:7.3f} s              cpu {cpu['none']:7.3f} s")
    for k, label in (
        ("rerun", f"rerun every {args.every}"),
        ("checkpoint", f"checkpoint every {args.checkpoint_every}"),
    ):
        over = 100 * (best[k] - base) / base
        cover = 100 * (cpu[k] - cpu["none"]) / cpu["none"]
        print(
            f"  {label:<24}: wall {best[k]:7.3f} s ({over:+6.2f} %)  cpu {cpu[k]:7.3f} s "
            f"({cover:+6.2f} %, all threads)  file {size[k] / 2**20:.2f} MiB"
        )
        print(
            f"  {'':<24}  time inside the reporter: {inside[k]:.3f} s "
            f"= {100 * inside[k] / base:.2f} % of the run"
        )
    over = (best["rerun"] - base) / base
    print("target (rerun overhead <= 10 %):", "met" if over <= 0.10 else "NOT met")
    return 0


if __name__ == "__main__":
    sys.exit(main())
