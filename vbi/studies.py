"""The studies of §3.2: amplification factor against speed (Figures 8–10, 15, 17), and the Monte Carlo
campaign over road profiles (Figure 16), run on the execution layer of :mod:`vbi.execution` (a local Dask
cluster on this machine's cores, or a Dask cluster given by its scheduler).

A campaign streams: each crossing's road is generated in the task that solves it, a few tasks per worker are in
flight, and each finished crossing goes straight to af.csv and to running statistics (in task order, so the
output does not depend on the workers), so memory stays flat in the number of crossings and the first crossing
starts after a set-up independent of their number."""

from __future__ import annotations

import contextlib
import csv
import hashlib
import json
import multiprocessing
import multiprocessing.pool
import os
import pickle
import signal
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vbi.coupling import CrossingModel, build_crossing_model, solve_crossings
from vbi.execution import check_workers, sigint_deferred
from vbi_common.choices import BRIDGE_MODEL
from vbi_common.errors import InputError
from vbi_common.files import atomic_output
from vbi_common.node_parameters import NODE_PARAMETERS
from vbi_common.scenario import Scenario
from vbi_common.scenario_limits import MAX_SEED
from vbi_common.threads import single_threaded_blas

#: Most speeds of a campaign: summary.json and the plots hold every speed (a step of 0.0035 m/s over the
#: paper's 10-45 m/s is just beyond it).
MAX_SPEEDS = 10_000
#: Most crossings of a campaign: hours of work on a few cores (bench/README.md) and an af.csv of 9 million rows.
MAX_CROSSINGS = 1_000_000
#: Fewest crossings solved on a local Dask cluster by default: below it the cluster's start (scheduler, workers and
#: their imports) costs more than its workers save on a 2-core machine (bench/README.md,
#: bench/bench_campaign_workers.py); fewer run in this process (``--workers N`` asks for the cluster anyway).
MIN_POOL_CROSSINGS = 300


def parse_speed_range(text: str) -> np.ndarray:
    """'start:stop:step' in m/s, stop included (10:45:1.25 gives the paper's 29 speeds), or 'a,b,c'; at most
    :data:`MAX_SPEEDS` speeds."""
    try:
        if ":" in text:
            start, stop, step = (float(part) for part in text.split(":"))
        else:
            speeds = np.array([float(part) for part in text.split(",") if part.strip()])
    except ValueError:
        raise InputError(f"--speeds-m-s: expected start:stop:step or a comma list of speeds, got {text!r}") from None
    if ":" in text:
        if not (step > 0 and np.isfinite(step)):
            raise InputError(f"--speeds-m-s: step must be positive, got {step:g}")
        with np.errstate(over="ignore", invalid="ignore"):
            steps = (stop - start) / step if np.isfinite(stop - start) else np.nan
        count = np.floor(steps + 1e-9) + 1 if steps >= 0 else 0
        if count > MAX_SPEEDS:
            held = f"{count:,.0f}" if count < 1e12 else "over 10^12"
            raise InputError(f"--speeds-m-s: {text!r} holds {held} speeds, at most {MAX_SPEEDS:,} allowed")
        speeds = start + step * np.arange(int(count))
    if speeds.size > MAX_SPEEDS:
        raise InputError(f"--speeds-m-s: {speeds.size:,} speeds given, at most {MAX_SPEEDS:,} allowed")
    if speeds.size == 0:
        raise InputError(f"--speeds-m-s: the range {text!r} holds no speed")
    allowed = NODE_PARAMETERS["vehicle_node"]["speed_m_s"]
    if not np.all((speeds >= allowed.low) & (speeds <= allowed.high)):
        raise InputError(f"--speeds-m-s: speeds must be {allowed.low:g} to {allowed.high:g} m/s, got {text!r}")
    return speeds


def speed_parameter(speeds_m_s: np.ndarray, span_length_m: float, first_frequency_hz: float) -> np.ndarray:
    """sigma = V / (2 l f_1) of eq 20."""
    return np.asarray(speeds_m_s) / (2.0 * span_length_m * first_frequency_hz)


#: The one-BLAS-thread limit of this process while it solves crossings (a worker's, for its life).
_BLAS_LIMIT = None


