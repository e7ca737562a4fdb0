"""vbi dataset: a study's labelled crossings to one Zarr store (docs/datasets.md)."""

from __future__ import annotations

import argparse
import sys

from vbi.commands.arguments import interrupted, run_store


def _print_failures(result) -> None:
    """The first five failed crossings' reasons and how many more failed."""
    for index, message in list(result.errors.items())[:5]:
        print(f"vbi: warning: crossing {index} failed: {message}", file=sys.stderr)
    if result.failed > 5:
        print(f"vbi: warning: {result.failed - 5} more crossings failed (the store's `error` names why)",
              file=sys.stderr)


def command_dataset(args: argparse.Namespace) -> int:
    """vbi dataset: a study's labelled crossings to one Zarr store, on this machine's cores or a Dask cluster.
    Ctrl-C keeps what completed (resume with --resume) and exits 130."""
    from vbi.study.run import run_study
    from vbi.study.schema import load_study

    result = run_store(args, lambda: load_study(args.study), run_study)
    _print_failures(result)
    if result.interrupted:
        return interrupted(result.path, result.completed, result.crossings, "crossings")
    print(f"{result.path}: {result.completed} of {result.crossings} crossings done, {result.failed} failed"
          f"{f', {result.skipped_blocks} block(s) already complete' if result.skipped_blocks else ''}; "
          f"{result.solved} solved in {result.wall_s:.1f} s wall time ({result.crossings_per_s:.1f} crossings/s)")
    if result.missing:
        print(f"vbi: error: {result.missing} crossings of the blocks run were not written to {result.path} (neither "
              "completed nor failed); run again with --resume", file=sys.stderr)
        return 1
    return 0 if result.failed == 0 else 1
