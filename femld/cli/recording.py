"""Command line for recordings: ``femld replay | export | resume | plot | view`` and the
``femld run`` options ``--rerun PATH --rerun-every N --checkpoint PATH --checkpoint-every N``.

Wiring in :mod:`femld.cli` (see :func:`add_recording_commands`, :func:`add_run_options`,
:func:`recording_reporters` and :func:`run_recorded`).  Errors are raised as
:class:`femld.SceneError` subclasses, which ``femld.cli.main`` turns into a one-line message and
exit code 2; a re-simulation that does not reproduce the recording exits with 1.

``femld view`` opens the rerun viewer (``python -m rerun_cli FILE``, shipped with rerun-sdk)
where a display exists (``DISPLAY`` or ``WAYLAND_DISPLAY`` on Linux; always on macOS and
Windows); on a headless machine it says so and exits with 2 (copy the file to a machine with a
display, or serve it with ``rerun --web-viewer FILE``).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

from ..errors import SceneError
from .common import _interrupted, _print_obs, _write_summary, check_output_path

__all__ = [
    "add_recording_commands",
    "add_run_options",
    "recording_reporters",
    "run_recorded",
]


# -- femld run ---------------------------------------------------------------------------------
def add_run_options(run_parser: argparse.ArgumentParser) -> None:
    """Add ``--rerun/--rerun-every/--checkpoint/--checkpoint-every`` to ``femld run``."""
    g = run_parser.add_argument_group("recording and checkpoints")
    g.add_argument("--rerun", metavar="PATH", default=None, help="record the run to a .rrd file")
    g.add_argument(
        "--rerun-every",
        type=int,
        default=None,
        metavar="N",
        help="record every N steps (default: the scene's record.every, else run.sample_every, "
        "so that femld replay reproduces the run's summary exactly)",
    )
    g.add_argument(
        "--checkpoint", metavar="PATH", default=None, help="write a resumable checkpoint (.npz)"
    )
    g.add_argument(
        "--checkpoint-every",
        type=int,
        default=10000,
        metavar="N",
        help="checkpoint every N steps",
    )


def _positive(value, flag: str) -> int:
    if value is None or int(value) < 1:
        raise SceneError(f"{flag} {value}: give a positive number of steps")
    return int(value)


def recording_reporters(args, scene) -> list:
    """Reporters asked for by the ``femld run`` options in ``args`` (empty list when none)."""
    reps: list = []
    rec = getattr(scene, "record", None)
    rerun = getattr(args, "rerun", None) or (rec.rerun if rec is not None else None)
    ckpt = getattr(args, "checkpoint", None)
    out = getattr(args, "out", None)
    opts = {"out": str(Path(out).resolve()) if out else None, "rerun": None}
    if rerun:
        from ..reporters.rerun import RerunReporter, import_rerun

        import_rerun()
        every = getattr(args, "rerun_every", None)
        if every is None:
            every = rec.every if rec is not None and rec.every else scene.run.sample_every
        every = _positive(every, "--rerun-every")
        opts["rerun"], opts["rerun_every"] = str(Path(rerun).resolve()), every
        reps.append(RerunReporter(rerun, every, scene=scene))
    if ckpt:
        from ..recording.checkpoint import CheckpointReporter

        every = _positive(getattr(args, "checkpoint_every", 10000), "--checkpoint-every")
        reps.insert(0, CheckpointReporter(ckpt, every, scene=scene, options=opts))
    return reps


def run_recorded(scene, reporters=(), progress: bool = False, warn=None):
    """``femld.run_scene`` with reporters: compile, build the integrator and run; ``warn`` is
    called with each of the simulation's cautions before the run starts."""
    from ..api import build_simulation

    sim = build_simulation(scene, reporters=reporters, progress=progress)
    for w in sim.warnings if warn is not None else ():
        warn(w)
    return sim.run()


# -- commands ----------------------------------------------------------------------------------
def cmd_replay(args) -> int:
    from ..recording.replay import load, replay_summary, resimulate

    rec = load(args.recording)
    if not args.quiet:
        print(rec.describe())
    if args.out or not args.resimulate:
        summary = replay_summary(rec)
        if args.out:
            dest = _write_summary(Path(args.out), summary)
        if not args.quiet:
            print(
                f"summary over {summary['replay']['frames_used']} recorded frames "
                "(those on the run's sampling grid):"
            )
            _print_obs(summary)
            if args.out:
                print(f"summary: {dest}")
    if args.resimulate:
        mismatch, n = resimulate(rec, progress=not args.quiet)
        if mismatch is not None:
            print(f"femld: {mismatch}", file=sys.stderr)
            return 1
        if not args.quiet:
            print(f"resimulation: all {n} recorded states reproduced bitwise")
    return 0


