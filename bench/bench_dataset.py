"""Throughput and memory of `vbi dataset` (vbi/study/) on this machine, beside today's AF-only campaign.
Reports numbers; asserts nothing.

Scenario msg_config/paper_three_span.yaml (7-DOF vehicle, rough road), the dataset writing 9 points x 3
quantities + tyre loads, contact displacement and vehicle accelerations (docs/datasets.md) as float32 to Zarr.

1. Throughput (issue 14 target: >= 60 crossings/s on 2 cores, i.e. within 1.6x of the AF-only campaign):
   `run_study` of a 400-crossing study (5 states x 16 speeds 15-30 m/s x 5 road profiles, full factorial) on a
   local cluster of 2 workers that is already up (``client=`` from ``dask_client(workers=2)``: the cluster's
   start is excluded; the store's creation, i.e. the states' models and ground truth, is included), alternating
   in the same minutes with `run_campaign` over the same 16 speeds x 25 profiles = 400 rough-road crossings (its
   model build included) on the same running cluster (``client=``, the like-for-like pair) and on a cluster of
   its own (``workers=2``, its start included, as `vbi campaign` runs). Median of the paired runs and of their
   ratios. Also the end-to-end CLI
   `vbi dataset STUDY --out DIR --workers 2 --quiet` (cluster start and imports included), median of 2.
2. Per crossing inside one process: `dataset_block` of a chunk of `chunk_crossings` (8) crossings (a warm model),
   its time split into the solve (`solve_crossings`, timed by wrapping it) and the rest (sampling, padding, the
   Zarr writes).
3. Memory: the same factors sampled to 1,000 and 10,000 crossings (1,000 and 4,000 if the 10,000 would take more
   than 8 min at the measured throughput), each on a fresh 2-worker cluster: each worker's peak RSS (psutil,
   sampled every 0.2 s from the client, and ru_maxrss from ``client.run`` at the end) and the client's peak RSS.
   Target: flat in the number of crossings. Also the store's bytes per crossing (du of the store).
4. The paper estimate for 10^6 crossings is made from these numbers in bench/README.md.

Before each round it waits while ``pgrep -f pytest`` finds a process (polls every 20 s; 10 min of waiting in all
the rounds together, then it measures anyway and says so), and prints the load average at the start and the end.

Run: .venv/bin/python bench/bench_dataset.py [--quick] [--pairs N] [--wait-limit-s S] [--only PART] [--keep DIR]
  [--sizes N ...] [--chunk-crossings N]
  --quick: 80-crossing studies, one pair, memory at 100 vs 400 crossings (about a minute).
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "msg_config" / "paper_three_span.yaml"
SPEEDS = [float(v) for v in np.arange(15.0, 30.01, 1.0)]  # 16 speeds
STATES = {
    "healthy": "{}",
    "span1_loss": "{damage: [{x_m: [6.6, 19.8], y_m: [0.0, 10.7], stiffness_factor: 0.7}]}",
    "span2_loss": "{damage: [{x_m: [33.0, 46.2], y_m: [0.0, 10.7], stiffness_factor: 0.7}]}",
    "span3_loss": "{damage: [{x_m: [59.4, 72.6], y_m: [0.0, 10.7], stiffness_factor: 0.7}]}",
    "pier2_crack": "{damage: [{x_m: [50.0, 56.0], y_m: [0.0, 4.0], stiffness_factor: 0.5}]}",
}
WORKERS = 2
MAX_MEMORY_RUN_S = 8 * 60


WAIT_LIMIT_S = 600.0


def wait_for_tests(poll_s: float = 20.0) -> None:
    """Wait while a pytest process runs (other engineers' test suites): at most ``WAIT_LIMIT_S`` in all the
    rounds together (so that the whole bench ends within its limit + its own run time)."""
    global WAIT_LIMIT_S
    limit_s = WAIT_LIMIT_S
    if limit_s <= 0:
        return
    start = time.monotonic()
    while subprocess.run(["pgrep", "-f", "pytest"], capture_output=True).returncode == 0:
        if time.monotonic() - start > limit_s:
            WAIT_LIMIT_S = 0.0
            print("  (pytest still running, the wait budget is spent: measuring anyway, loaded)", flush=True)
            return
        time.sleep(poll_s)
    waited = time.monotonic() - start
    WAIT_LIMIT_S = max(0.0, limit_s - waited)
    if waited > 1:
        print(f"  (waited {waited:.0f} s for a pytest run to end)", flush=True)


def load() -> str:
    return "{:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


CHUNK_CROSSINGS = 8


def write_study(folder: Path, name: str, crossings: str | int, profiles: int) -> Path:
    states = "\n".join(f"    {state}: {value}" for state, value in STATES.items())
    path = folder / f"{name}.yaml"
    path.write_text(f"scenario: {SCENARIO}\nseed: 0\ncrossings: {crossings}\nfactors:\n  state:\n{states}\n"
                    f"  speed_m_s: [{', '.join(f'{v:g}' for v in SPEEDS)}]\n  road_profiles: {profiles}\n"
                    f"chunk_crossings: {CHUNK_CROSSINGS}\n")
    return path


def du_bytes(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


class RssSampler:
    """Peak RSS of the given processes, sampled every ``period_s`` in a thread."""

    def __init__(self, pids: dict[str, int], period_s: float = 0.2):
        import psutil

        self.processes = {name: psutil.Process(pid) for name, pid in pids.items()}
        self.peak = dict.fromkeys(pids, 0)
        self.period_s = period_s
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)

    def run(self) -> None:
        while not self.stop.is_set():
            for name, process in self.processes.items():
                try:
                    self.peak[name] = max(self.peak[name], process.memory_info().rss)
                except Exception:  # noqa: BLE001 (a worker restarted)
                    pass
            self.stop.wait(self.period_s)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join()


def _ru_maxrss_bytes() -> int:
    import resource as r

    return r.getrusage(r.RUSAGE_SELF).ru_maxrss * 1024


def throughput(folder: Path, crossings_study: Path, pairs: int, campaign_profiles: int) -> dict:
    from vbi.execution import dask_client
    from vbi.studies import run_campaign
    from vbi.study.run import run_study
    from vbi.study.schema import load_study
    from vbi.study.store import create_store
    from vbi_common.scenario import load_scenario

    study = load_study(crossings_study)
    scenario = load_scenario(SCENARIO)
    speeds = np.array(SPEEDS)
    print(f"\n1. throughput: study of {study.crossing_count} crossings on a running 2-worker cluster, and "
          f"run_campaign of {campaign_profiles * len(SPEEDS)} crossings on the same cluster and on its own, "
          "alternating", flush=True)
    wait_for_tests()
    print(f"  load average at start: {load()}  ({time.strftime('%H:%M:%S')})", flush=True)
    dataset_rates, campaign_rates, ratios, own_rates, steady_rates = [], [], [], [], []
    with dask_client(workers=WORKERS) as client:
        # warm the workers (imports, first model) on a throwaway store and campaign: the runs measured are steady
        run_study(study, folder / "warm.zarr", client=client, progress=False)
        shutil.rmtree(folder / "warm.zarr")
        run_campaign(scenario, speeds, 1, 0, "rough", client=client, progress=False)
        start = time.perf_counter()
        create_store(study, folder / "created.zarr")
        creation_s = time.perf_counter() - start
        shutil.rmtree(folder / "created.zarr")
        for pair in range(pairs):
            out = folder / f"throughput_{pair}.zarr"
            result = run_study(study, out, client=client, progress=False)
            dataset_rate = result.solved / result.wall_s
            steady_rates.append(result.solved / (result.wall_s - creation_s))
            if pair == 0:
                bytes_per_crossing = du_bytes(out) / study.crossing_count
            shutil.rmtree(out)
            start = time.perf_counter()
            campaign = run_campaign(scenario, speeds, campaign_profiles, 0, "rough", client=client, progress=False)
            campaign_rate = campaign.crossings / (time.perf_counter() - start)
            start = time.perf_counter()
            own = run_campaign(scenario, speeds, campaign_profiles, 0, "rough", workers=WORKERS, progress=False)
            own_rates.append(own.crossings / (time.perf_counter() - start))
            dataset_rates.append(dataset_rate)
            campaign_rates.append(campaign_rate)
            ratios.append(campaign_rate / dataset_rate)
            print(f"  pair {pair + 1}: dataset {dataset_rate:6.1f} crossings/s ({result.solved} in "
                  f"{result.wall_s:.2f} s, {result.failed} failed)  campaign on the cluster {campaign_rate:6.1f} "
                  f"crossings/s ({campaign.crossings})  campaign/dataset {ratios[-1]:.2f}x  campaign on its own "
                  f"cluster (started in it) {own_rates[-1]:6.1f} crossings/s  load {load()}", flush=True)
    print(f"  median: dataset {statistics.median(dataset_rates):.1f} crossings/s, campaign on the cluster "
          f"{statistics.median(campaign_rates):.1f} crossings/s, ratio (median of paired) "
          f"{statistics.median(ratios):.2f}x (range {min(ratios):.2f}-{max(ratios):.2f}); campaign on its own "
          f"cluster {statistics.median(own_rates):.1f} crossings/s; store {bytes_per_crossing / 1e3:.1f} kB per "
          "crossing", flush=True)
    print(f"  the store's creation (create_store alone, the states' models and ground truth, in this process): "
          f"{creation_s:.2f} s; the dataset without it: {statistics.median(steady_rates):.1f} crossings/s "
          "(median)", flush=True)
    cli = []
    for repeat in range(2):
        out = folder / f"cli_{repeat}.zarr"
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "vbi.cli", "dataset", str(crossings_study), "--out", str(out),
                        "--workers", str(WORKERS), "--quiet"], check=True, capture_output=True, cwd=ROOT)
        cli.append(study.crossing_count / (time.perf_counter() - start))
        shutil.rmtree(out)
    print(f"  end to end `vbi dataset --workers 2` (cluster start, imports included): "
          f"{', '.join(f'{c:.1f}' for c in cli)} crossings/s, median {statistics.median(cli):.1f}", flush=True)
    print(f"  load average at end: {load()}  ({time.strftime('%H:%M:%S')})", flush=True)
    return {"dataset": statistics.median(dataset_rates), "campaign": statistics.median(campaign_rates),
            "bytes_per_crossing": bytes_per_crossing}


def per_crossing(folder: Path, study_path: Path, blocks: int) -> None:
    import vbi.coupling
    from vbi.study.schema import load_study
    from vbi.study.store import create_store
    from vbi.study.task import dataset_block

    study = load_study(study_path)
    store = folder / "per_crossing.zarr"
    create_store(study, store)
    solve = vbi.coupling.solve_crossings
    spent = []

    def timed(*args, **kwargs):
        start = time.perf_counter()
        try:
            return solve(*args, **kwargs)
        finally:
            spent.append(time.perf_counter() - start)

    print(f"\n2. per crossing in one process: dataset_block, {blocks} blocks of {study.chunk_crossings} crossings",
          flush=True)
    wait_for_tests()
    print(f"  load average at start: {load()}", flush=True)
    vbi.coupling.solve_crossings = timed
    try:
        dataset_block(study, str(store), 0)  # warm: the states' models are built and cached here
        totals, solves = [], []
        # the blocks of the full factorial run through the states in order: take them spread over the study
        for block in np.linspace(1, study.block_count - 1, blocks).astype(int):
            spent.clear()
            start = time.perf_counter()
            dataset_block(study, str(store), int(block))
            total = time.perf_counter() - start
            count = len(study.block(int(block)))
            totals.append(total / count)
            solves.append(sum(spent) / count)
    finally:
        vbi.coupling.solve_crossings = solve
    shutil.rmtree(store)
    rest = [t - s for t, s in zip(totals, solves)]
    print(f"  per crossing, median of {blocks} blocks: {statistics.median(totals) * 1e3:.1f} ms = solve "
          f"{statistics.median(solves) * 1e3:.1f} ms + sampling/padding/writing {statistics.median(rest) * 1e3:.1f} ms"
          f"  (single process: {1 / statistics.median(totals):.1f} crossings/s)", flush=True)
    print(f"  load average at end: {load()}", flush=True)


def memory(folder: Path, sizes: list[int], profiles: int) -> None:
    from vbi.execution import dask_client
    from vbi.study.run import run_study
    from vbi.study.schema import load_study

    print(f"\n3. memory: sampled studies of {' and '.join(f'{s:,}' for s in sizes)} crossings, fresh 2-worker "
          "cluster each", flush=True)
    for size in sizes:
        study = load_study(write_study(folder, f"memory_{size}", size, profiles))
        out = folder / f"memory_{size}.zarr"
        wait_for_tests()
        print(f"  {size:,} crossings: load average at start {load()} ({time.strftime('%H:%M:%S')})", flush=True)
        with dask_client(workers=WORKERS) as client:
            pids = client.run(os.getpid)
            names = {f"worker {i + 1}": pid for i, pid in enumerate(pids.values())}
            with RssSampler({**names, "client": os.getpid()}) as sampler:
                result = run_study(study, out, client=client, progress=False)
            maxrss = client.run(_ru_maxrss_bytes)
        size_bytes = du_bytes(out)
        shutil.rmtree(out)
        peaks = ", ".join(f"{name} {peak / 2**20:.0f} MiB" for name, peak in sampler.peak.items())
        print(f"    {result.solved:,} solved ({result.failed} failed) in {result.wall_s:.1f} s "
              f"({result.crossings_per_s:.1f} crossings/s); peak RSS sampled: {peaks}; worker ru_maxrss "
              f"{', '.join(f'{v / 2**20:.0f}' for v in maxrss.values())} MiB; store {size_bytes / 1e6:.1f} MB "
              f"({size_bytes / size / 1e3:.1f} kB per crossing); load average at end {load()}", flush=True)


def main() -> None:
    global WAIT_LIMIT_S, CHUNK_CROSSINGS
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small studies (about a minute)")
    parser.add_argument("--pairs", type=int, default=3, help="paired dataset/campaign runs (default 3)")
    parser.add_argument("--keep", type=Path, help="folder for the stores (default: a temporary one, removed)")
    parser.add_argument("--only", choices=("throughput", "per-crossing", "memory"), action="append",
                        help="run only these parts (repeatable)")
    parser.add_argument("--wait-limit-s", type=float, default=600.0,
                        help="longest wait for pytest runs to end, all rounds together (0: no wait; default 600)")
    parser.add_argument("--sizes", type=int, nargs="+", help="memory part: these study sizes instead")
    parser.add_argument("--chunk-crossings", type=int, default=CHUNK_CROSSINGS,
                        help=f"the studies' chunk_crossings (crossings per task; default {CHUNK_CROSSINGS})")
    args = parser.parse_args()
    WAIT_LIMIT_S = args.wait_limit_s
    CHUNK_CROSSINGS = args.chunk_crossings
    parts = set(args.only or ("throughput", "per-crossing", "memory"))
    folder = Path(tempfile.mkdtemp(prefix="bench_dataset_", dir=args.keep))
    print(f"bench_dataset {time.strftime('%Y-%m-%d %H:%M:%S')}, {os.cpu_count()} cores, load average {load()}, "
          f"chunk_crossings {CHUNK_CROSSINGS}, stores in {folder}", flush=True)
    try:
        if args.quick:  # 1 state x 16 speeds x 5 profiles = 80; campaign 16 x 5
            global STATES
            STATES = {"healthy": STATES["healthy"]}
            study, profiles, pairs, sizes = write_study(folder, "throughput", "full_factorial", 5), 5, 1, [100, 400]
        else:  # 5 states x 16 speeds x 5 profiles = 400; campaign 16 x 25
            study, profiles, pairs, sizes = write_study(folder, "throughput", "full_factorial", 5), 25, args.pairs, None
        rate = None
        sizes = args.sizes or sizes
        if "throughput" in parts:
            rate = throughput(folder, study, pairs, profiles)["dataset"]
        if "per-crossing" in parts:
            per_crossing(folder, study, 5 if args.quick else 10)
        if "memory" in parts:
            if sizes is None:
                rate = rate or 40.0
                estimate = 10_000 / rate
                sizes = [1_000, 10_000] if estimate <= MAX_MEMORY_RUN_S else [1_000, 4_000]
                print(f"\n  10,000 crossings at {rate:.1f} crossings/s: about {estimate / 60:.1f} min "
                      f"({'within' if estimate <= MAX_MEMORY_RUN_S else 'over'} 8 min: {sizes[0]:,} vs "
                      f"{sizes[1]:,})", flush=True)
            memory(folder, sizes, 50)
    finally:
        if args.keep is None:
            shutil.rmtree(folder, ignore_errors=True)
    print(f"\ndone {time.strftime('%H:%M:%S')}, load average {load()}; client ru_maxrss "
          f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB (whole bench)", flush=True)


if __name__ == "__main__":
    main()
