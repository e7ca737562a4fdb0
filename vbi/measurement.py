"""The virtual sensors' measurement, transport-free: sampling at the sensor rate, sensor noise, the accelerometer's
g, the maxima of the amplification factor and the per-point summaries.

One module for every consumer (the ROS bridge node's sensor streams, ``vbi simulate``, the dataset store), so
the same scenario gives the same measured numbers everywhere. No ROS import.

Conventions: displacement, velocity and acceleration are vertical, upwards; a deflection is downwards, positive.
The sensors sample every ``sensors.sample_rate_hz`` (every :attr:`Scenario.sensor_decimation`-th solver step) from
the vehicles' first tyre on the deck to the last one off (the plan's ``own_step_count``). The AF of a point is the
maximum dynamic deflection over the maximum static one (V = 0), as defined in §3.2.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from vbi_common.choices import SENSOR_QUANTITIES
from vbi_common.constants import GRAVITY_M_S2
from vbi_common.conventions import IMU_STREAM_DOFS
from vbi_common.errors import VbiError
from vbi_common.sensor_noise import sensor_noise

if TYPE_CHECKING:
    from bridge_sim.response import PointResponse
    from vbi.coupling import CrossingResult
    from vbi_common.scenario import Scenario, SensorPoint


class NonFiniteMeasurement(VbiError, RuntimeError):
    """A sensor's value is not finite (a diverged solution): nothing of it is published."""


def sensor_rows(samples: np.ndarray, own_step_count: int, decimation: int) -> np.ndarray:
    """The rows of ``samples`` (solver step indices) that the sensors sample.

    Parameters
    ----------
    samples : numpy.ndarray
        Solver step indices, integers.
    own_step_count : int
        The last step of the crossing's own samples (later ones are the run-out of other vehicles).
    decimation : int
        Solver steps per sensor sample.

    Returns
    -------
    numpy.ndarray
        Indices into ``samples`` of the steps at most ``own_step_count`` that are multiples of ``decimation``.
    """
    return np.flatnonzero((samples <= own_step_count) & (samples % decimation == 0))


def sensor_sample_count(step_count: int, decimation: int) -> int:
    """How many sensor samples steps 0 to ``step_count`` hold: ``step_count // decimation + 1``.

    Parameters
    ----------
    step_count : int
        The last solver step.
    decimation : int
        Solver steps per sensor sample.

    Returns
    -------
    int
        The number of multiples of ``decimation`` in 0 .. ``step_count``.
    """
    return step_count // decimation + 1


def accelerometer_offset_m_s2(includes_gravity: bool) -> float:
    """What an accelerometer adds to the vertical acceleration: g if it measures a + g (a MEMS accelerometer at
    rest reads +g, the bridge streams' ``accelerometer_includes_gravity``), else 0.

    Parameters
    ----------
    includes_gravity : bool
        Whether the measured acceleration is a + g.

    Returns
    -------
    float
        :data:`GRAVITY_M_S2` or 0.0 (m/s^2).
    """
    return GRAVITY_M_S2 if includes_gravity else 0.0


@dataclass
class SensorSamples:
    """The sensors' values at some sensor samples: ``samples`` (solver step indices) and, per (point id,
    quantity), one value per sample in the quantity's unit (m, m/s, m/s^2)."""

    samples: np.ndarray
    values: dict[tuple[int, str], np.ndarray]

    def check_finite(self, start_time_s: float) -> None:
        """Raise :class:`NonFiniteMeasurement` naming the first (point, quantity) with a non-finite value.

        Parameters
        ----------
        start_time_s : float
            The time of the first sample, for the message.

        Raises
        ------
        NonFiniteMeasurement
            If any value is NaN or infinite.
        """
        for (point_id, quantity), values in self.values.items():
            if not np.all(np.isfinite(values)):
                raise NonFiniteMeasurement(f"non-finite {quantity} at point {point_id} from t = {start_time_s:g} s; "
                                           "nothing of it was published")


