"""Trajectory recordings in rerun's ``.rrd`` format (``rerun-sdk`` 0.41, a core dependency).

``RerunReporter(path, every=100)`` writes one recording per run.  What it holds:

timelines
    ``step`` (sequence: the integrator step) and ``sim_time`` (duration; simulated time in
    seconds, i.e. in the scene's time unit; rerun keeps durations in integer nanoseconds, so this
    timeline is for display: the exact float64 time of each frame is ``femld/state:t``).  There is
    no wall-clock timeline (no ``log_time``/``log_tick``), and row and chunk ids are derived from
    the entity and the step instead of the clock, so two runs with the same scene and seed give
    the same recording content (chunk for chunk when the batching is the same).
``femld/state`` (AnyValues)
    ``q``: the full-precision float64 free DOFs of **every** ensemble member, flattened
    (B * n_red values per frame; ``femld.recording.replay.load`` reshapes them), and ``t``.
``filaments/<id>`` (LineStrips2D/3D)
    the deformed centreline ``X + u`` of each filament of **one** ensemble member (``member``,
    default 0); rerun stores these as float32, the exact state is ``femld/state``.
``observables/<key>`` (Scalars)
    the ensemble mean of each observable of the run at the frame.
``femld/acceptance`` (Scalars)
    Metropolis integrators: the ensemble's acceptance rate since ``t = 0`` at the frame.
``wrapped/<filament id>`` (LineStrips2D/3D)
    Periodic cells only: the filament folded into the cell, one strip per piece between
    boundary crossings (``filaments/...`` is the unwrapped view).
static
    ``femld/scene`` (TextDocument: the scene YAML, ``Scene.to_yaml``), ``femld/meta`` (recording
    format, femld version, seed, ensemble size, integrator settings, ...), ``supports`` and
    ``crosslinks`` (Points2D/3D at the reference positions of supported nodes and of nodes shared
    by two or more filaments), and ``femld/status`` (``complete``, ``last_step``, ``error``;
    rewritten when the reporter closes).

Snapshots are buffered and sent in batches with one chunk per entity (columnar, the
``send_columns`` layout); each batch is flushed to the file, and a batch is also sent when
``flush_seconds`` of wall time passed since the last one, so a run that is killed outright leaves
every batch sent before.  ``SIGTERM`` (default action) is turned into ``SystemExit(143)`` while
the reporter is open in the main thread, so a terminated run closes its recording like an
interrupted one (``SIGINT``): everything reported is written and the file gets its footer.  A
handler installed before is left alone: ``femld``'s command line installs one that raises
:class:`femld.simulation.Terminated`, which closes the recording the same way.
"""

from __future__ import annotations

import hashlib
import json
import signal
import threading
import time
import warnings
from pathlib import Path

import numpy as np

from ..errors import SceneError
from ..scene import IntegratorSpec, ObservableSpec, Scene
from .base import Reporter, Snapshot

__all__ = [
    "RerunReporter",
    "RecordingError",
    "import_rerun",
    "scene_of",
    "FORMAT",
    "APP_ID",
]

#: recording layout version; readers refuse a newer one
FORMAT = 1
APP_ID = "femld"

E_META = "femld/meta"
E_SCENE = "femld/scene"
E_STATUS = "femld/status"
E_STATE = "femld/state"
E_ACCEPTANCE = "femld/acceptance"
E_SUPPORTS = "supports"
E_XLINKS = "crosslinks"
TL_STEP = "step"
TL_TIME = "sim_time"


class RecordingError(SceneError):
    """A recording cannot be written or read (names the file and the cause)."""


def import_rerun():
    """``import rerun`` with a clear message when the optional dependency is missing."""
    try:
        import rerun as rr
        import rerun.chunk  # noqa: F401
    except ImportError:
        raise RecordingError(
            "recording needs the rerun SDK (a femld dependency): pip install 'rerun-sdk~=0.41.0'"
        ) from None
    return rr


