"""Reading recordings back: states, summary, bitwise re-simulation and plots.

``femld.replay.load("run.rrd")`` returns a :class:`Recording` with the stored ``scene``, the
recorded ``steps``, ``times`` and exact float64 states ``q`` (n_frames, B, n_red), the femld
``version`` that wrote it and the ``seed``.  A recording left by a run that was killed is read
as far as it was written (``complete`` is False); a missing, truncated, foreign or newer-version
file raises :class:`RecordingError` with the reason.

:func:`replay_summary` rebuilds the model from the stored scene, recomputes the observables at
the recorded frames and returns the ``summary.json`` dictionary of ``femld run``.  The statistics
are over the **recorded frames** that lie on the run's sampling grid (steps that are multiples of
``run.sample_every``; all frames when none does), so they equal the original run's numbers when
the recording was made with ``every == run.sample_every`` (or a divisor of it), and are a
sub-sampled estimate otherwise.  :func:`resimulate` runs the stored scene again from its seed and
checks that every recorded state is bitwise identical.
"""

from __future__ import annotations

import json
import time
import warnings
from bisect import bisect_right
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from ..reporters.base import Reporter, Snapshot
from ..reporters.rerun import (
    APP_ID,
    E_META,
    E_SCENE,
    E_STATE,
    E_STATUS,
    FORMAT,
    RecordingError,
    import_rerun,
)
from .format import check_compatible, version_tuple

__all__ = [
    "Recording",
    "RecordingError",
    "Mismatch",
    "load",
    "replay_summary",
    "resimulate",
    "plot_recording",
    "version_tuple",
]


@dataclass
class Recording:
    """What a ``.rrd`` recording of femld holds.

    Attributes
    ----------
    path : Path
    scene : femld.Scene
        The scene that ran (with the integrator, run spec and observables).
    steps, times : ndarray (n_frames,)
        Recorded steps and exact simulated times.
    q : ndarray (n_frames, B, n_red)
        Exact float64 free DOFs of every ensemble member at each frame.
    version : str
        femld version that wrote the recording.
    seed : int
    every : int
        Recording interval in steps.
    complete : bool
        True when the run finished and closed the recording; False for a run that stopped on an
        error or was killed (``error`` says why when it closed).
    error : str
    meta : dict
        All static metadata (integrator settings, ensemble size, ...).
    observables : dict of ndarray (n_frames,)
        The recorded ensemble means (NaN where a frame lacks one).
    """

    path: Path
    scene: Any
    steps: np.ndarray
    times: np.ndarray
    q: np.ndarray
    version: str
    seed: int
    every: int
    complete: bool
    error: str
    meta: dict[str, Any] = field(default_factory=dict)
    observables: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return len(self.steps)

    @cached_property
    def model(self):
        """The compiled model of the stored scene."""
        return self.scene.compile()

    def full(self, i: int) -> np.ndarray:
        """Full displacements (B, n_full) of frame ``i``."""
        return self.model.full(self.q[i])

    def describe(self) -> str:
        state = (
            "complete"
            if self.complete
            else "incomplete"
            + (f" ({self.error})" if self.error else " (the run did not close it)")
        )
        return (
            f"{self.path}: {self.n_frames} frames, steps {int(self.steps[0])}.."
            f"{int(self.steps[-1])} every {self.every}, ensemble {self.q.shape[1]}, seed "
            f"{self.seed}, femld {self.version}, {state}"
        )


# -- reading -----------------------------------------------------------------------------------
def _static_value(rb, name):
    v = rb.column(name)[0].as_py()
    return v[0] if isinstance(v, list) and len(v) == 1 else v


def _list_values(col, width: int, what: str, path) -> np.ndarray:
    import pyarrow as pa

    if isinstance(col, pa.ChunkedArray):
        col = col.combine_chunks()
    if col.null_count:
        raise RecordingError(f"{path}: recording holds empty {what} rows; it is corrupted")
    lengths = col.value_lengths().to_numpy(zero_copy_only=False)
    if np.any(lengths != width):
        raise RecordingError(
            f"{path}: {what} rows hold {sorted(set(lengths.tolist()))} values, expected {width}; "
            "the recording is corrupted or does not match its metadata"
        )
    vals = col.flatten().to_numpy(zero_copy_only=False)
    return np.asarray(vals, dtype=np.float64).reshape(len(col), width)