@dataclass
class PointSensors:
    """The virtual sensors of a run at the scenario's sensor points: what they measure of the committed samples,
    and the running maxima of the downward deflection over the crossing's own samples (for the AF).

    Attributes
    ----------
    point_ids : tuple of int
        The sensor points, in the order of the response's columns.
    decimation : int
        Solver steps per sensor sample.
    own_step_count : int
        The last step the sensors sample.
    noise : dict
        Noise per (point id, quantity), indexed by sensor sample (:func:`vbi_common.sensor_noise.sensor_noise`);
        empty without noise.
    acceleration_offset_m_s2 : float
        Added to every acceleration (:func:`accelerometer_offset_m_s2`).
    max_deflection_m : numpy.ndarray
        Per point, the largest downward deflection so far (-inf before any sample).
    """

    point_ids: tuple[int, ...]
    decimation: int
    own_step_count: int
    noise: dict[tuple[int, str], np.ndarray]
    acceleration_offset_m_s2: float
    max_deflection_m: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.max_deflection_m = np.full(len(self.point_ids), -np.inf)

    @classmethod
    def for_run(cls, scenario: Scenario, own_step_count: int, step_count: int,
                includes_gravity: bool) -> PointSensors:
        """The sensors of a run of ``scenario`` whose plan has ``own_step_count`` and ``step_count`` steps.

        Parameters
        ----------
        scenario : Scenario
            Its sensor points, ``sensors.sample_rate_hz`` and ``sensors.noise``.
        own_step_count, step_count : int
            The plan's last own step and last step (noise is drawn for every sensor sample up to the last step).
        includes_gravity : bool
            Whether the accelerations are a + g.

        Returns
        -------
        PointSensors
        """
        ids = tuple(point.id for point in scenario.sensor_points)
        decimation = scenario.sensor_decimation
        noise = sensor_noise(scenario.sensors.noise, scenario.sensors.sample_rate_hz, ids,
                             sensor_sample_count(step_count, decimation))
        return cls(ids, decimation, own_step_count, noise, accelerometer_offset_m_s2(includes_gravity))

    def observe(self, samples: np.ndarray, response: PointResponse) -> SensorSamples:
        """Take the points' response at ``samples``: update the deflection maxima over the own samples, and return
        what the sensors measure at the sensor-rate samples among them (noise and the accelerometer's offset added).

        Parameters
        ----------
        samples : numpy.ndarray
            Solver step indices of the response's rows.
        response : PointResponse
            Displacement, velocity and acceleration per (sample, point), upwards.

        Returns
        -------
        SensorSamples
            Possibly of no sample.
        """
        own = samples <= self.own_step_count
        if np.any(own):
            self.max_deflection_m = np.maximum(self.max_deflection_m, np.max(-response.displacement_m[own], axis=0))
        rows = sensor_rows(samples, self.own_step_count, self.decimation)
        measured = measured_quantities(quantity_series(response, rows), samples[rows] // self.decimation, self.noise,
                                       self.point_ids, self.acceleration_offset_m_s2)
        values = {(point_id, quantity): measured[quantity][:, column]
                  for column, point_id in enumerate(self.point_ids) for quantity in SENSOR_QUANTITIES}
        return SensorSamples(samples[rows], values)


def quantity_series(response: PointResponse, rows: np.ndarray | slice = slice(None)) -> dict[str, np.ndarray]:
    """The rows ``rows`` of a point response per sensor quantity (:data:`SENSOR_QUANTITIES`).

    Parameters
    ----------
    response : PointResponse
        Displacement, velocity and acceleration per (sample, point), upwards.
    rows : numpy.ndarray or slice, optional
        The rows taken (all by default).

    Returns
    -------
    dict
        ``displacement``, ``velocity``, ``acceleration`` -> (rows, points).
    """
    return {"displacement": response.displacement_m[rows], "velocity": response.velocity_m_s[rows],
            "acceleration": response.acceleration_m_s2[rows]}