def scene_of(sim) -> Scene:
    """The scene that ``sim`` runs, rebuilt from its model, integrator, run and observables."""
    integ = sim.integrator
    ids = [m.id for m in sim.model.filaments]
    observe = [
        ObservableSpec(
            name=b.obs.name, filament=None if b.filament_index is None else ids[b.filament_index]
        )
        for b in sim.observables
    ]
    return Scene(
        model=sim.model.spec,
        integrator=IntegratorSpec(type=integ.name, dt=integ.dt, **integ.options),
        run=sim.run_spec,
        observe=observe,
    )


def entity_part(name: str) -> str:
    """Escape one entity path part (keys like ``midpoint_w2[f1]``)."""
    rr = import_rerun()
    return rr.escape_entity_path_part(name)


def support_nodes(model) -> np.ndarray:
    """Global node index of every support of the model, in scene order."""
    by_id = {m.id: m for m in model.filaments}
    out = []
    for s in model.spec.supports:
        m = by_id[s.filament]
        j = 0 if s.at == "start" else len(m.nodes) - 1 if s.at == "end" else int(s.at)
        out.append(int(m.nodes[j]))
    return np.asarray(out, np.int64)


def crosslink_nodes(model) -> np.ndarray:
    """Nodes that belong to two or more filaments (none until networks share nodes)."""
    if len(model.filaments) < 2:
        return np.zeros(0, np.int64)
    nodes, counts = np.unique(
        np.concatenate([m.nodes for m in model.filaments]), return_counts=True
    )
    return nodes[counts > 1]


def _fold(wrap, P: np.ndarray) -> list[np.ndarray]:
    """A filament's unwrapped polyline ``P`` (k, dim) folded into the periodic cell: pieces
    between boundary crossings, each shifted by its first node's image; the element that
    crosses stays with the piece before it (it reaches past the face)."""
    shift = wrap(P) - P
    change = np.flatnonzero(np.any(np.abs(np.diff(shift, axis=0)) > 1e-9, axis=1))
    out, start = [], 0
    for c in [*change.tolist(), len(P) - 1]:
        out.append(P[start : c + 2] + shift[start])
        start = c + 1
    return [o for o in out if len(o) >= 2]


def _tuid(hi: int, lo: int) -> bytes:
    return int(hi).to_bytes(8, "big") + int(lo).to_bytes(8, "big")


_ROW = 1 << 40
_CHUNK = 2 << 40
_STATIC = 3 << 40


def _identified(chunk, row_ids: list[bytes], chunk_id: bytes):
    """The chunk with the given row ids and chunk id (deterministic instead of clock-based)."""
    import pyarrow as pa
    from rerun.chunk import Chunk

    rb = chunk.to_record_batch()
    i = rb.schema.get_field_index("rerun.controls.RowId")
    rb = rb.set_column(i, rb.schema.field(i), pa.array(row_ids, pa.binary(16)))
    md = dict(rb.schema.metadata or {})
    md[b"rerun:id"] = ("chunk_" + chunk_id.hex().upper()).encode()
    out = Chunk.from_record_batch(rb.replace_schema_metadata(md))
    if len(out) != 1:
        raise RecordingError("internal error: an identified chunk split into several")
    return out[0]