def _solve_crossing(model: CrossingModel, seed: int, speed: float, surface: str) -> tuple[np.ndarray, int, bool]:
    """The task: AF per point, iterations and whether a tyre lost contact, of one (road seed, speed) crossing, on
    one BLAS thread; its road and histories are dropped here. Single crossings keep the arrays cache-sized,
    about twice as fast per step as one batch of all profiles."""
    global _BLAS_LIMIT
    if _BLAS_LIMIT is None:  # a worker (this process sets it around its own crossings)
        _BLAS_LIMIT = single_threaded_blas()
    result = solve_crossings(model, [speed], seeds=[seed], road_surface=surface)[0]
    return result.amplification_factors, result.iterations, result.contact_loss is not None


class _CampaignTasks:
    """The (seed, speed, surface) of every crossing, profile by profile, made on demand (a sequence of
    ``len(seeds) * len(speeds)`` without holding them)."""

    def __init__(self, seeds: range, speeds: np.ndarray, surface: str):
        self.seeds, self.speeds, self.surface = seeds, speeds, surface

    def __len__(self) -> int:
        return len(self.seeds) * self.speeds.size

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [self[number] for number in range(*index.indices(len(self)))]
        if not 0 <= index < len(self):
            raise IndexError(index)
        profile, speed_index = divmod(index, self.speeds.size)
        return self.seeds[profile], float(self.speeds[speed_index]), self.surface


def _crossing_outcomes(model: CrossingModel, tasks: _CampaignTasks, client=None, progress: bool = False,
                       where: str = "") -> Iterator[tuple[np.ndarray, int, bool]]:
    """:func:`_solve_crossing` of each task (seed, speed, surface), in task order: in this process without a
    ``client``, else on its Dask cluster by :func:`vbi.execution.run_tasks` (the model sent to the workers once;
    at most a few tasks per worker in flight; results that finish ahead of an earlier task wait for it, a few at
    a time). The task keys name the model, the crossings and ``where`` (the output). Closing the iteration cancels
    what is pending."""
    global _BLAS_LIMIT
    if client is None:
        with single_threaded_blas() as limit:
            _BLAS_LIMIT = limit
            try:
                for task in tasks:
                    yield _solve_crossing(model, *task)
            finally:
                _BLAS_LIMIT = None
        return
    from vbi.execution import run_tasks

    shared = client.scatter(model, broadcast=True, hash=False)
    # campaigns of other inputs or into other folders on one cluster never share a task
    digest = hashlib.sha256(pickle.dumps((model, tasks, where))).hexdigest()[:12]
    arguments = ((shared, *task) for task in tasks)
    keys = (f"vbi-campaign-{digest}-crossing-{number}" for number in range(len(tasks)))
    waiting: dict[int, tuple] = {}
    following = 0
    try:
        for number, outcome in run_tasks(_solve_crossing, arguments, keys, progress=progress, total=len(tasks),
                                         description="campaign", unit="crossing", client=client):
            waiting[number] = outcome
            while following in waiting:
                yield waiting.pop(following)
                following += 1
    finally:
        shared.release()


class RunningAfStatistics:
    """min, mean, max and std of AF over profiles per (speed, point), one crossing at a time (Welford)."""

    def __init__(self, speed_count: int, point_count: int):
        self.counts = np.zeros(speed_count, dtype=int)
        self.mean = np.zeros((speed_count, point_count))
        self.squared_deviations = np.zeros((speed_count, point_count))
        self.min = np.full((speed_count, point_count), np.inf)
        self.max = np.full((speed_count, point_count), -np.inf)

    def add(self, speed_index: int, amplification_factors: np.ndarray) -> None:
        """One crossing's AF per point at one speed."""
        self.counts[speed_index] += 1
        delta = amplification_factors - self.mean[speed_index]
        self.mean[speed_index] += delta / self.counts[speed_index]
        self.squared_deviations[speed_index] += delta * (amplification_factors - self.mean[speed_index])
        np.minimum(self.min[speed_index], amplification_factors, out=self.min[speed_index])
        np.maximum(self.max[speed_index], amplification_factors, out=self.max[speed_index])

    def as_dict(self) -> dict[str, np.ndarray]:
        """(speeds, points) each; NaN at speeds without a crossing."""
        solved = (self.counts > 0)[:, None]
        with np.errstate(invalid="ignore", divide="ignore"):
            std = np.sqrt(self.squared_deviations / self.counts[:, None])
        return {name: np.where(solved, values, np.nan)
                for name, values in (("min", self.min), ("mean", self.mean), ("max", self.max), ("std", std))}