def _read_chunks(path: Path):
    import_rerun()
    from rerun.chunk import RrdReader

    if not path.exists():
        raise RecordingError(f"recording {str(path)!r} does not exist")
    if not path.is_file():
        raise RecordingError(f"recording {str(path)!r} is not a file")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "no footer": a run that did not close the file
            reader = RrdReader(path)
            stores = [s for s in reader.recordings() if s.application_id == APP_ID]
            if not stores:
                raise RecordingError(
                    f"{path} is a rerun recording but not one of femld (no '{APP_ID}' recording "
                    "in it)"
                )
            return list(reader.stream(store=stores[0]))
    except RecordingError:
        raise
    except Exception as e:  # the rerun bindings raise RuntimeError / ValueError
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        if "Not an RRD file" in msg:
            raise RecordingError(f"{path} is not a rerun recording (.rrd): {msg}") from None
        raise RecordingError(
            f"{path} is truncated or corrupted and cannot be read: {msg}"
        ) from None


def load(path) -> Recording:
    """Read a femld recording (see :class:`Recording`)."""
    from ..scene import Scene

    path = Path(path)
    chunks = _read_chunks(path)
    static: dict[str, tuple[bytes, Any]] = {}
    temporal: dict[str, list] = {}
    for ch in chunks:
        rb = ch.to_record_batch()
        ep = ch.entity_path.lstrip("/")
        if ch.is_static:
            if rb.num_rows == 0:
                continue
            ids = rb.column("rerun.controls.RowId").to_pylist()
            last = int(np.argmax([bytes(i) for i in ids])) if len(ids) > 1 else 0
            rid = bytes(ids[last])
            if ep not in static or rid > static[ep][0]:
                static[ep] = (rid, rb.slice(last, 1))
        else:
            temporal.setdefault(ep, []).append(rb)
    if E_META not in static:
        raise RecordingError(
            f"{path} is a rerun recording but not a femld one (it has no {E_META} entity)"
        )
    mb = static[E_META][1]
    meta = {n: _static_value(mb, n) for n in mb.schema.names if n != "rerun.controls.RowId"}
    fmt = int(meta.get("format", 0))
    version = str(meta.get("femld_version", "?"))
    check_compatible(
        version,
        fmt,
        FORMAT,
        newer=f"{path} was recorded by femld {{version}}, which is newer than this femld "
        "{this}; upgrade femld to read it",
        layout=f"{path} uses recording format {{fmt}} (femld {{version}}); this femld {{this}} "
        "reads format <= {max_fmt}",
        error=RecordingError,
    )
    if E_SCENE not in static:
        raise RecordingError(f"{path}: the recording has no stored scene ({E_SCENE})")
    yaml_text = _static_value(static[E_SCENE][1], "TextDocument:text")
    try:
        scene = Scene.from_yaml(str(yaml_text))
    except Exception as e:
        raise RecordingError(f"{path}: the stored scene does not validate: {e}") from None
    status = {}
    if E_STATUS in static:
        sb = static[E_STATUS][1]
        status = {n: _static_value(sb, n) for n in sb.schema.names if n != "rerun.controls.RowId"}
    B, n_red = int(meta["ensemble"]), int(meta["n_red"])
    if E_STATE not in temporal:
        raise RecordingError(
            f"{path} holds no recorded states (the run stopped before its first frame was written)"
        )
    steps_l, t_l, q_l = [], [], []
    for rb in temporal[E_STATE]:
        steps_l.append(rb.column("step").to_numpy(zero_copy_only=False).astype(np.int64))
        q_l.append(_list_values(rb.column("q"), B * n_red, "state", path))
        t_l.append(_list_values(rb.column("t"), 1, "time", path)[:, 0])
    steps = np.concatenate(steps_l)
    order = np.argsort(steps, kind="stable")
    steps = steps[order]
    keep = np.r_[steps[1:] != steps[:-1], True]  # the last of any duplicate step
    sel = order[keep]
    steps = steps[keep]
    q = np.concatenate(q_l)[sel].reshape(-1, B, n_red)
    times = np.concatenate(t_l)[sel]
    seed = int(meta.get("seed", -1))
    if scene.run is None or scene.integrator is None:
        raise RecordingError(
            f"{path}: the stored scene has no run or integrator section; it is not a recording "
            "of a femld run"
        )
    if seed != scene.run.seed:
        raise RecordingError(
            f"{path}: the stored scene and metadata disagree (seed {seed} vs scene run.seed "
            f"{getattr(scene.run, 'seed', None)}); the recording was tampered with or is corrupted"
        )
    obs_paths = json.loads(meta.get("observables", "{}") or "{}")
    obs: dict[str, np.ndarray] = {}
    for key, ep in obs_paths.items():
        vals = np.full(len(steps), np.nan)
        for rb in temporal.get(ep, []):
            s = rb.column("step").to_numpy(zero_copy_only=False)
            v = _list_values(rb.column("Scalars:scalars"), 1, key, path)[:, 0]
            i = np.searchsorted(steps, s)
            ok = (i < len(steps)) & (steps[np.minimum(i, len(steps) - 1)] == s)
            vals[i[ok]] = v[ok]
        obs[key] = vals
    return Recording(
        path=path,
        scene=scene,
        steps=steps,
        times=times,
        q=q,
        version=version,
        seed=seed,
        every=int(meta.get("every", 0)),
        complete=bool(status.get("complete", False)),
        error=str(status.get("error", "") or ""),
        meta=meta,
        observables=obs,
    )


