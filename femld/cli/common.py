"""What every ``femld`` command shares: loading a scene, writing a summary, printing the
observables, checking output paths before any work, and the error conventions of
:func:`run_command` (one line and exit code 2 for a bad scene or option, 1 for a failed run,
130/143 for an interrupt, 141 for a closed pipe).
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
from pathlib import Path

from pydantic import ValidationError

from ..errors import SceneError, format_validation_error
from ..registry import UnknownNameError
from ..scene import Scene

__all__ = [
    "run_command",
    "format_validation_error",
    "check_output_path",
    "check_outputs",
    "OUTPUTS",
]


def _load(path: str) -> Scene:
    p = Path(path)
    if not p.exists():
        raise SceneError(f"scene file {path!r} does not exist")
    return Scene.from_yaml(p)  # a directory or an unreadable file: femld.scene says so


def write_atomic(dest: Path, text: str) -> Path:
    """Write ``text`` to ``dest`` through a temporary file renamed over it (creating the
    folder): a reader, or an interrupt, never sees half a file."""
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(dest.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(dest)
    return dest


def _write_summary(out: Path, summary: dict) -> Path:
    return write_atomic(out / "summary.json", json.dumps(summary, indent=2, default=float) + "\n")


def _print_obs(summary: dict) -> None:
    for k, v in summary["observables"].items():
        sem = v["sem"]
        rel = f"  ({100 * sem / abs(v['mean']):.2f} %)" if sem and v["mean"] else ""
        sem_s = "n/a" if sem is None else f"{sem:.6g}"
        print(f"  {k}: {v['mean']:.6g} +/- {sem_s}{rel}")


def read_partial(path: Path, load, info, fingerprint: str, what: str):
    """The interrupted run's table at ``path`` for ``--resume`` (``load(text)`` parses it,
    ``info(table)`` is its dict with ``complete`` and ``fingerprint``), or None where there is
    none to resume: no file, or a complete table, which is then run again.  A file that does
    not parse, or a partial table of another scene or other options, is refused."""
    if not path.is_file():
        return None
    try:
        table = load(path.read_text())
    except (ValueError, KeyError, TypeError) as e:
        raise SceneError(
            f"--resume: {path} is not a {what} table ({e}); give another --out or remove it"
        ) from None
    meta = info(table)
    if meta.get("complete", True):
        return None
    if meta.get("fingerprint") != fingerprint:
        raise SceneError(
            f"--resume: {path} is the partial {what} of another scene or other options (its "
            "fingerprint differs); resume with the scene and options it ran, or give another "
            "--out"
        )
    return table


def _warn(text: str) -> None:
    print(f"femld: warning: {text}", file=sys.stderr)


def _checkpoint_hint(reporters) -> str:
    from ..recording.checkpoint import CheckpointReporter

    for r in reporters:
        if isinstance(r, CheckpointReporter) and r.written:
            return (
                f"\n  checkpoint of step {r.written[-1]} in {r.path}: continue with "
                f"`femld resume {r.path}`"
            )
    return ""


def _interrupted(
    e, out: Path, args, reporters=(), what: str = "partial summary", hint: str = ""
) -> int:
    """Report an interrupted run: write its partial summary unless --no-partial."""
    code = 128 + e.signum
    hint = _checkpoint_hint(reporters) + hint
    if getattr(args, "no_partial", False):
        print(f"femld: {e}; nothing written (--no-partial){hint}", file=sys.stderr)
        return code
    dest = _write_summary(out, {**e.result.summary, "error": str(e)})
    print(f"femld: {e}\n  {what} written to {dest}{hint}", file=sys.stderr)
    return code


# -- output paths ------------------------------------------------------------------------------
#: the output paths of each command: (argument, flag, "dir" or "file")
OUTPUTS: dict[str, list[tuple[str, str, str]]] = {
    "run": [
        ("out", "--out", "dir"),
        ("rerun", "--rerun", "file"),
        ("checkpoint", "--checkpoint", "file"),
    ],
    "solve": [("out", "--out", "dir")],
    "sweep": [("out", "--out", "dir")],
    "shear": [("out", "--out", "dir")],
    "replay": [("out", "--out", "dir")],
    "export": [("vtu", "--vtu", "dir")],
    "resume": [("out", "--out", "dir"), ("rerun", "--rerun", "file")],
    "network": [("out", "--out", "file")],
    "rheology": [("out", "--out", "dir")],
}


def check_output_path(path, flag: str, kind: str = "dir") -> Path:
    """Refuse an output path that cannot be written (before any work is done): a directory
    (``kind="dir"``) where a file is, or below one; a file where a directory is; a location
    that is not writable.  Nothing is created."""
    p = Path(path)
    if kind == "dir" and p.exists() and not p.is_dir():
        raise SceneError(
            f"{flag} {path}: this is an existing file, not a directory; give a directory path "
            "(it is created when missing)"
        )
    if kind == "file" and p.is_dir():
        raise SceneError(f"{flag} {path}: this is a directory; give a file path")
    parent = p if kind == "dir" else p.parent
    a = parent
    while not a.exists() and a != a.parent:
        a = a.parent
    if a.exists() and not a.is_dir():
        raise SceneError(
            f"{flag} {path}: {a} is a file, so no directory can be created under it; choose "
            "another path or move the file"
        )
    if a.exists() and not os.access(a, os.W_OK | os.X_OK):
        raise SceneError(f"{flag} {path}: {a} is not writable; choose a directory you can write to")
    if p.is_file() and not os.access(p, os.W_OK):
        raise SceneError(f"{flag} {path}: the file is not writable; choose another path")
    if a.exists() and not (kind == "dir" and p.is_dir()):
        _probe_writable(a, flag, path)
    return p


def os_error_text(e: OSError) -> str:
    """An operating-system error in plain words: the path, what went wrong, what to do (no
    errno numbers)."""
    what = (e.strerror or str(e)).lower()
    where = f"{e.filename}: " if e.filename else ""
    return (
        f"{where}{what}; check that the path exists and that you may read or write there "
        "(choose another path otherwise)"
    )


def _probe_writable(a: Path, flag: str, path) -> None:
    """Create and remove a temporary directory under ``a``: ``os.access`` says yes to root
    everywhere, also where nothing can be created (``/proc``)."""
    import tempfile

    try:
        with tempfile.TemporaryDirectory(dir=a, prefix=".femld-probe-"):
            pass
    except OSError as e:
        raise SceneError(
            f"{flag} {path}: nothing can be created under {a} ({(e.strerror or str(e)).lower()}); "
            "choose a directory you can write to"
        ) from None


def check_outputs(args, command: str | None) -> None:
    """:func:`check_output_path` for every output path ``args`` gives (see :data:`OUTPUTS`)."""
    for attr, flag, kind in OUTPUTS.get(command or "", []):
        value = getattr(args, attr, None)
        if isinstance(value, str | os.PathLike) and str(value):
            check_output_path(value, flag, kind)


# -- signals and pipes -------------------------------------------------------------------------
def _install_sigterm():
    """Turn SIGTERM into :class:`femld.simulation.Terminated` (main thread only); returns the
    previous handler to restore, or None."""
    from ..simulation import Terminated

    if threading.current_thread() is not threading.main_thread():
        return None
    pid = os.getpid()

    def _term(signum, frame):  # noqa: ARG001
        if os.getpid() != pid:  # a forked child: die as SIGTERM says
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            os.kill(os.getpid(), signal.SIGTERM)
            return
        raise Terminated()

    try:
        return signal.signal(signal.SIGTERM, _term)
    except (ValueError, OSError):  # pragma: no cover - exotic platforms
        return None


def _silence_stdout() -> None:
    """After a broken pipe: point stdout at devnull so the interpreter's final flush is quiet."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


