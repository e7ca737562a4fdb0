"""The studies of §3.2: amplification factor against speed (Figures 8–10, 15, 17), and the Monte Carlo
campaign over road profiles (Figure 16), run on the execution layer of :mod:`vbi.execution` (a local Dask
cluster on this machine's cores, or a Dask cluster given by its scheduler).

A campaign is a study over (road profile, speed) with an AF reducer (:mod:`vbi.study.campaign`). It streams: each
crossing's road is generated in the task that solves it, a few tasks per worker are in flight, and each finished
crossing goes straight to af.csv and to running statistics (in design order, so the output does not depend on
the workers), so memory stays flat in the number of crossings and the first crossing starts after a set-up
independent of their number."""

from __future__ import annotations

import contextlib
import csv
import json
import multiprocessing
import multiprocessing.pool
import os
import signal
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vbi.coupling import build_crossing_model
from vbi.execution import check_workers, sigint_deferred
from vbi.study.campaign import AfReducer, CampaignDesign, RunningAfStatistics, crossing_outcomes
from vbi.study.motion_factors import road_seeds
from vbi_common.choices import BRIDGE_MODEL
from vbi_common.errors import InputError
from vbi_common.files import atomic_output
from vbi_common.node_parameters import NODE_PARAMETERS
from vbi_common.scenario import Scenario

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
    """The speeds of ``--speeds-m-s``.

    Parameters
    ----------
    text : str
        'start:stop:step' in m/s, stop included (10:45:1.25 gives the paper's 29 speeds), or 'a,b,c'.

    Returns
    -------
    numpy.ndarray
        At most :data:`MAX_SPEEDS` speeds, each within the vehicle node's speed range.

    Raises
    ------
    InputError
        A malformed, empty, too long or out-of-range list, naming ``--speeds-m-s``.
    """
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
    """The speed parameter sigma = V / (2 l f_1) of eq 20.

    Parameters
    ----------
    speeds_m_s : numpy.ndarray
        V.
    span_length_m : float
        l, the first span's length.
    first_frequency_hz : float
        f_1, the bridge's first natural frequency.

    Returns
    -------
    numpy.ndarray
    """
    return np.asarray(speeds_m_s) / (2.0 * span_length_m * first_frequency_hz)


@dataclass
class CampaignResult:
    """Statistics of the AF of a campaign's crossings and what produced them (the AF of every crossing is in
    af.csv, not in memory), and per speed the crossings in which a tyre left the road.

    Attributes
    ----------
    speeds_m_s : numpy.ndarray
    seeds : range
        The road profiles' seeds.
    point_ids : list of int
    running_statistics : RunningAfStatistics
        AF over profiles per (speed, point).
    contact_losses : numpy.ndarray
        Per speed, the crossings in which a tyre left the road.
    road_surface : str
    damping_scale, first_frequency_hz, span_length_m : float
    iterations, crossings : int
        Of the crossings solved.
    af_csv : pathlib.Path or None
    """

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
    """The road seeds of a campaign (one on a smooth road), as a study's (:func:`~vbi.study.motion_factors.road_seeds`).

    Parameters
    ----------
    profiles : int
        Road profiles (``--profiles``).
    seed : int
        The first profile's seed (``--seed``).
    road_surface : str
        ``smooth`` (one profile) or ``rough``.
    speed_count : int
        The number of speeds.

    Returns
    -------
    range

    Raises
    ------
    InputError
        Fewer than one profile, a last seed above the largest, or more than :data:`MAX_CROSSINGS` crossings.
    """
    if profiles < 1:
        raise InputError(f"--profiles must be at least 1, got {profiles}")
    try:
        seeds = road_seeds(seed, profiles if road_surface == "rough" else 1, "profiles")
    except ValueError as error:
        raise InputError(f"--seed: {error}") from None
    crossings = len(seeds) * speed_count
    if crossings > MAX_CROSSINGS:
        raise InputError(f"--profiles: {len(seeds):,} profile(s) x {speed_count:,} speeds is {crossings:,} crossings, "
                         f"at most {MAX_CROSSINGS:,} allowed")
    return seeds


def _checked_options(workers: int | None, scheduler: str | None) -> str | None:
    """``workers`` checked (:func:`vbi.execution.check_workers`) and ``scheduler`` as an address."""
    from vbi.execution import check_scheduler_address

    if workers is not None:
        check_workers(workers)
    return None if scheduler is None else check_scheduler_address(scheduler)


def _campaign_client(stack: contextlib.ExitStack, total: int, workers: int | None, scheduler: str | None, client,
                     scheduler_timeout_s: float | None):
    """The client a campaign runs on (None: in this process), reached before any work: ``client``, the cluster at
    ``scheduler``, or a local one of ``workers`` (default: the cores, or none below :data:`MIN_POOL_CROSSINGS`)."""
    if client is not None:
        return client
    if scheduler is None:
        workers = workers or (1 if total < MIN_POOL_CROSSINGS else min(os.cpu_count() or 1, total))
    if scheduler is None and workers == 1:
        return None
    from vbi.execution import SCHEDULER_TIMEOUT_S, dask_client

    return stack.enter_context(dask_client(scheduler, workers, scheduler_timeout_s or SCHEDULER_TIMEOUT_S))