# -- summary -----------------------------------------------------------------------------------
def _simulation(scene, reporters=(), progress=False, model=None):
    from ..api import build_simulation

    return build_simulation(scene, model, reporters, progress)


def replay_summary(rec: Recording) -> dict[str, Any]:
    """``summary.json`` of the recorded run, recomputed from the recorded frames.

    Uses the frames on the run's sampling grid (``step % run.sample_every == 0``; all frames if
    none is); identical to the original summary when ``every`` divides ``run.sample_every``.
    An extra key ``replay`` says what was used.
    """
    from ..integrators.base import State
    from ..observables import evaluate
    from ..reporters.summary import run_summary

    t0 = time.perf_counter()
    sim = _simulation(rec.scene, model=rec.model)
    se = rec.scene.run.sample_every
    on_grid = rec.steps % se == 0
    use = np.flatnonzero(on_grid) if on_grid.any() else np.arange(rec.n_frames)
    samples: dict[str, list[np.ndarray]] = {b.key: [] for b in sim.observables}
    for i in use:
        vals = evaluate(sim.model, sim.observables, sim.model.full(rec.q[i]))
        for k, v in vals.items():
            samples[k].append(v)
    final = State(q=rec.q[-1], t=float(rec.times[-1]), step=int(rec.steps[-1]), rng=None)
    summary = run_summary(
        sim, rec.times[use], rec.steps[use], samples, final, time.perf_counter() - t0
    )
    summary["replay"] = {
        "recording": str(rec.path),
        "frames_used": int(len(use)),
        "frames_recorded": int(rec.n_frames),
        "every": int(rec.every),
        "complete": bool(rec.complete),
        "statistics": "over the recorded frames on the run's sampling grid",
    }
    return summary


# -- re-simulation -----------------------------------------------------------------------------
@dataclass
class Mismatch:
    """First recorded state that re-simulation does not reproduce bitwise."""

    step: int
    member: int
    dof: int
    recorded: float
    simulated: float
    where: str

    def __str__(self) -> str:
        return (
            f"re-simulation differs from the recording at step {self.step}: ensemble member "
            f"{self.member}, {self.where}: recorded {self.recorded!r}, re-simulated "
            f"{self.simulated!r}"
        )


class _Stop(Exception):
    pass


