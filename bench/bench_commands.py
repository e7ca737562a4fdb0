"""Wall time of whole ``vbi`` commands, time to first result included: ``vbi simulate`` (one crossing),
``vbi campaign --road smooth`` (29 speeds, plots included) and ``vbi modes``, each beside a baseline measured in the
same run (``python -c "import numpy"``, the interpreter and numpy alone). The commands alternate, repeat after
repeat, so a slow minute of the shared machine hits all of them; medians and ratios to the baseline.

Run: .venv/bin/python bench/bench_commands.py [REPEATS] [BEFORE_CHECKOUT]  (reports numbers; asserts nothing).
With BEFORE_CHECKOUT (e.g. ``git worktree add /tmp/before COMMIT``) its commands alternate with this checkout's.
"""

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "msg_config" / "paper_three_span.yaml"


def commands(source: Path, label: str, out_dir: Path) -> dict[str, tuple[list[str], Path]]:
    """name: (argv, checkout); ``python -m vbi.cli`` is what the ``vbi`` script runs."""
    vbi = [sys.executable, "-m", "vbi.cli"]
    return {
        f"{label}vbi simulate (20 m/s)": (vbi + ["simulate", str(SCENARIO), "--speed-m-s", "20"], source),
        f"{label}vbi campaign --road smooth (29 speeds)": (vbi + ["campaign", str(SCENARIO), "--road", "smooth",
                                                                  "--out", str(out_dir), "--quiet"], source),
        f"{label}vbi modes": (vbi + ["modes", str(SCENARIO)], source),
    }


def wall_s(argv: list[str], source: Path) -> float:
    start = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, cwd=source,
                   env={**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "PYTHONPATH": str(source)})
    return time.perf_counter() - start


def main() -> None:
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 7
    before = Path(sys.argv[2]).resolve() if len(sys.argv) > 2 else None
    with tempfile.TemporaryDirectory() as temporary:
        runs = {"baseline: python -c 'import numpy'": ([sys.executable, "-c", "import numpy"], ROOT)}
        if before is not None:
            runs.update(commands(before, "before: ", Path(temporary) / "before"))
        runs.update(commands(ROOT, "", Path(temporary) / "campaign"))
        for argv, source in runs.values():  # warm the file cache
            wall_s(argv, source)
        samples = {name: [] for name in runs}
        for _ in range(repeats):
            for name, (argv, source) in runs.items():
                samples[name].append(wall_s(argv, source))
    baseline = statistics.median(next(iter(samples.values())))
    print(f"wall time of whole commands, median of {repeats} alternating repeats")
    print(f"{'command':<48} {'median_s':>9} {'min_s':>7} {'x baseline':>10}")
    for name, values in samples.items():
        median = statistics.median(values)
        print(f"{name:<48} {median:>9.2f} {min(values):>7.2f} {median / baseline:>10.1f}")


if __name__ == "__main__":
    main()