def measured_quantities(series: dict[str, np.ndarray], sample_index: np.ndarray,
                        noise: dict[tuple[int, str], np.ndarray], point_ids: Sequence[int],
                        acceleration_offset_m_s2: float) -> dict[str, np.ndarray]:
    """What the sensors measure of the points' response at sensor samples: each quantity's noise at those samples
    added (the quantities with a series in ``noise``, :func:`vbi_common.sensor_noise.sensor_noise`) and the
    accelerometer's offset added to the acceleration if it is not 0. Nothing zero is added, so a noise-free
    quantity keeps its exact values (-0.0 included).

    The one rule of the bridge node's streams (:meth:`PointSensors.observe`, after its decimation) and of the
    dataset store (whose task computes the response at the sensor samples only).

    Parameters
    ----------
    series : dict
        Per quantity of :data:`SENSOR_QUANTITIES`, the response (sensor samples, points), in the order of
        ``point_ids``.
    sample_index : numpy.ndarray
        The sensor sample index (solver step // decimation) of each row, the index into the noise series.
    noise : dict
        Noise per (point id, quantity), indexed by sensor sample; empty without noise.
    point_ids : sequence of int
        The points of the series' columns.
    acceleration_offset_m_s2 : float
        :func:`accelerometer_offset_m_s2`.

    Returns
    -------
    dict
        Per quantity, the measured values (sensor samples, points).
    """
    measured = dict(series)
    for quantity in SENSOR_QUANTITIES:
        columns = [noise[point_id, quantity][sample_index] for point_id in point_ids if (point_id, quantity) in noise]
        if columns:
            measured[quantity] = series[quantity] + np.stack(columns, axis=1)
    if acceleration_offset_m_s2:
        measured["acceleration"] = measured["acceleration"] + acceleration_offset_m_s2
    return measured


@dataclass
class VehicleSamples:
    """A vehicle's committed samples at the sensor rate: ``samples`` (solver step indices), its states [q, q']
    (samples, 2n) and q'' (samples, n), the contact input u = w + r and u' under each tyre (samples, tyres, eq 15)
    and the tyre loads N = -P (samples, tyres; positive downwards, eq 8)."""

    samples: np.ndarray
    states: np.ndarray
    accelerations: np.ndarray
    contact_displacement_m: np.ndarray
    contact_velocity_m_s: np.ndarray
    tyre_loads_n: np.ndarray

    @classmethod
    def of_commits(cls, commits: Sequence, own_step_count: int, decimation: int) -> VehicleSamples:
        """The sensor-rate samples (:func:`sensor_rows`) of a vehicle's commits, in order.

        Parameters
        ----------
        commits : sequence of vbi.vehicle_client.VehicleCommit
            Each with ``samples``, ``states``, ``accelerations``, ``contact_displacement_m``,
            ``contact_velocity_m_s`` and ``tyre_loads_n`` (P, positive upwards), the new samples of a window.
        own_step_count, decimation : int
            As for :func:`sensor_rows`.

        Returns
        -------
        VehicleSamples

        Raises
        ------
        NonFiniteMeasurement
            If any value is NaN or infinite.
        """
        parts = [[] for _ in range(6)]
        for commit in commits:
            rows = sensor_rows(commit.samples, own_step_count, decimation)
            for part, values in zip(parts, (commit.samples, commit.states, commit.accelerations,
                                            commit.contact_displacement_m, commit.contact_velocity_m_s,
                                            -commit.tyre_loads_n)):
                part.append(values[rows])
        taken = cls(*(np.concatenate(part) for part in parts))
        if taken.samples.size and not all(np.all(np.isfinite(values)) for values in (
                taken.states, taken.accelerations, taken.contact_displacement_m, taken.contact_velocity_m_s,
                taken.tyre_loads_n)):
            raise NonFiniteMeasurement(f"non-finite vehicle response from sample {taken.samples[0]}; nothing of it "
                                       "was published")
        return taken

    def stream_values(self, streams: Sequence[str], dof_names: Sequence[str]) -> dict[str, np.ndarray]:
        """The values of a vehicle's streams (:func:`vbi_common.conventions.vehicle_streams`), (samples, fields)
        each: an Imu stream's vertical acceleration a + g and its roll and pitch rates (0 for a DOF the vehicle
        lacks), the DOFs' q, q', q'', the tyres' u, u' and N.

        Parameters
        ----------
        streams : sequence of str
            Stream names.
        dof_names : sequence of str
            The vehicle's DOFs, in its model's order.

        Returns
        -------
        dict
            Per stream, the values in the order of its message fields.
        """
        n, names = len(dof_names), list(dof_names)
        zeros = np.zeros(self.samples.size)
        values = {}
        for stream in streams:
            if stream in IMU_STREAM_DOFS:
                heave, roll, pitch = IMU_STREAM_DOFS[stream]
                values[stream] = np.column_stack([
                    self.accelerations[:, names.index(heave)] + GRAVITY_M_S2,
                    self.states[:, n + names.index(roll)] if roll in names else zeros,
                    self.states[:, n + names.index(pitch)] if pitch in names else zeros,
                ])
            elif stream == "dofs":
                values[stream] = np.hstack([self.states[:, :n], self.states[:, n:], self.accelerations])
            else:
                values[stream] = np.hstack([self.contact_displacement_m, self.contact_velocity_m_s, self.tyre_loads_n])
        return values


