"""vbi monitor: a timeline of traffic flow, ambient vibration, temperature and damage events to one continuous
Zarr store (docs/monitoring.md)."""

from __future__ import annotations

import argparse
import sys

from vbi.commands.arguments import interrupted, run_store


def command_monitor(args: argparse.Namespace) -> int:
    """vbi monitor: a timeline's records solved on this machine's cores or a Dask cluster into one store.
    Ctrl-C keeps the records completed (resume with --resume) and exits 130; exit 1 if a record failed."""
    from vbi.monitor.run import run_monitor
    from vbi.monitor.timeline import load_timeline

    result = run_store(args, lambda: load_timeline(args.timeline), run_monitor)
    for record, message in list(result.errors.items())[:5]:
        print(f"vbi: warning: record {record} failed: {message}", file=sys.stderr)
    if result.interrupted:
        return interrupted(result.path, result.completed, result.records, "records")
    skipped = f", {result.skipped} already complete" if result.skipped else ""
    print(f"{result.path}: {result.completed} of {result.records} records done, {len(result.errors)} failed"
          f"{skipped}; {result.solved_s:g} s of timeline solved in {result.wall_s:.1f} s wall time "
          f"({result.real_time_factor:.0f}x real time)")
    return 0 if not result.errors else 1