def run_command(fn, args) -> int:
    """Run one command with femld's error conventions.

    A bad scene, option or output path prints one line naming the field and the fix and
    returns 2; a solve that does not converge (``RuntimeError``, e.g.
    ``femld.static.ConvergenceError``) returns 1; an interrupt returns 130 (``SIGINT``) or 143
    (``SIGTERM``); a closed output pipe returns 141 quietly.  No traceback in any of these
    cases.
    """
    command = getattr(args, "command", None) or getattr(fn, "__name__", "").removeprefix("cmd_")
    old = _install_sigterm()
    try:
        check_outputs(args, command)
        code = fn(args)
        sys.stdout.flush()
        return code
    except BrokenPipeError:
        _silence_stdout()
        return 128 + signal.SIGPIPE
    except ValidationError as e:
        print(f"femld: {format_validation_error(e)}", file=sys.stderr)
    except OSError as e:
        print(f"femld: {os_error_text(e)}", file=sys.stderr)
    except (SceneError, UnknownNameError, ValueError) as e:
        print(f"femld: {e}", file=sys.stderr)
    except OverflowError as e:
        print(
            f"femld: a number overflowed ({e}); a scene value is out of range: check the "
            "magnitudes of the times, materials and loads",
            file=sys.stderr,
        )
    except MemoryError:
        print(
            "femld: out of memory; lower run.ensemble, raise run.sample_every or shorten "
            "run.t_end (`femld validate` prints the run's memory estimate)",
            file=sys.stderr,
        )
        return 1
    except RuntimeError as e:  # ConvergenceError and the like: the message says what failed
        print(f"femld: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as e:
        signum = int(getattr(e, "signum", signal.SIGINT))
        print(f"femld: interrupted ({signal.Signals(signum).name})", file=sys.stderr)
        return 128 + signum
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)
    return 2