def cmd_export(args) -> int:
    from ..recording.replay import load
    from ..reporters.vtu import export_frames

    rec = load(args.recording)
    try:
        import meshio  # noqa: F401
    except ImportError:
        raise SceneError(
            "VTU export needs meshio (a femld dependency): pip install meshio"
        ) from None
    if not 0 <= args.member < rec.q.shape[1]:
        raise SceneError(
            f"--member {args.member}: the recording has ensemble members "
            f"0..{rec.q.shape[1] - 1}; pick one of them"
        )
    pvd = export_frames(rec.model, rec.steps, rec.times, rec.q, args.vtu, member=args.member)
    if not args.quiet:
        print(f"{rec.n_frames} frames of member {args.member} written; open {pvd} in ParaView")
    return 0


def cmd_resume(args) -> int:
    from ..recording.checkpoint import load_checkpoint, resume
    from ..simulation import Interrupted, NonFiniteError

    ck = load_checkpoint(args.checkpoint)
    out = args.out or ck.options.get("out") or str(Path(args.checkpoint).resolve().parent)
    if not args.out:
        check_output_path(out, "--out (from the checkpoint)", "dir")
    rerun = False if args.no_rerun else args.rerun
    if args.rerun_every is not None:
        _positive(args.rerun_every, "--rerun-every")
    if not args.quiet:
        print(f"resuming {args.checkpoint} at step {ck.step} (t = {ck.t:.6g})")
    try:
        r = resume(
            args.checkpoint, rerun=rerun, rerun_every=args.rerun_every, progress=not args.quiet
        )
    except Interrupted as e:
        e.result.summary["covers"] = _resumed_part(ck.step, e.result.summary)
        return _interrupted(
            e,
            Path(out),
            args,
            what="partial summary (resumed part only)",
            hint=f"\n  the checkpoint {args.checkpoint} holds the latest saved step: resume it "
            "again to go on",
        )
    except NonFiniteError as e:
        covers = _resumed_part(ck.step, e.result.summary)
        dest = _write_summary(Path(out), {**e.result.summary, "error": str(e), "covers": covers})
        print(
            f"femld: {e}\n  partial summary (resumed part only) written to {dest}", file=sys.stderr
        )
        return 1
    for note in r.notes:
        print(f"femld: note: {note}", file=sys.stderr)
    dest = _write_summary(Path(out), r.summary)
    if not args.quiet:
        s = r.summary
        print(f"{s['steps']} steps x ensemble {s['ensemble']} (resumed at step {ck.step})")
        _print_obs(s)
        print(f"summary: {dest}")
    return 0


def _resumed_part(step0: int, summary: dict) -> dict:
    """What a partial summary of a resumed run covers: the samples from the checkpoint's step
    on, not the run's start (those are in the summary the first part wrote, now replaced)."""
    return {
        "part": "resumed",
        "from_step": int(step0),
        "to_step": int(summary.get("steps", step0)),
        "note": f"averages over the samples from step {int(step0)} on only (the run was "
        "resumed there from its checkpoint); resume the checkpoint again for the whole run",
    }


#: file types ``femld plot --out`` writes (matplotlib's savefig formats)
PLOT_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg")


def plot_destination(out, recording) -> Path:
    """Where ``femld plot --out OUT`` writes: ``OUT`` itself when it names an image file,
    ``OUT/<recording name>.png`` when it is a directory (existing, or written with a trailing
    slash); anything else is refused, so no file is made where none was asked for."""
    p = Path(out)
    if p.is_dir() or str(out).endswith(("/", os.sep)):
        dest = p / f"{Path(recording).stem}.png"
    elif p.suffix.lower() in PLOT_SUFFIXES:
        dest = p
    else:
        raise SceneError(
            f"--out {out}: give an image file name ending in {', '.join(PLOT_SUFFIXES)}, or a "
            f"directory (existing, or written as {out}/) to get {out}/"
            f"{Path(recording).stem}.png"
        )
    return check_output_path(dest, "--out", "file")