def _af_rows(stack: contextlib.ExitStack, af_csv: Path | None):
    """af.csv opened (replaced atomically when ``stack`` closes) with its header written: (writer, file)."""
    if af_csv is None:
        return None, None
    af_csv.parent.mkdir(parents=True, exist_ok=True)
    handle = stack.enter_context(open(stack.enter_context(atomic_output(af_csv)), "w", newline=""))
    rows = csv.writer(handle)
    rows.writerow(["profile", "speed_m_s", "point", "amplification_factor"])
    return rows, handle


def run_campaign(scenario: Scenario, speeds_m_s: np.ndarray, profiles: int, seed: int, road_surface: str,
                 damping_scale: float = 1.0, workers: int | None = None, progress: bool = True,
                 af_csv: Path | None = None, scheduler: str | None = None, client=None,
                 scheduler_timeout_s: float | None = None) -> CampaignResult:
    """Every (profile, speed) crossing of the campaign's design (:class:`CampaignDesign`), reduced to AF
    statistics (:class:`AfReducer`), on the execution layer (:mod:`vbi.execution`).

    On the Dask cluster at ``scheduler`` (``workers`` then ignored) or of ``client``, else on a local cluster of
    ``workers`` processes (default: the cores), or in this process for ``workers=1`` or, by default, fewer than
    :data:`MIN_POOL_CROSSINGS` crossings. Each finished crossing's AF is written to ``af_csv`` at once, in design
    order (replaced atomically at the end). Ctrl-C cancels the pending crossings and returns those finished so
    far (``complete`` False), their rows in ``af_csv``.

    Parameters
    ----------
    scenario : Scenario
        One vehicle's scenario.
    speeds_m_s : numpy.ndarray
    profiles, seed : int
        Road profiles and the first one's seed (:func:`campaign_seeds`); ``road_surface`` smooth or rough.
    damping_scale : float
        The vehicle's damping scale.
    workers, progress, af_csv, scheduler, client, scheduler_timeout_s
        Local worker processes, a progress bar on stderr, the AF of every crossing's points, a Dask scheduler's
        address (answering within ``scheduler_timeout_s``) or a connected client.

    Returns
    -------
    CampaignResult

    Raises
    ------
    InputError
        Bad ``--profiles``, ``--seed``, ``--workers`` or ``--scheduler``.
    """
    from tqdm import tqdm

    speeds = np.asarray(speeds_m_s, dtype=float)
    design = CampaignDesign(campaign_seeds(profiles, seed, road_surface, speeds.size), speeds, road_surface)
    scheduler = _checked_options(workers, scheduler)
    with contextlib.ExitStack() as stack:
        client = _campaign_client(stack, len(design), workers, scheduler, client, scheduler_timeout_s)
        model = build_crossing_model(scenario, BRIDGE_MODEL.default, damping_scale)
        reducer = AfReducer(design, [point.id for point in model.points], *_af_rows(stack, af_csv))
        bar = stack.enter_context(tqdm(total=len(design), unit="crossing", desc="campaign", disable=not progress))
        where = "" if af_csv is None else str(af_csv.resolve())
        outcomes = stack.enter_context(contextlib.closing(crossing_outcomes(model, design, client, where=where)))
        with contextlib.suppress(KeyboardInterrupt):  # Ctrl-C: keep the crossings finished so far
            for (key, _), outcome in zip(design.crossings(), outcomes):
                with sigint_deferred():
                    reducer.add(key, outcome)
                    bar.update()
    return CampaignResult(
        speeds_m_s=speeds, seeds=design.seeds, point_ids=reducer.point_ids, running_statistics=reducer.statistics,
        contact_losses=reducer.contact_losses, road_surface=road_surface, damping_scale=damping_scale,
        first_frequency_hz=float(model.modal_model.modal_frequencies_hz[0]),
        span_length_m=float(scenario.bridge.span_lengths_m[0]), iterations=reducer.iterations,
        crossings=reducer.crossings, af_csv=af_csv)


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
    """Processes that import matplotlib at once and draw a campaign's figures side by side; terminated on exit.

    Parameters
    ----------
    count : int
        The processes.

    Yields
    ------
    multiprocessing.pool.Pool
    """
    with sigint_deferred():  # the pool's processes never see Ctrl-C
        pool = multiprocessing.get_context("fork").Pool(count, initializer=_plot_worker_start)
    with pool:
        yield pool


def write_campaign(result: CampaignResult, out_dir: Path, scenario_name: str,
                   plotters: multiprocessing.pool.Pool | None = None) -> list[Path]:
    """summary.json (of the finished crossings) and, for a complete campaign, the plots, each written atomically.

    Parameters
    ----------
    result : CampaignResult
    out_dir : pathlib.Path
        The folder (made if missing).
    scenario_name : str
        The figures' title and summary.json's ``scenario``.
    plotters : multiprocessing.pool.Pool, optional
        :func:`plot_workers` that draw the figures side by side (else drawn here).

    Returns
    -------
    list of pathlib.Path
        The af.csv :func:`run_campaign` wrote, then the files written here.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    written = [] if result.af_csv is None else [result.af_csv]
    path = out_dir / "summary.json"
    with atomic_output(path) as temporary:
        temporary.write_text(json.dumps(_summary(result, scenario_name), indent=1))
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


def _summary(result: CampaignResult, scenario_name: str) -> dict:
    """summary.json's document: the campaign and, per speed with a crossing, the AF statistics per point."""
    stats = result.statistics()
    counts = result.running_statistics.counts
    return {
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
