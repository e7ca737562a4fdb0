"""The studies of §3.2: amplification factor against speed (Figures 8–10, 15, 17), and the Monte Carlo
campaign over road profiles (Figure 16), run on all cores."""

from __future__ import annotations

import csv
import json
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vbi.coupling import CrossingModel, CrossingResult, build_crossing_model, solve_crossings
from vbi_common.errors import InputError
from vbi_common.files import atomic_output
from vbi_common.scenario import Scenario
from vbi_common.threads import single_threaded_blas


def parse_speed_range(text: str) -> np.ndarray:
    """'start:stop:step' in m/s, stop included (10:45:1.25 gives the paper's 29 speeds), or 'a,b,c'."""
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
        count = int(np.floor((stop - start) / step + 1e-9)) + 1 if np.isfinite(stop - start) else 0
        speeds = start + step * np.arange(max(count, 0))
    if speeds.size == 0:
        raise InputError(f"--speeds-m-s: the range {text!r} holds no speed")
    if not np.all(np.isfinite(speeds)) or np.any(speeds <= 0):
        raise InputError(f"--speeds-m-s: speeds must be positive and finite, got {text!r}")
    return speeds


def speed_parameter(speeds_m_s: np.ndarray, span_length_m: float, first_frequency_hz: float) -> np.ndarray:
    """sigma = V / (2 l f_1) of eq 20."""
    return np.asarray(speeds_m_s) / (2.0 * span_length_m * first_frequency_hz)


def simulate_summary(result: CrossingResult) -> dict:
    """The JSON document of ``vbi simulate`` (deflections downward, positive)."""
    dynamic = result.max_dynamic_deflection_m
    static = result.model.static_max_deflection_m
    return {
        "speed_m_s": result.plan.speed_m_s,
        "iterations": result.iterations,
        "residual": result.residual,
        "points": [
            {
                "id": point.id,
                "x_m": point.x_m,
                "y_m": point.y_m,
                "max_static_deflection_m": float(static[index]),
                "max_dynamic_deflection_m": float(dynamic[index]),
                "amplification_factor": float(dynamic[index] / static[index]),
            }
            for index, point in enumerate(result.model.points)
        ],
    }


@dataclass(frozen=True)
class CampaignSettings:
    scenario: Scenario
    road_surface: str
    damping_scale: float
    bridge_model: str = "plate"


_WORKER_MODEL: CrossingModel | None = None
_WORKER_BLAS_LIMIT = None


def _worker_start(settings: CampaignSettings) -> None:
    global _WORKER_MODEL, _WORKER_BLAS_LIMIT
    _WORKER_BLAS_LIMIT = single_threaded_blas()
    _WORKER_MODEL = build_crossing_model(settings.scenario, settings.bridge_model, settings.damping_scale)


def _solve_speed(task: tuple[float, list[int], str]) -> tuple[float, np.ndarray, int]:
    """All profiles at one speed, one crossing at a time: single runs keep the arrays cache-sized, which is
    about twice as fast per step here as one batch of all profiles."""
    speed, seeds, surface = task
    results = [solve_crossings(_WORKER_MODEL, [speed], seeds=[seed], road_surface=surface)[0] for seed in seeds]
    return speed, np.array([result.amplification_factors for result in results]), sum(r.iterations for r in results)


@dataclass
class CampaignResult:
    """AF[profile, speed, point] of a campaign and what produced it."""

    speeds_m_s: np.ndarray
    seeds: list[int]
    point_ids: list[int]
    amplification_factors: np.ndarray
    road_surface: str
    damping_scale: float
    first_frequency_hz: float
    span_length_m: float
    iterations: int

    def statistics(self) -> dict[str, np.ndarray]:
        """min, mean, max, std over profiles: (speeds, points) each (Figure 16)."""
        af = self.amplification_factors
        return {"min": af.min(axis=0), "mean": af.mean(axis=0), "max": af.max(axis=0), "std": af.std(axis=0)}