def cmd_plot(args) -> int:
    from ..recording.replay import load, plot_recording

    dest = plot_destination(args.out, args.recording)
    rec = load(args.recording)
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise SceneError("plotting needs matplotlib: pip install 'femld[plot]'") from None
    B = rec.q.shape[1]
    if not 0 <= args.member < B:
        raise SceneError(
            f"--member {args.member}: the recording has ensemble members 0..{B - 1}; pick one "
            "of them"
        )
    if args.shapes < 0:
        raise SceneError(f"--shapes {args.shapes}: give a number of snapshots >= 0")
    dest = plot_recording(rec, dest, n_shapes=args.shapes, member=args.member)
    if not args.quiet:
        print(f"plot: {dest}")
    return 0


def has_display() -> bool:
    """True where a GUI viewer can open a window."""
    if sys.platform.startswith(("darwin", "win", "cygwin")):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def cmd_view(args) -> int:
    from ..recording.replay import load

    rec = load(args.recording)  # refuse bad files before starting a viewer
    if not has_display():
        raise SceneError(
            "femld view needs a display, and this machine has none (DISPLAY and WAYLAND_DISPLAY "
            f"are unset); copy {rec.path} to a machine with one, or run "
            f"`rerun --web-viewer {rec.path}` and open the printed address in a browser"
        )
    cmd = [sys.executable, "-m", "rerun_cli", str(rec.path)]
    try:
        subprocess.Popen(cmd, start_new_session=True)
    except OSError as e:
        raise SceneError(f"could not start the rerun viewer ({e})") from None
    print(f"rerun viewer started for {rec.path}")
    return 0


def add_recording_commands(sub) -> None:
    """Add ``replay``, ``export``, ``resume``, ``plot`` and ``view`` to the subparsers ``sub``."""
    text = "rebuild the summary from a .rrd recording; --resimulate checks it bitwise"
    p = sub.add_parser("replay", help=text, description=text)
    p.add_argument("recording", help=".rrd recording written by femld run --rerun")
    p.add_argument("--out", default=None, help="write DIR/summary.json (over the recorded frames)")
    p.add_argument(
        "--resimulate",
        action="store_true",
        help="re-run the stored scene and seed; exit 1 at the first state that differs",
    )
    p.add_argument("--quiet", action="store_true", help="print nothing but warnings and errors")
    p.set_defaults(fn=cmd_replay)

    text = "write a recording as ParaView .vtu frames and a .pvd"
    e = sub.add_parser("export", help=text, description=text)
    e.add_argument("recording", help=".rrd recording written by femld run --rerun")
    e.add_argument("--vtu", required=True, metavar="DIR", help="output directory")
    e.add_argument("--member", type=int, default=0, help="ensemble member")
    e.add_argument("--quiet", action="store_true", help="print nothing but warnings and errors")
    e.set_defaults(fn=cmd_export)

    text = "continue a run from its checkpoint (bitwise identical)"
    r = sub.add_parser("resume", help=text, description=text)
    r.add_argument("checkpoint", help=".npz checkpoint written by femld run --checkpoint")
    r.add_argument("--out", default=None, help="output directory (default: the run's --out)")
    r.add_argument("--quiet", action="store_true", help="print nothing but warnings and errors")
    g = r.add_mutually_exclusive_group()
    g.add_argument("--rerun", default=None, metavar="PATH", help="record to PATH")
    g.add_argument("--no-rerun", action="store_true", help="do not continue the recording")
    r.add_argument(
        "--rerun-every",
        type=int,
        default=None,
        metavar="N",
        help="record every N steps (default: the interval the run recorded at)",
    )
    r.add_argument(
        "--no-partial",
        action="store_true",
        help="on SIGINT/SIGTERM write nothing (default: the partial summary, marked 'error')",
    )
    r.set_defaults(fn=cmd_resume)

    text = (
        "PNG of the observables against time (in units of tau_1 with a bath) and a few shapes "
        "(displacements magnified, factor in the title)"
    )
    pl = sub.add_parser(
        "plot", help="PNG of the observables vs time and a few shapes", description=text
    )
    pl.add_argument("recording", help=".rrd recording written by femld run --rerun")
    pl.add_argument(
        "--out",
        required=True,
        metavar="PATH",
        help="image file (.png, .pdf, .svg), or a directory: DIR/<recording name>.png",
    )
    pl.add_argument("--shapes", type=int, default=5, help="number of shape snapshots")
    pl.add_argument("--member", type=int, default=0, help="ensemble member of the shapes")
    pl.add_argument("--quiet", action="store_true", help="print nothing but warnings and errors")
    pl.set_defaults(fn=cmd_plot)

    text = "open a recording in the rerun viewer (needs a display)"
    v = sub.add_parser("view", help=text, description=text)
    v.add_argument("recording", help=".rrd recording written by femld run --rerun")
    v.set_defaults(fn=cmd_view)
