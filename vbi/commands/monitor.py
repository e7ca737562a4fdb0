"""vbi monitor: a timeline of traffic flow, ambient vibration, temperature and damage events to one continuous
Zarr store (docs/monitoring.md)."""

from __future__ import annotations

import argparse
import sys

from vbi.commands.arguments import note_ignored_workers


def command_monitor(args: argparse.Namespace) -> int:
    """vbi monitor: a timeline's records solved on this machine's cores or a Dask cluster into one store.
    Ctrl-C keeps the records completed (resume with --resume) and exits 130; exit 1 if a record failed."""
    from vbi.execution import check_scheduler_address
    from vbi.monitor.run import run_monitor
    from vbi.monitor.timeline import load_timeline
    from vbi.study.run import check_out

    check_out(args.out, args.resume)
    scheduler = check_scheduler_address(args.scheduler) if args.scheduler is not None else None
    timeline = load_timeline(args.timeline)
    note_ignored_workers(args, scheduler)
    result = run_monitor(timeline, args.out, scheduler=scheduler, workers=None if scheduler else args.workers,
                         resume=args.resume, progress=not args.quiet, scheduler_timeout_s=args.scheduler_timeout_s)
    for record, message in list(result.errors.items())[:5]:
        print(f"vbi: warning: record {record} failed: {message}", file=sys.stderr)
    if result.interrupted:
        if not (result.path / "zarr.json").exists():
            print(f"vbi: interrupted before {result.path} was created; nothing written", file=sys.stderr)
        else:
            print(f"vbi: interrupted: {result.completed} of {result.records} records are in {result.path}; run "
                  "again with --resume to finish it", file=sys.stderr)
        return 130
    skipped = f", {result.skipped} already complete" if result.skipped else ""
    print(f"{result.path}: {result.completed} of {result.records} records done, {len(result.errors)} failed"
          f"{skipped}; {result.solved_s:g} s of timeline solved in {result.wall_s:.1f} s wall time "
          f"({result.real_time_factor:.0f}x real time)")
    return 0 if not result.errors else 1