class _Verifier(Reporter):
    def __init__(self, rec: Recording):
        super().__init__(every=1)
        self.rec = rec
        self.steps = [int(s) for s in rec.steps]
        self.index = {s: i for i, s in enumerate(self.steps)}
        self.checked = 0
        self.mismatch: Mismatch | None = None

    def next_step(self, step: int, n_steps: int) -> int:
        i = bisect_right(self.steps, step)
        return min(self.steps[i], n_steps) if i < len(self.steps) else n_steps

    def wants(self, step: int, n_steps: int) -> bool:
        return step in self.index

    def report(self, sim, snap: Snapshot) -> None:
        i = self.index[snap.step]
        a = np.ascontiguousarray(self.rec.q[i], np.float64)
        b = np.ascontiguousarray(snap.q, np.float64)
        if a.shape != b.shape:
            raise RecordingError(
                f"recorded state has shape {a.shape}, the stored scene gives {b.shape}"
            )
        diff = a.view(np.uint64) != b.view(np.uint64)
        if diff.any() or snap.t != self.rec.times[i]:
            if diff.any():
                m, d = (int(v) for v in np.argwhere(diff)[0])
                where = sim.model.describe_dof(d)
                self.mismatch = Mismatch(snap.step, m, d, float(a[m, d]), float(b[m, d]), where)
            else:
                self.mismatch = Mismatch(
                    snap.step, 0, -1, float(self.rec.times[i]), float(snap.t), "time"
                )
            raise _Stop
        self.checked += 1
        if self.checked == len(self.steps):
            raise _Stop


def resimulate(rec: Recording, progress: bool = False) -> tuple[Mismatch | None, int]:
    """Run the stored scene from its seed up to the last recorded step and compare states.

    Returns ``(mismatch, n_checked)``: ``mismatch`` is None when every recorded state was
    reproduced bitwise.
    """
    v = _Verifier(rec)
    sim = _simulation(rec.scene, reporters=[v], progress=progress)
    try:
        sim.run()
    except _Stop:
        pass
    if v.mismatch is None and v.checked < len(v.steps):
        missing = v.steps[v.checked]
        raise RecordingError(
            f"{rec.path}: recorded step {missing} lies beyond the end of the stored run "
            f"({sim.n_steps} steps); the recording does not match its scene"
        )
    return v.mismatch, v.checked


# -- plot --------------------------------------------------------------------------------------
#: axis units of the built-in observables (``energy`` is in units of kT with a bath)
OBSERVABLE_UNITS = {
    "midpoint_w2": "[length^2]",
    "midpoint_deflection": "[length]",
    "end_to_end": "[length]",
    "energy": "[energy units]",
    "axial_force": "[force units]",
    "shear_force": "[force units]",
    "shear_stress": "[force / length^2]",
    "nonaffinity": "[dimensionless]",
}


def _hinged_like(model, fi: int) -> bool:
    """Both ends of filament ``fi`` have their displacement fixed and their rotation free (a
    hinge, or a prescribed displacement without a rotation): the Euler buckling case with
    ``F_c0 = pi^2 EI / L^2``."""
    m = model.filaments[fi]
    last = len(m.nodes) - 1
    ends = {0: False, last: False}
    for s in model.spec.supports:
        if s.filament != m.id:
            continue
        j = 0 if s.at == "start" else last if s.at == "end" else int(s.at)
        if j in ends:
            ends[j] = s.type == "hinge" or (s.type == "prescribed" and s.rotation is None)
    return all(ends.values())


def euler_force(model, fi: int | None) -> float | None:
    """``F_c0 = pi^2 EI / L^2`` of filament ``fi`` (the only filament when None) when its ends
    are hinged-like, else None."""
    if fi is None:
        if len(model.filaments) != 1:
            return None
        fi = 0
    if not _hinged_like(model, fi):
        return None
    EI = float(model.spec.filaments[fi].material.EI)
    return float(np.pi**2 * EI / model.filaments[fi].length ** 2)


def _axis(model, b) -> tuple[float, str]:
    """Scale and label of an observable's axis: ``value / scale`` is plotted."""
    name, key = b.obs.name, b.key
    if name == "axial_force":
        fc = euler_force(model, b.filament_index)
        if fc is not None:
            return fc, f"{key} / F_c0\n(F_c0 = pi^2 EI / L^2 = {fc:.4g})"
    if name == "energy" and model.bath is not None:
        kT = float(model.bath.kT)
        return kT, f"{key} / kT" + (f"\n(kT = {kT:g})" if kT != 1.0 else "")
    return 1.0, f"{key} {OBSERVABLE_UNITS.get(name, '[units of the observable]')}"


