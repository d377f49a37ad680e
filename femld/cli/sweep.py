"""``femld sweep SWEEP.yaml --out DIR``: run a parameter sweep from the command line.

Wire it into the main parser with ``add_sweep_command(subparsers)``; standalone it runs as
``python -m femld.cli.sweep SWEEP.yaml --out DIR ...``.  A bad sweep spec raises
:class:`~femld.scene.SceneError` (one line, exit code 2 through the main CLI); a sweep whose
points went non-finite exits 1 after writing everything else.
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["add_sweep_command", "cmd_sweep", "main"]

_HELP = "run a parameter sweep; write DIR/results.parquet, DIR/results.csv and DIR/points/"


def _positive(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"{n}: give a positive number of workers")
    return n


def _add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", help="sweep file (YAML): scene, vary, replicas, zip")
    p.add_argument("--out", required=True, help="output directory")
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=_positive,
        default=None,
        metavar="N",
        help="local process pool of N workers (default: all cores; 1 = in this process)",
    )
    where.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDR",
        help="existing Dask scheduler, tcp://HOST:PORT (default: $DASK_SCHEDULER_ADDRESS)",
    )
    where.add_argument(
        "--local-cluster",
        type=_positive,
        default=None,
        metavar="N",
        help="start a Dask LocalCluster of N worker processes for this sweep",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="keep the points already finished in DIR by this sweep, compute the rest",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar, no printout")


def add_sweep_command(subparsers) -> argparse.ArgumentParser:
    """Add the ``sweep`` subcommand to an ``argparse`` subparsers object (sets ``fn``)."""
    p = subparsers.add_parser("sweep", help=_HELP, description=_HELP)
    _add_arguments(p)
    p.set_defaults(fn=cmd_sweep)
    return p


def cmd_sweep(args) -> int:
    """Run the sweep named by ``args``; raises SceneError for a bad spec or option."""
    from ..sweep.runner import run_sweep
    from ..sweep.spec import load_spec, plan_tasks

    sw = load_spec(args.spec)
    quiet = bool(getattr(args, "quiet", False))
    n_tasks = sum(len(plan_tasks(p, sw.spec.layout)) for p in sw.points)
    if not quiet:
        print(
            f"sweep {args.spec}: {len(sw.points)} points x {sw.spec.replicas} replicas "
            f"({n_tasks} tasks) -> {args.out}"
        )
    try:
        res = run_sweep(
            sw,
            args.out,
            workers=getattr(args, "workers", None),
            scheduler=getattr(args, "scheduler", None),
            local_cluster=getattr(args, "local_cluster", None),
            resume=bool(getattr(args, "resume", False)),
            progress=None if not quiet else False,
        )
    except KeyboardInterrupt:
        print(
            f"femld: sweep interrupted; finished points are in {args.out}/points, "
            "rerun with --resume to compute the rest",
            file=sys.stderr,
        )
        raise
    except Exception as e:
        # the backend gave up (pool broken again and again, dask KilledWorker, timeout)
        if not isinstance(e, RuntimeError | TimeoutError) and type(e).__name__ != "KilledWorker":
            raise
        print(
            f"femld: sweep stopped: {type(e).__name__}: {e}; finished points are in "
            f"{args.out}/points, rerun with --resume to compute the rest",
            file=sys.stderr,
        )
        return 1
    if not quiet:
        files = ", ".join(str(f) for f in res.files)
        reused = f", {len(res.reused)} reused from an earlier run" if res.reused else ""
        where = f" on {res.backend}" if res.tasks_run else ""
        print(
            f"{len(res.rows)} points in {res.wall_s:.1f} s{where} "
            f"({len(res.computed)} computed{reused}): {files}"
        )
    if res.failed:
        print(
            f"femld: {len(res.failed)} point(s) went non-finite (see their points/<index>.json "
            f"'error'): {res.failed}",
            file=sys.stderr,
        )
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    """Standalone entry point with the error conventions of ``femld``'s CLI."""
    from .common import run_command

    p = argparse.ArgumentParser(prog="femld sweep", description=_HELP)
    _add_arguments(p)
    return run_command(cmd_sweep, p.parse_args(argv))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