def point_maxima(points: Sequence[SensorPoint], static_m: Sequence[float], dynamic_m: Sequence[float]) -> list[dict]:
    """The per-point records of a summary: position, maximum static and dynamic deflection (m, down) and their
    ratio, the amplification factor (§3.2).

    Parameters
    ----------
    points : sequence of SensorPoint
        The sensor points.
    static_m, dynamic_m : sequence of float
        Per point, the maximum static and dynamic deflection (m, down).

    Returns
    -------
    list of dict
        ``id``, ``x_m``, ``y_m``, ``max_static_deflection_m``, ``max_dynamic_deflection_m``,
        ``amplification_factor`` per point.
    """
    records = []
    for index, point in enumerate(points):
        static, dynamic = float(static_m[index]), float(dynamic_m[index])
        records.append({"id": point.id, "x_m": point.x_m, "y_m": point.y_m, "max_static_deflection_m": static,
                        "max_dynamic_deflection_m": dynamic, "amplification_factor": dynamic / static})
    return records


def points_table(points: list[dict]) -> list[str]:
    """The lines of the per-point table that ``vbi simulate`` and ``vbi run`` print: static and dynamic maxima
    (mm, down) and AF.

    Parameters
    ----------
    points : list of dict
        The records of :func:`point_maxima`.

    Returns
    -------
    list of str
        A header line and one line per point.
    """
    lines = [f"{'point':>5}  {'x_m':>7}  {'y_m':>6}  {'static_mm':>9}  {'dynamic_mm':>10}  {'AF':>7}"]
    for point in points:
        lines.append(f"{point['id']:>5}  {point['x_m']:>7.2f}  {point['y_m']:>6.2f}  "
                     f"{1e3 * point['max_static_deflection_m']:>9.4f}  "
                     f"{1e3 * point['max_dynamic_deflection_m']:>10.4f}  "
                     f"{point['amplification_factor']:>7.4f}")
    return lines


def simulate_summary(result: CrossingResult) -> dict:
    """The JSON document of ``vbi simulate``: the vehicles, the iteration's statistics, the first contact loss
    and the per-point maxima (:func:`point_maxima`).

    Parameters
    ----------
    result : CrossingResult
        One solved crossing.

    Returns
    -------
    dict
        ``speed_m_s`` (None for a traffic), ``vehicles``, ``iterations``, ``residual``, ``contact_loss`` and
        ``points``.
    """
    contact_loss = result.contact_loss
    vehicles = [{"name": motion.name, "speed_m_s": motion.speed_m_s,
                 "direction": "+x" if motion.direction > 0 else "-x",
                 "entry_time_s": motion.entry_time_s} for motion in result.plan.vehicles]
    return {
        "speed_m_s": vehicles[0]["speed_m_s"] if len(vehicles) == 1 else None,
        "vehicles": vehicles,
        "iterations": result.iterations,
        "residual": result.residual,
        "contact_loss": None if contact_loss is None else {"tyre": contact_loss[0], "time_s": contact_loss[1]},
        "points": point_maxima(result.model.points, result.static_max_deflection_m,
                               result.max_dynamic_deflection_m),
    }
