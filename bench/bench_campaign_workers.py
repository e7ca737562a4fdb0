"""Where a campaign should leave its own process for a local Dask cluster: whole `vbi campaign` commands (rough
road, the paper scenario, speeds 10-45 m/s in 29 steps, plots included) with ``--workers 1`` (in this process)
and ``--workers 2`` (a local cluster: its start and the workers' imports included), alternating, for several
numbers of road profiles. Medians and the median of the paired ratios cluster / in-process. Asserts nothing.

Run: .venv/bin/python bench/bench_campaign_workers.py [REPEATS] [PROFILES ...]   (default 3 repeats; 2 4 10 20)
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
SPEEDS = 29


def campaign_seconds(profiles: int, workers: int, out: Path) -> float:
    command = [sys.executable, "-m", "vbi.cli", "campaign", str(SCENARIO), "--road", "rough", "--profiles",
               str(profiles), "--workers", str(workers), "--out", str(out), "--quiet"]
    start = time.perf_counter()
    subprocess.run(command, check=True, capture_output=True, cwd=ROOT, timeout=1800)
    return time.perf_counter() - start


def main() -> None:
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    sizes = [int(value) for value in sys.argv[2:]] or [2, 4, 10, 20]
    load = os.getloadavg()
    print(f"load average at start {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as folder:
        for profiles in sizes:
            alone, cluster = [], []
            for _ in range(repeats):
                alone.append(campaign_seconds(profiles, 1, Path(folder) / "alone"))
                cluster.append(campaign_seconds(profiles, 2, Path(folder) / "cluster"))
            ratios = sorted(c / a for a, c in zip(alone, cluster))
            print(f"{profiles * SPEEDS:5d} crossings: in process {statistics.median(alone):6.2f} s, local cluster of 2 "
                  f"{statistics.median(cluster):6.2f} s (medians of {repeats}); cluster / in-process "
                  f"{statistics.median(ratios):.2f}x (paired, {ratios[0]:.2f}-{ratios[-1]:.2f})", flush=True)
    load = os.getloadavg()
    print(f"load average at end {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")


if __name__ == "__main__":
    main()
