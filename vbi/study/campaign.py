"""A campaign as a study: the full factorial of (road profile, speed) on one crossing model, each crossing solved
alone (in this process or as a task on the execution layer) and reduced to its AF per point by
:class:`AfReducer`, which streams it into running statistics and af.csv instead of a store."""

from __future__ import annotations

import hashlib
import pickle
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from vbi.coupling import CrossingModel, solve_crossings
from vbi.study.factor import CrossingRun
from vbi.study.motion_factors import RoadProfilesFactor, SpeedFactor
from vbi_common.threads import single_threaded_blas

#: The one-BLAS-thread limit of this process while it solves crossings (a worker's, for its life).
_BLAS_LIMIT = None
#: The factors of a campaign, the road profile slowest (the order of af.csv's rows).
CAMPAIGN_FACTORS = (RoadProfilesFactor(), SpeedFactor())


def solve_af_crossing(model: CrossingModel, run: CrossingRun, surface: str) -> tuple[np.ndarray, int, bool]:
    """The task: one crossing (its road seed and speed) on one BLAS thread, reduced to its AF; its road and
    histories are dropped here. Single crossings keep the arrays cache-sized, about twice as fast per step as one
    batch of all profiles.

    Parameters
    ----------
    model : CrossingModel
    run : CrossingRun
        Its speed and road seed.
    surface : str
        ``smooth`` or ``rough``.

    Returns
    -------
    tuple
        AF per point, the iterations, and whether a tyre lost contact.
    """
    global _BLAS_LIMIT
    if _BLAS_LIMIT is None:  # a worker (this process sets it around its own crossings)
        _BLAS_LIMIT = single_threaded_blas()
    result = solve_crossings(model, [run.speed_m_s], seeds=[run.road_seed], road_surface=surface)[0]
    return result.amplification_factors, result.iterations, result.contact_loss is not None


@dataclass(frozen=True)
class CampaignDesign:
    """A campaign as a study: the full factorial of :data:`CAMPAIGN_FACTORS` (road profiles, of ``seeds``, then
    speeds), every crossing on one crossing model and one road class.

    Attributes
    ----------
    seeds : range
        The road profiles' seeds (:func:`campaign_seeds`).
    speeds_m_s : numpy.ndarray
        The speeds.
    road_surface : str
        ``smooth`` or ``rough``.
    """

    seeds: range
    speeds_m_s: np.ndarray
    road_surface: str

    def __len__(self) -> int:
        return len(self.seeds) * self.speeds_m_s.size

    def crossings(self) -> Iterator[tuple[tuple[int, int], CrossingRun]]:
        """Each crossing's level indices (profile, speed) and what it runs with (each factor's level applied), in
        design order, made on demand."""
        levels = {"road_profiles": self.seeds, "speed_m_s": self.speeds_m_s}
        for key in np.ndindex(len(self.seeds), self.speeds_m_s.size):
            run = CrossingRun()
            for factor, index in zip(CAMPAIGN_FACTORS, key):
                run = factor.apply(run, levels[factor.name][index], {})
            yield key, run


def crossing_outcomes(model: CrossingModel, design: CampaignDesign, client=None, progress: bool = False,
                       where: str = "") -> Iterator[tuple[np.ndarray, int, bool]]:
    """:func:`solve_af_crossing` of each crossing of ``design``, in design order.

    In this process without a ``client``, else on its Dask cluster by :func:`vbi.execution.run_tasks` (the model
    sent to the workers once; at most a few tasks per worker in flight; results that finish ahead of an earlier
    task wait for it, a few at a time). Closing the iteration cancels what is pending.

    Parameters
    ----------
    model : CrossingModel
    design : CampaignDesign
    client : distributed.Client, optional
    progress : bool
        The execution layer's progress bar.
    where : str
        The output, named by the task keys with the model and the design.

    Yields
    ------
    tuple
        Each crossing's outcome (:func:`solve_af_crossing`).
    """
    global _BLAS_LIMIT
    if client is None:
        with single_threaded_blas() as limit:
            _BLAS_LIMIT = limit
            try:
                for _, run in design.crossings():
                    yield solve_af_crossing(model, run, design.road_surface)
            finally:
                _BLAS_LIMIT = None
        return
    from vbi.execution import run_tasks

    shared = client.scatter(model, broadcast=True, hash=False)
    # campaigns of other inputs or into other folders on one cluster never share a task
    digest = hashlib.sha256(pickle.dumps((model, design, where))).hexdigest()[:12]
    arguments = ((shared, run, design.road_surface) for _, run in design.crossings())
    keys = (f"vbi-campaign-{digest}-crossing-{number}" for number in range(len(design)))
    waiting: dict[int, tuple] = {}
    following = 0
    try:
        for number, outcome in run_tasks(solve_af_crossing, arguments, keys, progress=progress, total=len(design),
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
        """One crossing's AF per point at one speed.

        Parameters
        ----------
        speed_index : int
        amplification_factors : numpy.ndarray
            Per point.
        """
        self.counts[speed_index] += 1
        delta = amplification_factors - self.mean[speed_index]
        self.mean[speed_index] += delta / self.counts[speed_index]
        self.squared_deviations[speed_index] += delta * (amplification_factors - self.mean[speed_index])
        np.minimum(self.min[speed_index], amplification_factors, out=self.min[speed_index])
        np.maximum(self.max[speed_index], amplification_factors, out=self.max[speed_index])

    def as_dict(self) -> dict[str, np.ndarray]:
        """The statistics.

        Returns
        -------
        dict of str to numpy.ndarray
            min, mean, max and std, (speeds, points) each; NaN at speeds without a crossing.
        """
        solved = (self.counts > 0)[:, None]
        with np.errstate(invalid="ignore", divide="ignore"):
            std = np.sqrt(self.squared_deviations / self.counts[:, None])
        return {name: np.where(solved, values, np.nan)
                for name, values in (("min", self.min), ("mean", self.mean), ("max", self.max), ("std", std))}


class AfReducer:
    """A campaign's reducer: each crossing's outcome (AF per point, iterations, contact loss) reduced into the
    running statistics of its speed, the contact losses per speed and the iterations, and its rows written to
    af.csv at once (in design order).

    Parameters
    ----------
    design : CampaignDesign
    point_ids : list of int
        The sensor points, in the order of the AF values.
    rows : csv writer, optional
        af.csv's rows (None: no file).
    handle : file, optional
        af.csv, flushed after each crossing.
    """

    def __init__(self, design: CampaignDesign, point_ids: list[int], rows=None, handle=None):
        self.design, self.point_ids, self.rows, self.handle = design, point_ids, rows, handle
        self.statistics = RunningAfStatistics(design.speeds_m_s.size, len(point_ids))
        self.contact_losses = np.zeros(design.speeds_m_s.size, dtype=int)
        self.iterations = self.crossings = 0

    def add(self, key: tuple[int, int], outcome: tuple[np.ndarray, int, bool]) -> None:
        """One crossing's outcome.

        Parameters
        ----------
        key : tuple of int
            Its level indices (profile, speed).
        outcome : tuple
            Its AF per point, iterations and whether a tyre lost contact (:func:`solve_af_crossing`).
        """
        (profile, speed_index), (values, count, lost) = key, outcome
        self.statistics.add(speed_index, values)
        self.contact_losses[speed_index] += lost
        if self.rows is not None:
            speed = f"{self.design.speeds_m_s[speed_index]:.6g}"
            self.rows.writerows([self.design.seeds[profile], speed, point, f"{value:.9g}"]
                                for point, value in zip(self.point_ids, values))
            self.handle.flush()
        self.iterations += count
        self.crossings += 1
