"""Checkpoints: save a run at a step boundary and resume it bitwise identically.

``CheckpointReporter(path, every=10000)`` writes ``path`` (an ``.npz`` file, no pickles) every
``every`` steps and at the last step.  It holds everything a resumed run needs: the scene YAML,
the step, time and state ``q`` of every ensemble member, the full ``bit_generator`` state of
the random stream, the femld version, and the options of the run (checkpoint interval,
recording path).  The file is written to a temporary name, flushed to disk and moved into place
with :func:`os.replace`, so it is always either the previous or the new checkpoint.  Two sha256
checksums are stored and checked on load: one of the payload (the arrays; entry ``sha256``) and
one of the whole file (in the zip archive comment), so any changed, missing or added byte is
detected and the checkpoint refused.

The samples that ``summary.json`` averages (every ``run.sample_every`` steps, all ensemble
members) are appended to a side file ``path + ".samples"`` (raw float64 rows
``[step, t, obs_1[0..B), obs_2[0..B), ...]``): the checkpoint records how many rows are valid
and their sha256, so the side file only grows by the new rows at each checkpoint instead of the
whole history being rewritten.  Keep the two files together.

Checkpoints happen between two ``advance`` calls of the integrator; the random stream of every
integrator is the same whatever the block sizes it is drawn in, so :func:`resume` continues the
run exactly: its states (and its recording, if both record) equal those of an uninterrupted run,
and its summary covers the whole run (the samples before the checkpoint come from the side file).
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._version import __version__
from ..errors import SceneError
from ..integrators.base import State
from ..reporters.base import Reporter, Snapshot
from .format import check_compatible

__all__ = [
    "CheckpointError",
    "Checkpoint",
    "CheckpointReporter",
    "load_checkpoint",
    "resume",
    "ResumeResult",
    "samples_path",
]

#: checkpoint layout version; readers refuse a newer one
CK_FORMAT = 1
#: checkpoint entries holding :attr:`State.extra` (the integrator's own state)
EXTRA_PREFIX = "extra__"
#: checkpoint entries holding :attr:`State.params` (a protocol's control parameters)
PARAM_PREFIX = "param__"


class CheckpointError(SceneError):
    """A checkpoint that is missing, corrupted, foreign or from a newer femld."""


def samples_path(path) -> Path:
    """The side file holding the samples of checkpoint ``path``."""
    p = Path(path)
    return p.with_name(p.name + ".samples")


def _digest(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for k in sorted(arrays):
        if k == "sha256":
            continue
        a = np.ascontiguousarray(arrays[k])
        h.update(k.encode())
        h.update(b"\0" + a.dtype.str.encode() + b"\0" + repr(a.shape).encode() + b"\0")
        h.update(a.tobytes())
    return h.hexdigest()


def _fsync_dir(d: Path) -> None:
    try:
        fd = os.open(d, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


_SEAL = b"femld-sha256:"
_SEAL_LEN = len(_SEAL) + 64


def _seal(data: bytes) -> bytes:
    """Append the sha256 of the whole zip file as its archive comment.

    The comment is the last field of a zip file, preceded by its 2-byte length (0 as numpy
    writes it): the seal covers every byte before that length field.
    """
    if data[-2:] != b"\0\0":
        raise CheckpointError("internal error: unexpected zip layout when sealing a checkpoint")
    body = data[:-2]
    return (
        body + _SEAL_LEN.to_bytes(2, "little") + _SEAL + hashlib.sha256(body).hexdigest().encode()
    )


def _check_seal(data: bytes, path: Path) -> None:
    tail = data[-_SEAL_LEN:]
    body = data[: -_SEAL_LEN - 2]
    ok = (
        len(data) > _SEAL_LEN + 22
        and tail.startswith(_SEAL)
        and data[-_SEAL_LEN - 2 : -_SEAL_LEN] == _SEAL_LEN.to_bytes(2, "little")
        and hashlib.sha256(body).hexdigest().encode() == tail[len(_SEAL) :]
    )
    if not ok:
        raise CheckpointError(
            f"checkpoint {path} is corrupted or truncated (its sha256 seal does not match its "
            "contents); refusing to resume"
        )


def _write_atomic(path: Path, arrays: dict[str, np.ndarray]) -> None:
    import io

    arrays = dict(arrays)
    arrays["sha256"] = np.array(_digest(arrays))
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    data = _seal(buf.getvalue())
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    _fsync_dir(path.parent)


def _rng_from_state(state: dict) -> np.random.Generator:
    name = state.get("bit_generator")
    cls = getattr(np.random, str(name), None)
    if cls is None or not isinstance(cls, type) or not issubclass(cls, np.random.BitGenerator):
        raise CheckpointError(f"checkpoint names an unknown bit generator {name!r}")
    bg = cls()
    bg.state = state
    return np.random.Generator(bg)


@dataclass
class Checkpoint:
    """A verified checkpoint (see :func:`load_checkpoint`)."""

    path: Path
    scene_yaml: str
    step: int
    t: float
    q: np.ndarray
    rng_state: dict[str, Any]
    version: str
    obs_keys: list[str]
    samples_rows: int
    samples_sha256: str
    options: dict[str, Any] = field(default_factory=dict)
    accepted: np.ndarray | None = None  #: accepted moves per member (Metropolis integrators)
    extra: dict[str, np.ndarray] = field(default_factory=dict)  #: the integrator's own state
    params: dict[str, float] = field(default_factory=dict)  #: a protocol's control parameters
    _samples: bytes = b""

    @property
    def scene(self):
        from ..scene import Scene

        return Scene.from_yaml(self.scene_yaml)

    def state(self) -> State:
        """The saved state, with its random stream where it was."""
        acc = None if self.accepted is None else self.accepted.copy()
        return State(
            q=self.q.copy(),
            t=self.t,
            step=self.step,
            rng=_rng_from_state(self.rng_state),
            accepted=acc,
            extra={k: v.copy() for k, v in self.extra.items()},
            params=dict(self.params),
        )

    @property
    def row_len(self) -> int:
        return 2 + len(self.obs_keys) * self.q.shape[0]

    def samples(self) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """``(steps, times, {key: (n, B)})`` of the samples before the checkpoint step."""
        rows = np.frombuffer(self._samples, dtype="<f8").reshape(self.samples_rows, self.row_len)
        B = self.q.shape[0]
        steps = rows[:, 0].astype(np.int64)
        times = rows[:, 1].copy()
        out = {k: rows[:, 2 + i * B : 2 + (i + 1) * B].copy() for i, k in enumerate(self.obs_keys)}
        return steps, times, out


def _scalar(arrays, key, path):
    if key not in arrays:
        raise CheckpointError(f"{path} is not a femld checkpoint (no '{key}' entry)")
    return arrays[key][()]


def load_checkpoint(path) -> Checkpoint:
    """Read and verify a checkpoint and its samples file; raise :class:`CheckpointError`."""
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"checkpoint {str(path)!r} does not exist")
    import io

    data = path.read_bytes()
    if not data.startswith(b"PK"):
        raise CheckpointError(f"{path} is not a femld checkpoint (not an .npz file)")
    _check_seal(data, path)
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as e:
        raise CheckpointError(
            f"checkpoint {path} is corrupted or not a femld checkpoint ({type(e).__name__}: "
            f"{e}); refusing to resume"
        ) from None
    if "sha256" not in arrays or "format" not in arrays:
        raise CheckpointError(f"{path} is not a femld checkpoint (no format/checksum entries)")
    if str(arrays["sha256"][()]) != _digest(arrays):
        raise CheckpointError(
            f"checkpoint {path} is corrupted (sha256 of its contents does not match the stored "
            "checksum); refusing to resume"
        )
    version = str(_scalar(arrays, "femld_version", path))
    fmt = int(_scalar(arrays, "format", path))
    check_compatible(
        version,
        fmt,
        CK_FORMAT,
        newer=f"checkpoint {path} was written by femld {{version}}, which is newer than this "
        "femld {this}; upgrade femld to resume it",
        layout=f"checkpoint {path} has format {{fmt}}; this femld {{this}} reads <= {{max_fmt}}",
        error=CheckpointError,
    )
    ck = Checkpoint(
        path=path,
        scene_yaml=str(_scalar(arrays, "scene_yaml", path)),
        step=int(_scalar(arrays, "step", path)),
        t=float(_scalar(arrays, "t", path)),
        q=np.asarray(arrays["q"], np.float64),
        rng_state=json.loads(str(_scalar(arrays, "rng_state", path))),
        version=version,
        obs_keys=json.loads(str(_scalar(arrays, "obs_keys", path))),
        samples_rows=int(_scalar(arrays, "samples_rows", path)),
        samples_sha256=str(_scalar(arrays, "samples_sha256", path)),
        options=json.loads(str(_scalar(arrays, "options", path))),
        accepted=np.asarray(arrays["accepted"], np.int64) if "accepted" in arrays else None,
        extra={
            k.removeprefix(EXTRA_PREFIX): np.asarray(v)
            for k, v in arrays.items()
            if k.startswith(EXTRA_PREFIX)
        },
        params={
            k.removeprefix(PARAM_PREFIX): float(v[()])
            for k, v in arrays.items()
            if k.startswith(PARAM_PREFIX)
        },
    )
    sp = samples_path(path)
    n = ck.samples_rows * ck.row_len * 8
    if n:
        if not sp.exists():
            raise CheckpointError(
                f"the samples file {sp} of checkpoint {path} is missing; keep it next to the "
                "checkpoint"
            )
        with open(sp, "rb") as f:
            data = f.read(n)
        if len(data) != n or hashlib.sha256(data).hexdigest() != ck.samples_sha256:
            raise CheckpointError(
                f"the samples file {sp} of checkpoint {path} is corrupted or truncated "
                "(checksum mismatch); refusing to resume"
            )
        ck._samples = data
    try:
        ck.scene  # noqa: B018 - validate now, not in the middle of resuming
    except Exception as e:
        raise CheckpointError(
            f"checkpoint {path}: the stored scene does not validate: {e}"
        ) from None
    return ck


class CheckpointReporter(Reporter):
    """Write a checkpoint every ``every`` steps and at the last step (see module docstring).

    Parameters
    ----------
    path : str or Path
        Checkpoint file (``.npz``); its samples go to ``path + ".samples"``.
    every : int
        Steps between checkpoints (>= 1).
    scene : Scene, optional
        Scene to store; default: rebuilt from the simulation.
    options : dict, optional
        JSON-able run options stored with the checkpoint (``resume`` reads ``rerun``,
        ``rerun_every`` and ``out``).
    resume : Checkpoint, optional
        The checkpoint this run resumes from: its samples are kept and appended to.
    """

    def __init__(self, path, every: int = 10000, *, scene=None, options=None, resume=None):
        if int(every) < 1:
            raise ValueError("checkpoint every must be >= 1")
        super().__init__(every)
        self.path = Path(path)
        self.scene = scene
        self.options = dict(options or {})
        self.options["checkpoint_every"] = int(every)
        self.resume_from: Checkpoint | None = resume
        self.written: list[int] = []

    def start(self, sim, state) -> None:
        from ..reporters.rerun import scene_of

        self._rng = state.rng
        self._se = sim.run_spec.sample_every
        self._start = int(state.step)
        self._B = state.q.shape[0]
        self._keys = [b.key for b in sim.observables]
        self._yaml = (self.scene if self.scene is not None else scene_of(sim)).to_yaml()
        self._rows: list[np.ndarray] = []
        self._spath = samples_path(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._hash = hashlib.sha256()
        self._n_rows = 0
        ck = self.resume_from
        if ck is not None:
            if ck.obs_keys != self._keys or ck.q.shape != state.q.shape:
                raise CheckpointError("the resumed run does not match its checkpoint")
            self._hash.update(ck._samples)
            self._n_rows = ck.samples_rows
            with open(self._spath, "r+b" if self._spath.exists() else "wb") as f:
                f.truncate(len(ck._samples))
                f.seek(0)
                if f.read() != ck._samples:
                    f.seek(0)
                    f.write(ck._samples)
                    f.truncate(len(ck._samples))
        else:
            with open(self._spath, "wb"):
                pass

    def next_step(self, step: int, n_steps: int) -> int:
        return min(
            (step // self._se + 1) * self._se, (step // self.every + 1) * self.every, n_steps
        )

    def wants(self, step: int, n_steps: int) -> bool:
        return step == n_steps or step % self._se == 0 or step % self.every == 0

    def report(self, sim, snap: Snapshot) -> None:
        if snap.step % self._se == 0 and (not self._rows or self._rows[-1][0] < snap.step):
            row = np.empty(2 + len(self._keys) * self._B)
            row[0], row[1] = snap.step, snap.t
            for i, k in enumerate(self._keys):
                row[2 + i * self._B : 2 + (i + 1) * self._B] = snap.observables[k]
            self._rows.append(row)
        due = snap.step % self.every == 0 or snap.step == sim.n_steps
        if due and snap.step != self._start:
            self._write(sim, snap)

    def _write(self, sim, snap: Snapshot) -> None:
        done = [r for r in self._rows if r[0] < snap.step]
        self._rows = [r for r in self._rows if r[0] >= snap.step]
        if done:
            data = np.stack(done).astype("<f8").tobytes()
            with open(self._spath, "ab") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            self._hash.update(data)
            self._n_rows += len(done)
        arrays = {
            "format": np.array(CK_FORMAT),
            "femld_version": np.array(__version__),
            "scene_yaml": np.array(self._yaml),
            "step": np.array(int(snap.step), np.int64),
            "t": np.array(float(snap.t)),
            "q": np.array(snap.q, np.float64),
            "rng_state": np.array(json.dumps(self._rng.bit_generator.state)),
            "n_steps": np.array(int(sim.n_steps), np.int64),
            "obs_keys": np.array(json.dumps(self._keys)),
            "samples_rows": np.array(self._n_rows, np.int64),
            "samples_sha256": np.array(self._hash.hexdigest()),
            "options": np.array(json.dumps(self.options)),
        }
        if snap.accepted is not None:  # the accept/reject count is part of the state
            arrays["accepted"] = np.array(snap.accepted, np.int64)
        for k, v in (snap.extra or {}).items():  # and so is the integrator's own state
            arrays[EXTRA_PREFIX + k] = np.array(v)
        for k, v in (snap.params or {}).items():  # and the protocol's control parameters
            arrays[PARAM_PREFIX + k] = np.array(float(v))
        _write_atomic(self.path, arrays)
        self.written.append(int(snap.step))


@dataclass
class ResumeResult:
    result: Any  #: the resumed part's :class:`femld.simulation.Result`
    summary: dict[str, Any]  #: summary of the whole run (samples before and after)
    checkpoint: Checkpoint
    notes: list[str] = field(default_factory=list)


def resume(
    path,
    *,
    rerun: str | Path | bool | None = None,
    rerun_every: int | None = None,
    checkpoint_every: int | None = None,
    progress: bool = False,
) -> ResumeResult:
    """Continue the run saved in checkpoint ``path`` to its end.

    Checkpointing goes on into the same file.  Recording: ``rerun=None`` continues the
    recording the checkpointed run was making (its ``.rrd`` is rewritten with the frames before
    the checkpoint step followed by the resumed ones), a path records there, ``False`` records
    nothing.
    """
    from ..api import build_simulation
    from ..reporters.summary import run_summary

    t0 = time.perf_counter()
    ck = load_checkpoint(path)
    scene = ck.scene
    notes: list[str] = []
    opts = dict(ck.options)
    model = scene.compile()
    reporters: list[Reporter] = []
    rr_path = opts.get("rerun") if rerun is None else (None if rerun is False else str(rerun))
    if rr_path:
        from ..reporters.rerun import RerunReporter

        every = int(rerun_every or opts.get("rerun_every") or 100)
        carry = _carry_frames(Path(rr_path), ck, scene, notes)
        opts["rerun"], opts["rerun_every"] = str(Path(rr_path).resolve()), every
        reporters.append(RerunReporter(rr_path, every, scene=scene, carry=carry))
    ck_every = int(checkpoint_every or opts.get("checkpoint_every") or 10000)
    reporters.insert(0, CheckpointReporter(ck.path, ck_every, scene=scene, options=opts, resume=ck))
    sim = build_simulation(scene, model, reporters, progress)
    state = ck.state()
    if state.q.shape != (scene.run.ensemble, model.n_red):
        raise CheckpointError(
            f"checkpoint {ck.path}: state shape {state.q.shape} does not match its scene "
            f"({scene.run.ensemble}, {model.n_red})"
        )
    res = sim.run(state)
    steps0, times0, samples0 = ck.samples()
    times = np.concatenate([times0, res.times])
    steps = np.concatenate([steps0, res.steps])
    samples = {
        k: np.concatenate([samples0[k].reshape(-1, state.q.shape[0]), res.samples[k]])
        for k in res.samples
    }
    summary = run_summary(sim, times, steps, samples, res.state, time.perf_counter() - t0)
    summary["resumed_from"] = {"checkpoint": str(ck.path), "step": ck.step}
    return ResumeResult(res, summary, ck, notes)


def _carry_frames(rr_path: Path, ck: Checkpoint, scene, notes: list[str]):
    """Frames before the checkpoint step from the recording being continued (or None)."""
    if not rr_path.exists():
        if ck.step > 0:
            notes.append(
                f"recording {rr_path} not found: the new recording starts at step {ck.step}"
            )
        return None
    from .replay import RecordingError, load

    try:
        old = load(rr_path)
    except RecordingError as e:
        bad = rr_path.with_name(rr_path.name + ".unreadable")
        os.replace(rr_path, bad)
        notes.append(f"{e}; moved it to {bad}; the new recording starts at step {ck.step}")
        return None
    if old.scene.to_yaml() != scene.to_yaml() or old.seed != scene.run.seed:
        notes.append(
            f"recording {rr_path} is of another scene or seed: it is replaced by a recording "
            f"that starts at step {ck.step}"
        )
        return None
    keep = old.steps < ck.step
    return old.steps[keep], old.times[keep], old.q[keep]
