"""Sensor noise of the virtual sensors: seeded white noise plus a bias per point and quantity.

One function for every consumer (the ROS bridge node's sensor streams, the dataset store), so the same
``sensors.noise`` gives the same numbers everywhere. No ROS import.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from vbi_common.choices import SENSOR_QUANTITIES
from vbi_common.scenario import SensorNoise


def noisy_quantities(noise: SensorNoise | None) -> tuple[str, ...]:
    """The quantities of :data:`SENSOR_QUANTITIES` whose noise adds something (a density or a bias).

    Parameters
    ----------
    noise : SensorNoise or None
        The sensors' noise; None: none.

    Returns
    -------
    tuple of str
        In the order of :data:`SENSOR_QUANTITIES`; empty without noise.
    """
    if noise is None:
        return ()
    return tuple(quantity for quantity in SENSOR_QUANTITIES
                 if getattr(noise, quantity).density or getattr(noise, quantity).bias)


def sensor_noise(noise: SensorNoise | None, sample_rate_hz: float, point_ids: Sequence[int],
                 count: int) -> dict[tuple[int, str], np.ndarray]:
    """The first ``count`` noise samples of every point id and noisy quantity (:func:`noisy_quantities`), in units
    of the quantity (m, m/s, m/s^2).

    Sample k is ``bias + density * sqrt(sample_rate_hz / 2) * z`` with z standard normal drawn by
    ``numpy.random.default_rng([noise.seed, point_id, quantity_index])`` (quantity_index in
    :data:`SENSOR_QUANTITIES`), the same whatever ``count``. A quantity of density and bias 0 has no series: its
    values are left exact (adding zeros would only turn -0.0 into +0.0).

    Parameters
    ----------
    noise : SensorNoise or None
        The sensors' noise and its seed; None: no noise.
    sample_rate_hz : float
        The sensors' sample rate.
    point_ids : sequence of int
        The sensor points.
    count : int
        Samples per series.

    Returns
    -------
    dict
        (point id, quantity) -> ``count`` samples; empty without noise.
    """
    noisy = noisy_quantities(noise)
    sigma_scale = np.sqrt(sample_rate_hz / 2.0)
    series = {}
    for point_id in point_ids:
        for index, quantity in enumerate(SENSOR_QUANTITIES):
            if quantity in noisy:
                spec = getattr(noise, quantity)
                generator = np.random.default_rng([noise.seed, point_id, index])
                series[(point_id, quantity)] = spec.bias + spec.density * sigma_scale * generator.standard_normal(count)
    return series