@dataclass
class CampaignResult:
    """Statistics of the AF of a campaign's crossings and what produced them (the AF of every crossing is in
    af.csv, not in memory), and per speed the crossings in which a tyre left the road."""

    speeds_m_s: np.ndarray
    seeds: range
    point_ids: list[int]
    running_statistics: RunningAfStatistics
    contact_losses: np.ndarray
    road_surface: str
    damping_scale: float
    first_frequency_hz: float
    span_length_m: float
    iterations: int
    crossings: int
    af_csv: Path | None

    @property
    def contact_loss_crossings(self) -> int:
        """Crossings in which a tyre load turned upward (the tyre left the road; see CrossingResult.contact_loss)."""
        return int(self.contact_losses.sum())

    @property
    def complete(self) -> bool:
        """Whether every crossing was solved (False after Ctrl-C)."""
        return self.crossings == len(self.seeds) * self.speeds_m_s.size

    def statistics(self) -> dict[str, np.ndarray]:
        """min, mean, max, std over profiles: (speeds, points) each (Figure 16)."""
        return self.running_statistics.as_dict()


def campaign_seeds(profiles: int, seed: int, road_surface: str, speed_count: int) -> range:
    """The road seeds of a campaign (one on a smooth road), refused beyond :data:`MAX_CROSSINGS` crossings."""
    if profiles < 1:
        raise InputError(f"--profiles must be at least 1, got {profiles}")
    seeds = range(seed, seed + profiles) if road_surface == "rough" else range(seed, seed + 1)
    if seeds[-1] > MAX_SEED:
        raise InputError(f"--seed: the last profile's seed {seeds[-1]:,} (seed + profiles - 1) is above {MAX_SEED:,}")
    crossings = len(seeds) * speed_count
    if crossings > MAX_CROSSINGS:
        raise InputError(f"--profiles: {len(seeds):,} profile(s) x {speed_count:,} speeds is {crossings:,} crossings, "
                         f"at most {MAX_CROSSINGS:,} allowed")
    return seeds


def run_campaign(
    scenario: Scenario,
    speeds_m_s: np.ndarray,
    profiles: int,
    seed: int,
    road_surface: str,
    damping_scale: float = 1.0,
    workers: int | None = None,
    progress: bool = True,
    af_csv: Path | None = None,
    scheduler: str | None = None,
    client=None,
    scheduler_timeout_s: float | None = None,
) -> CampaignResult:
    """Every (profile, speed) crossing, profile by profile, on the execution layer (:mod:`vbi.execution`): on the
    Dask cluster at ``scheduler`` (which must answer within ``scheduler_timeout_s``; ``workers`` is then
    ignored) or of ``client`` (a connected Client), else on a local cluster of ``workers`` processes (default:
    the cores), or in this process for ``workers=1`` or, by default, fewer than :data:`MIN_POOL_CROSSINGS`
    crossings. Each finished crossing's AF is written to ``af_csv`` at once, in task order (replaced atomically
    at the end). Ctrl-C cancels the pending crossings and returns those finished so far (``complete`` False),
    their rows in ``af_csv``."""
    from tqdm import tqdm

    speeds = np.asarray(speeds_m_s, dtype=float)
    seeds = campaign_seeds(profiles, seed, road_surface, speeds.size)
    total = len(seeds) * speeds.size
    if workers is not None:
        check_workers(workers)
    if scheduler is not None:
        from vbi.execution import check_scheduler_address

        scheduler = check_scheduler_address(scheduler)
    if client is None and scheduler is None:
        workers = workers or (1 if total < MIN_POOL_CROSSINGS else min(os.cpu_count() or 1, total))
    iterations = crossings = 0
    with contextlib.ExitStack() as stack:
        if client is None and (scheduler is not None or workers > 1):  # reach the cluster before any work
            from vbi.execution import SCHEDULER_TIMEOUT_S, dask_client

            client = stack.enter_context(dask_client(scheduler, workers, scheduler_timeout_s or SCHEDULER_TIMEOUT_S))
        model = build_crossing_model(scenario, BRIDGE_MODEL.default, damping_scale)
        point_ids = [point.id for point in model.points]
        statistics = RunningAfStatistics(speeds.size, len(point_ids))
        contact_losses = np.zeros(speeds.size, dtype=int)
        if af_csv is not None:
            af_csv.parent.mkdir(parents=True, exist_ok=True)
        rows = None
        if af_csv is not None:
            handle = stack.enter_context(open(stack.enter_context(atomic_output(af_csv)), "w", newline=""))
            rows = csv.writer(handle)
            rows.writerow(["profile", "speed_m_s", "point", "amplification_factor"])
        bar = stack.enter_context(tqdm(total=total, unit="crossing", desc="campaign", disable=not progress))
        tasks = _CampaignTasks(seeds, speeds, road_surface)
        where = "" if af_csv is None else str(af_csv.resolve())
        outcomes = stack.enter_context(contextlib.closing(_crossing_outcomes(model, tasks, client, where=where)))
        with contextlib.suppress(KeyboardInterrupt):  # Ctrl-C: keep the crossings finished so far
            for (profile, speed_index), (values, count, lost) in zip(np.ndindex(len(seeds), speeds.size), outcomes):
                with sigint_deferred():
                    statistics.add(speed_index, values)
                    contact_losses[speed_index] += lost
                    if rows is not None:
                        speed = f"{speeds[speed_index]:.6g}"
                        rows.writerows([seeds[profile], speed, point, f"{value:.9g}"]
                                       for point, value in zip(point_ids, values))
                        handle.flush()
                    iterations += count
                    crossings += 1
                    bar.update()
    return CampaignResult(
        speeds_m_s=speeds,
        seeds=seeds,
        point_ids=point_ids,
        running_statistics=statistics,
        contact_losses=contact_losses,
        road_surface=road_surface,
        damping_scale=damping_scale,
        first_frequency_hz=float(model.modal_model.modal_frequencies_hz[0]),
        span_length_m=float(scenario.bridge.span_lengths_m[0]),
        iterations=iterations,
        crossings=crossings,
        af_csv=af_csv,
    )