def run_campaign(
    scenario: Scenario,
    speeds_m_s: np.ndarray,
    profiles: int,
    seed: int,
    road_surface: str,
    damping_scale: float = 1.0,
    workers: int | None = None,
    progress: bool = True,
) -> CampaignResult:
    """Every (profile, speed) crossing; one task per speed with all profiles batched, spread over processes."""
    from tqdm import tqdm

    if profiles < 1:
        raise InputError(f"--profiles must be at least 1, got {profiles}")
    seeds = [seed + index for index in range(profiles)] if road_surface == "rough" else [seed]
    settings = CampaignSettings(scenario, road_surface, damping_scale)
    workers = workers or min(os.cpu_count() or 1, len(speeds_m_s))
    tasks = [(float(speed), seeds, road_surface) for speed in speeds_m_s]
    by_speed: dict[float, np.ndarray] = {}
    iterations = 0
    bar = tqdm(total=len(tasks) * len(seeds), unit="crossing", desc="campaign", disable=not progress)
    try:
        if workers == 1:
            _worker_start(settings)
            outcomes = map(_solve_speed, tasks)
            for speed, values, count in outcomes:
                by_speed[speed] = values
                iterations += count
                bar.update(len(seeds))
        else:
            with ProcessPoolExecutor(max_workers=workers, initializer=_worker_start, initargs=(settings,)) as pool:
                for speed, values, count in pool.map(_solve_speed, tasks):
                    by_speed[speed] = values
                    iterations += count
                    bar.update(len(seeds))
    finally:
        bar.close()
    model = build_crossing_model(scenario, settings.bridge_model, damping_scale)
    af = np.stack([by_speed[float(speed)] for speed in speeds_m_s], axis=1)
    return CampaignResult(
        speeds_m_s=np.asarray(speeds_m_s, dtype=float),
        seeds=seeds,
        point_ids=[point.id for point in model.points],
        amplification_factors=af,
        road_surface=road_surface,
        damping_scale=damping_scale,
        first_frequency_hz=float(model.modal_model.modal_frequencies_hz[0]),
        span_length_m=float(scenario.bridge.span_lengths_m[0]),
        iterations=iterations,
    )


def write_campaign(result: CampaignResult, out_dir: Path, scenario_name: str) -> list[Path]:
    """af.csv, summary.json and the plots into out_dir, each file written atomically."""
    from vbi.plots import plot_af_statistics, plot_af_vs_speed

    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    path = out_dir / "af.csv"
    with atomic_output(path) as temporary, open(temporary, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["profile", "speed_m_s", "point", "amplification_factor"])
        for p_index, seed in enumerate(result.seeds):
            for s_index, speed in enumerate(result.speeds_m_s):
                for q_index, point in enumerate(result.point_ids):
                    writer.writerow([seed, f"{speed:.6g}", point, f"{result.amplification_factors[p_index, s_index, q_index]:.9g}"])
    written.append(path)
    stats = result.statistics()
    summary = {
        "scenario": scenario_name,
        "road": result.road_surface,
        "profiles": len(result.seeds) if result.road_surface == "rough" else 0,
        "seeds": result.seeds,
        "vehicle_damping_scale": result.damping_scale,
        "first_frequency_hz": result.first_frequency_hz,
        "iterations": result.iterations,
        "speeds": [
            {
                "speed_m_s": float(speed),
                "speed_parameter": float(speed_parameter(speed, result.span_length_m, result.first_frequency_hz)),
                "points": [
                    {
                        "point": point,
                        **{name: float(values[s_index, q_index]) for name, values in stats.items()},
                    }
                    for q_index, point in enumerate(result.point_ids)
                ],
            }
            for s_index, speed in enumerate(result.speeds_m_s)
        ],
    }
    path = out_dir / "summary.json"
    with atomic_output(path) as temporary:
        temporary.write_text(json.dumps(summary, indent=1))
    written.append(path)
    path = out_dir / "af_vs_speed.png"
    plot_af_vs_speed(result, path, title=scenario_name)
    written.append(path)
    path = out_dir / "af_statistics.png"
    plot_af_statistics(result, path, title=scenario_name)
    written.append(path)
    return written
