"""The argument types of the ``vbi`` parser (each parses one option's text or says what it must be) and the
execution options the commands on Dask share."""

from __future__ import annotations

import argparse
import sys

from vbi_common.errors import InputError
from vbi_common.node_parameters import NODE_PARAMETERS
from vbi_common.scenario_limits import MAX_SEED


def terms(text: str) -> tuple[int, int]:
    """--terms IxJ: the Rayleigh–Ritz terms of eq 12, longitudinal x transverse."""
    try:
        longitudinal, transverse = (int(part) for part in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must look like 9x5 (longitudinal x transverse terms), got {text!r}") from None
    return longitudinal, transverse


def positive(name: str, limits: tuple[float, float] | None = None, unit: str = ""):
    """A parser of a positive finite number, or of one within ``limits`` (inclusive) if given."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
        if limits is None and not (value > 0 and value < float("inf")):
            raise argparse.ArgumentTypeError(f"must be positive and finite, got {text!r}")
        if limits is not None and not limits[0] <= value <= limits[1]:
            raise argparse.ArgumentTypeError(f"must be {limits[0]:g} to {limits[1]:g}{unit}, got {text!r}")
        return value

    parse.__name__ = name
    return parse


def int_in(low: int, high: int):
    """A parser of an integer from ``low`` to ``high`` (inclusive)."""
    def parse(text: str) -> int:
        value = non_negative_int(text)
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be {low} to {high}, got {value}")
        return value

    parse.__name__ = f"integer {low}-{high}"
    return parse


def seed(text: str) -> int:
    """A road profile seed, 0 to MAX_SEED."""
    value = non_negative_int(text)
    if value > MAX_SEED:
        raise argparse.ArgumentTypeError(f"must be 0 to {MAX_SEED}, got {value}")
    return value


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None


def non_negative_int(text: str) -> int:
    """An integer >= 0."""
    value = _integer(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def workers(text: str) -> int:
    """--workers: 1 to vbi.execution.max_local_workers() (0, -1 and too many get the same message)."""
    from vbi.execution import check_workers

    value = _integer(text)
    try:
        return check_workers(value)
    except InputError as error:
        raise argparse.ArgumentTypeError(str(error).split(": ", 1)[1]) from None


#: The coupling window W in steps: 1 = step by step, 0 = the whole crossing in one window.
window_steps = non_negative_int
_SPEED = NODE_PARAMETERS["vehicle_node"]["speed_m_s"]
#: A vehicle speed within the vehicle node's range.
speed = positive("speed", (_SPEED.low, _SPEED.high), " m/s")
#: Most subscribers --wait-for-subscribers waits for: the bridge node's range.
MAX_SUBSCRIBERS = NODE_PARAMETERS["bridge_node"]["wait_for_subscribers"].high


def add_execution_options(parser: argparse.ArgumentParser, scheduler_help: str, workers_default: str) -> None:
    """--scheduler, --scheduler-timeout-s and --workers of the commands on the execution layer (vbi.execution)."""
    from vbi.execution import MAX_WORKERS_PER_CPU, SCHEDULER_TIMEOUT_S

    parser.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                        help=f"run on this Dask scheduler's workers {scheduler_help}")
    parser.add_argument("--scheduler-timeout-s", type=positive("timeout", (0.1, 600.0), " s"),
                        default=SCHEDULER_TIMEOUT_S,
                        help="how long to wait for --scheduler to answer and have a worker (default %(default)g s)")
    parser.add_argument("--workers", type=workers, metavar="N",
                        help=f"local worker processes, at most {MAX_WORKERS_PER_CPU} per CPU (default: "
                             f"{workers_default}; ignored with --scheduler)")


def note_ignored_workers(args: argparse.Namespace, scheduler: str | None) -> None:
    """A note on stderr that --workers does not apply when --scheduler names a cluster."""
    if scheduler is not None and args.workers is not None:
        print(f"vbi: note: --workers {args.workers} ignored: the cluster at {scheduler} has its own workers",
              file=sys.stderr)


def add_store_options(parser: argparse.ArgumentParser, what: str, parts: str) -> None:
    """--out DIR.zarr, the execution options, --resume and --quiet of a command that writes a Zarr store of
    ``what`` (a study, a timeline) in ``parts`` (blocks, records)."""
    parser.add_argument("--out", required=True, metavar="DIR.zarr", help="the store to write (must not exist "
                        "unless --resume)")
    add_execution_options(parser, "(they must reach --out; default: a local cluster on 127.0.0.1)", "the cores")
    parser.add_argument("--resume", action="store_true", help=f"continue the store the same {what} made: only "
                        f"the {parts} not completed are run")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def interrupted(path, completed: int, total: int, parts: str) -> int:
    """The line of a store's run stopped by Ctrl-C (what it kept, or that nothing was written) and its exit
    status, 130."""
    if not (path / "zarr.json").exists():
        print(f"vbi: interrupted before {path} was created; nothing written", file=sys.stderr)
    else:
        print(f"vbi: interrupted: {completed} of {total} {parts} are in {path}; run again with --resume to finish "
              "it", file=sys.stderr)
    return 130


def run_store(args: argparse.Namespace, load, run):
    """A store command's run: ``--out`` and ``--scheduler`` checked before the input file is read (``load()``),
    then ``run(spec, out, ...)`` on the execution options (``--workers`` noted as ignored with a scheduler)."""
    from vbi.execution import check_scheduler_address
    from vbi.study.run import check_out

    check_out(args.out, args.resume)
    scheduler = check_scheduler_address(args.scheduler) if args.scheduler is not None else None
    spec = load()
    note_ignored_workers(args, scheduler)
    return run(spec, args.out, scheduler=scheduler, workers=None if scheduler else args.workers, resume=args.resume,
               progress=not args.quiet, scheduler_timeout_s=args.scheduler_timeout_s)