def _plot_worker_start() -> None:
    """A plot worker: Ctrl-C left to the parent; matplotlib imported while the campaign runs."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import vbi.plots  # noqa: F401


def _draw(name: str, result: CampaignResult, path: Path, title: str) -> None:
    """vbi.plots.<name>(result, path, title), by name so that the parent never imports matplotlib."""
    import vbi.plots

    getattr(vbi.plots, name)(result, path, title=title)


@contextlib.contextmanager
def plot_workers(count: int = 2) -> Iterator[multiprocessing.pool.Pool]:
    """Processes that import matplotlib at once and draw a campaign's figures side by side; terminated on exit."""
    with sigint_deferred():  # the pool's processes never see Ctrl-C
        pool = multiprocessing.get_context("fork").Pool(count, initializer=_plot_worker_start)
    with pool:
        yield pool


def write_campaign(result: CampaignResult, out_dir: Path, scenario_name: str,
                   plotters: multiprocessing.pool.Pool | None = None) -> list[Path]:
    """summary.json (of the finished crossings) and, for a complete campaign, the plots into out_dir (drawn by
    ``plotters`` if given, else here), each file written atomically; returns them after the af.csv that
    :func:`run_campaign` wrote."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = [] if result.af_csv is None else [result.af_csv]
    stats = result.statistics()
    counts = result.running_statistics.counts
    summary = {
        "scenario": scenario_name,
        "road": result.road_surface,
        "profiles": len(result.seeds) if result.road_surface == "rough" else 0,
        "seeds": list(result.seeds),
        "vehicle_damping_scale": result.damping_scale,
        "first_frequency_hz": result.first_frequency_hz,
        "iterations": result.iterations,
        "crossings": result.crossings,
        "contact_loss_crossings": result.contact_loss_crossings,
        "complete": result.complete,
        "speeds": [
            {
                "speed_m_s": float(speed),
                "speed_parameter": float(speed_parameter(speed, result.span_length_m, result.first_frequency_hz)),
                "crossings": int(counts[s_index]),
                "contact_loss_crossings": int(result.contact_losses[s_index]),
                "points": [
                    {
                        "point": point,
                        **{name: float(values[s_index, q_index]) for name, values in stats.items()},
                    }
                    for q_index, point in enumerate(result.point_ids)
                ],
            }
            for s_index, speed in enumerate(result.speeds_m_s)
            if counts[s_index]
        ],
    }
    path = out_dir / "summary.json"
    with atomic_output(path) as temporary:
        temporary.write_text(json.dumps(summary, indent=1))
    written.append(path)
    if not result.complete:
        return written
    figures = {"plot_af_vs_speed": out_dir / "af_vs_speed.png", "plot_af_statistics": out_dir / "af_statistics.png"}
    if plotters is None:
        for name, path in figures.items():
            _draw(name, result, path, scenario_name)
    else:
        drawing = [plotters.apply_async(_draw, (name, result, path, scenario_name)) for name, path in figures.items()]
        for figure in drawing:
            figure.get()
    return written + list(figures.values())