def plot_recording(rec: Recording, out, n_shapes: int = 5, member: int = 0) -> Path:
    """PNG with the observables (ensemble mean) against time and a few shape snapshots.

    Time is in units of the slowest relaxation time ``tau_1`` when the model has a bath
    (:func:`femld.timestep.slowest_relaxation_time`), else in the scene's time unit.  The axial
    force is divided by ``F_c0 = pi^2 EI / L^2`` of the filament when both its ends are
    hinged-like, the energy by ``kT``; every other axis names its unit.  The shapes show
    ``X + s u`` with the magnification ``s`` in the title (1: true scale).  ``out`` is the image
    file written (nothing else is).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..observables import compile_observables, evaluate

    model = rec.model
    B = rec.q.shape[1]
    if not 0 <= member < B:
        raise ValueError(f"member {member}: the recording has ensemble members 0..{B - 1}")
    bound = compile_observables(model, rec.scene.observe)
    vals: dict[str, list[float]] = {b.key: [] for b in bound}
    for i in range(rec.n_frames):
        for k, v in evaluate(model, bound, rec.full(i)).items():
            vals[k].append(float(np.mean(v)))
    tau = None
    if model.bath is not None:
        from ..timestep import slowest_relaxation_time

        tau = slowest_relaxation_time(model)
    if tau is not None:
        t, t_label = np.asarray(rec.times) / tau, f"t / tau_1   (tau_1 = {tau:.4g})"
    else:
        t, t_label = np.asarray(rec.times), "t [time units of the scene]"
    n_obs = len(bound)
    n_shapes = max(0, int(n_shapes))
    rows = n_obs + (1 if n_shapes else 0)
    if rows == 0:
        raise ValueError("nothing to plot: the scene observes nothing and no shapes were asked")
    fig = plt.figure(figsize=(9, 2.4 * n_obs + (4.2 if n_shapes else 0.6)), layout="constrained")
    gs = fig.add_gridspec(rows, 1, height_ratios=[1] * n_obs + ([1.8] if n_shapes else []))
    for r, b in enumerate(bound):
        ax = fig.add_subplot(gs[r])
        scale, label = _axis(model, b)
        ax.plot(t, np.asarray(vals[b.key]) / scale, lw=1.0)
        ax.set_ylabel(label)
        ax.set_xlabel(t_label)
        ax.grid(alpha=0.3)
        if r == 0:
            ax.set_title(f"{rec.path.name}: ensemble mean of {B} member(s)")
    if n_shapes:
        _plot_shapes(
            fig.add_subplot(gs[n_obs], **({"projection": "3d"} if model.dimension == 3 else {})),
            rec,
            model,
            n_shapes,
            member,
            tau,
        )
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _plot_shapes(ax, rec, model, n_shapes, member, tau) -> None:
    import matplotlib.pyplot as plt

    from ..reporters.vtu import node_positions

    picks = np.unique(np.linspace(0, rec.n_frames - 1, min(n_shapes, rec.n_frames)).astype(int))
    dim = model.dimension
    X = model.X
    L = max(float(np.ptp(X, axis=0).max()), 1e-300)
    disp = [rec.full(i)[member] for i in picks]
    umax = max((float(np.abs(node_positions(model, x) - X).max()) for x in disp), default=0.0)
    scale = 1.0 if umax == 0 or umax > 0.1 * L else 0.1 * L / umax
    cmap = plt.get_cmap("viridis")
    for c, (i, x) in enumerate(zip(picks, disp, strict=True)):
        pos = node_positions(model, x)
        pos = X + scale * (pos - X)
        color = cmap(c / max(1, len(picks) - 1))
        for k, m in enumerate(model.filaments):
            R = model.filament_reference(k)  # unwrapped in a periodic cell
            p = R + scale * (pos[m.nodes] - X[m.nodes])
            t = f"t = {rec.times[i] / tau:.3g} tau_1" if tau else f"t = {rec.times[i]:.4g}"
            label = t if k == 0 else None
            ax.plot(*[p[:, a] for a in range(dim)], color=color, lw=1.2, label=label)
    ax.set_title(
        f"shapes of member {member}: "
        + (
            f"displacements magnified x{scale:.3g} (X + {scale:.3g} u)"
            if scale != 1.0
            else "true scale (displacements not magnified)"
        )
    )
    ax.legend(fontsize=7, loc="best")
    for name in "xyz"[:dim]:
        getattr(ax, f"set_{name}label")(f"{name} [length units]")