class RerunReporter(Reporter):
    """Record a run to a rerun ``.rrd`` file (see the module docstring for the layout).

    Parameters
    ----------
    path : str or Path
        Output file (overwritten).
    every : int
        Record every this many steps (and the last step); >= 1.
    scene : Scene, optional
        Scene to store; default: rebuilt from the simulation (:func:`scene_of`).
    member : int
        Ensemble member whose centrelines are logged as line strips (``q`` holds all members).
    batch_frames, batch_bytes, flush_seconds
        A batch is sent and flushed when it holds this many frames, this many bytes of ``q``, or
        when this much wall time passed since the last batch.
    handle_sigterm : bool
        Turn SIGTERM into ``SystemExit(143)`` while recording (main thread, default handler only).
    carry : tuple (steps, times, q), optional
        Frames of an earlier part of the run (steps before the start state) logged first, as if
        reported; used when resuming from a checkpoint.
    """

    def __init__(
        self,
        path,
        every: int = 100,
        *,
        scene: Scene | None = None,
        member: int = 0,
        batch_frames: int = 256,
        batch_bytes: int = 8 << 20,
        flush_seconds: float = 2.0,
        handle_sigterm: bool = True,
        carry=None,
    ):
        if int(every) < 1:
            raise ValueError("rerun recording: every must be >= 1")
        super().__init__(every)
        self.path = Path(path)
        self.scene = scene
        self.member = int(member)
        self.batch_frames = max(1, int(batch_frames))
        self.batch_bytes = int(batch_bytes)
        self.flush_seconds = float(flush_seconds)
        self.handle_sigterm = handle_sigterm
        self.carry = carry
        self.rec = None
        self.frames = 0
        self._static_n = 0
        self._old_handler = None
        # SIGTERM inside report/_send is held until the buffer and the file are consistent
        self._critical = 0
        self._term_pending = False
        self._last_step: int | None = None  # last step written to the file
        self._reported: int | None = None  # last step reported
        self._obs_keys: list[str] = []
        self._fils: list = []
        self._reset_buffer()

    # -- protocol ----------------------------------------------------------------------------
    def start(self, sim, state) -> None:
        rr = import_rerun()
        model = sim.model
        B, n_red = state.q.shape
        if not 0 <= self.member < B:
            raise RecordingError(f"rerun recording: member {self.member} is not in 0..{B - 1}")
        scene = self.scene if self.scene is not None else scene_of(sim)
        yaml_text = scene.to_yaml()
        from .._version import __version__

        rid = hashlib.sha256(f"{__version__}\n{yaml_text}".encode()).hexdigest()[:32]
        self.path.parent.mkdir(parents=True, exist_ok=True)
        rec = rr.RecordingStream(APP_ID, recording_id=rid, send_properties=False)
        if not rec.is_enabled():
            raise RecordingError(
                "rerun logging is disabled (RERUN=off in the environment?); unset it to record"
            )
        rec.set_log_time_enabled(False)
        rec.set_log_tick_enabled(False)
        rec.save(self.path)
        self.rec = rec
        self._rr = rr
        self._B, self._n_red = B, n_red
        self._dim = model.dimension
        self._obs_keys = [b.key for b in sim.observables]
        self._obs_paths = [f"observables/{entity_part(k)}" for k in self._obs_keys]
        self._fils = [
            (
                f"filaments/{entity_part(m.id)}",
                model.filament_reference(i),
                m.nodes[:, None] * model.node_dofs + np.asarray(model.elements.translation_dofs),
            )
            for i, m in enumerate(model.filaments)
        ]
        # stable entity numbering for the row ids
        self._eid = {E_STATE: 1}
        for k, p in enumerate(self._obs_paths):
            self._eid[p] = 2 + k
        for k, (p, _, _) in enumerate(self._fils):
            self._eid[p] = 2 + len(self._obs_paths) + k
        self._eid[E_ACCEPTANCE] = 2 + len(self._obs_paths) + len(self._fils)
        # periodic cells: also each filament folded into the cell (``wrapped/<id>``), as one
        # strip per piece between boundary crossings
        self._wrap = model.wrap if model.periodic is not None else None
        self._wrapped = [f"wrapped/{entity_part(m.id)}" for m in model.filaments]
        if self._wrap is not None:
            for k, p in enumerate(self._wrapped):
                self._eid[p] = 3 + len(self._obs_paths) + len(self._fils) + k
        meta = {
            "format": FORMAT,
            "femld_version": __version__,
            "seed": int(sim.run_spec.seed),
            "ensemble": int(B),
            "n_red": int(n_red),
            "dimension": int(model.dimension),
            "every": int(self.every),
            "member": int(self.member),
            "integrator": json.dumps(
                {"type": sim.integrator.name, "dt": sim.integrator.dt, **sim.integrator.options}
            ),
            "observables": json.dumps(dict(zip(self._obs_keys, self._obs_paths, strict=True))),
            "filaments": json.dumps(
                {m.id: p for m, (p, _, _) in zip(model.filaments, self._fils, strict=True)}
            ),
        }
        self._reset_buffer()
        self._send_static(E_META, rr.AnyValues.columns(**{k: [v] for k, v in meta.items()}))
        self._send_static(E_SCENE, rr.TextDocument.columns(text=[yaml_text]))
        pts = {E_SUPPORTS: support_nodes(model), E_XLINKS: crosslink_nodes(model)}
        P = rr.Points2D if self._dim == 2 else rr.Points3D
        for path, nodes in pts.items():
            if len(nodes):
                self._send_static(path, P.columns(positions=model.X[nodes]).partition([len(nodes)]))
        self._status(False, int(state.step), "")
        rec.flush()
        self._install_sigterm()
        self._t_last = time.perf_counter()
        if self.carry is not None:
            from ..observables import evaluate

            steps, times, q = self.carry
            for s, t, qi in zip(steps, times, q, strict=True):
                if s >= state.step:
                    break
                qi = np.asarray(qi, float)
                x = model.full(qi)
                vals = evaluate(model, sim.observables, x)
                self.report(sim, Snapshot(step=int(s), t=float(t), q=qi, x=x, observables=vals))
            self._send()

    def report(self, sim, snap: Snapshot) -> None:
        self._critical += 1
        try:
            self._report(snap)
        finally:
            self._critical -= 1
        self._raise_pending()

    def _report(self, snap: Snapshot) -> None:
        if self._reported is not None and snap.step <= self._reported:
            return
        self._reported = int(snap.step)
        self._steps.append(int(snap.step))
        self._times.append(float(snap.t))
        self._q.append(np.array(snap.q, dtype=np.float64, copy=True))
        for k in self._obs_keys:
            self._obs[k].append(float(np.mean(snap.observables[k])))
        if snap.accepted is not None and snap.step > 0:
            self._acc.append((int(snap.step), float(np.mean(snap.accepted)) / snap.step))
        xm = snap.x[self.member]
        for k, (_, X0, idx) in enumerate(self._fils):
            self._pos[k].append(X0 + xm[idx])
        self.frames += 1
        if (
            len(self._steps) >= self.batch_frames
            or len(self._steps) * self._B * self._n_red * 8 >= self.batch_bytes
            or time.perf_counter() - self._t_last >= self.flush_seconds
        ):
            self._send()

    def close(self, sim, state, error=None) -> None:
        # a second SIGTERM while closing terminates at once (the first one brought us here)
        self._restore_sigterm()
        rec = self.rec
        if rec is None:
            return
        try:
            try:
                self._send()
            except Exception:
                if error is None:
                    raise
                self._reset_buffer()  # the run failed anyway: still say so in the status
            last = self._last_step if self._last_step is not None else int(state.step)
            msg = "" if error is None else f"{type(error).__name__}: {error}".strip(": ")
            self._status(error is None, last, msg)
            rec.flush()
        except Exception as e:
            if error is None:
                raise
            # the run already failed: keep its error, say what was lost here
            warnings.warn(
                f"rerun recording {self.path}: could not write the last frames ({e})",
                RuntimeWarning,
                stacklevel=2,
            )
        finally:
            self.rec = None
            rec.disconnect()

    # -- internals ---------------------------------------------------------------------------
    def _reset_buffer(self) -> None:
        self._steps: list[int] = []
        self._times: list[float] = []
        self._q: list[np.ndarray] = []
        self._obs: dict[str, list[float]] = {k: [] for k in self._obs_keys}
        self._pos: list[list[np.ndarray]] = [[] for _ in self._fils]
        self._acc: list[tuple[int, float]] = []

    def _send_static(self, path: str, columns) -> None:
        from rerun.chunk import Chunk

        ch = Chunk.from_columns(path, [], columns)
        self._static_n += 1
        rows = [_tuid(_STATIC, self._static_n * 1024 + i) for i in range(ch.num_rows)]
        self.rec.send_chunks(_identified(ch, rows, _tuid(_STATIC | 1 << 32, self._static_n)))

    def _status(self, complete: bool, last_step: int, error: str) -> None:
        rr = self._rr
        self._send_static(
            E_STATUS,
            rr.AnyValues.columns(
                complete=[bool(complete)], last_step=[int(last_step)], error=[error]
            ),
        )

    def _temporal(self, path: str, indexes, columns, steps: np.ndarray) -> None:
        from rerun.chunk import Chunk

        ch = Chunk.from_columns(path, indexes, columns)
        e = self._eid[path]
        rows = [_tuid(_ROW | e, int(s)) for s in steps]
        self.rec.send_chunks(_identified(ch, rows, _tuid(_CHUNK | e, int(steps[0]))))

    def _send(self) -> None:
        self._critical += 1
        try:
            self._send_batch()
        finally:
            self._critical -= 1
        self._raise_pending()

    def _raise_pending(self) -> None:
        if self._term_pending and self._critical == 0 and self._old_handler is not None:
            self._term_pending = False
            raise SystemExit(128 + signal.SIGTERM)

    def _send_batch(self) -> None:
        self._t_last = time.perf_counter()
        if not self._steps:
            return
        import pyarrow as pa

        rr = self._rr
        n = len(self._steps)
        steps = np.asarray(self._steps, np.int64)
        times = np.asarray(self._times, np.float64)
        idx = [
            rr.TimeColumn(TL_STEP, sequence=steps),
            rr.TimeColumn(TL_TIME, duration=times),
        ]
        # list<double> arrays built directly: AnyValues would go through Python lists
        w = self._B * self._n_red
        qa = pa.ListArray.from_arrays(
            pa.array(np.arange(n + 1, dtype=np.int32) * w), pa.array(np.stack(self._q).ravel())
        )
        ta = pa.ListArray.from_arrays(pa.array(np.arange(n + 1, dtype=np.int32)), pa.array(times))
        cols = [*rr.AnyValues.columns(q=qa), *rr.AnyValues.columns(t=ta)]
        if len(cols) != 2:
            raise RecordingError("rerun recording: the state columns could not be built")
        self._temporal(E_STATE, idx, cols, steps)
        for k, path in zip(self._obs_keys, self._obs_paths, strict=True):
            self._temporal(path, idx, rr.Scalars.columns(scalars=np.asarray(self._obs[k])), steps)
        if self._acc:  # Metropolis integrators: acceptance rate since t = 0 at each frame
            a_steps = np.array([a[0] for a in self._acc], np.int64)
            a_idx = [
                rr.TimeColumn(TL_STEP, sequence=a_steps),
                rr.TimeColumn(TL_TIME, duration=times[np.isin(steps, a_steps)]),
            ]
            a_val = np.array([a[1] for a in self._acc])
            self._temporal(E_ACCEPTANCE, a_idx, rr.Scalars.columns(scalars=a_val), a_steps)
        Strips = rr.LineStrips2D if self._dim == 2 else rr.LineStrips3D
        for k, (path, _, _) in enumerate(self._fils):
            self._temporal(path, idx, Strips.columns(strips=self._pos[k]), steps)
            if self._wrap is not None:
                pieces = [_fold(self._wrap, P) for P in self._pos[k]]
                cols = Strips.columns(strips=[s for f in pieces for s in f])
                self._temporal(
                    self._wrapped[k], idx, cols.partition([len(f) for f in pieces]), steps
                )
        self.rec.flush()
        self._last_step = int(steps[-1])
        self._reset_buffer()
        self._t_last = time.perf_counter()

    def _install_sigterm(self) -> None:
        if not self.handle_sigterm or threading.current_thread() is not threading.main_thread():
            return
        try:
            if signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
                return

            def _term(signum, frame):  # noqa: ARG001
                if self._critical:  # half-appended frame or half-sent batch: finish it first
                    self._term_pending = True
                    return
                raise SystemExit(128 + signal.SIGTERM)

            self._old_handler = signal.signal(signal.SIGTERM, _term)
        except (ValueError, OSError, AttributeError):  # pragma: no cover - exotic platforms
            self._old_handler = None

    def _restore_sigterm(self) -> None:
        if self._old_handler is not None:
            try:
                signal.signal(signal.SIGTERM, self._old_handler)
            except (ValueError, OSError):  # pragma: no cover
                pass
            self._old_handler = None
