"""Sensor noise of the virtual sensors: seeded white noise plus a bias per point and quantity.

One function for every consumer (the ROS bridge node's sensor streams, the dataset store), so the same
``sensors.noise`` gives the same numbers everywhere. No ROS import.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from vbi_common.choices import SENSOR_QUANTITIES
from vbi_common.scenario import SensorNoise


def sensor_noise(noise: SensorNoise | None, sample_rate_hz: float, point_ids: Sequence[int],
                 count: int) -> dict[tuple[int, str], np.ndarray]:
    """The first ``count`` noise samples of every (point id, quantity), in units of the quantity (m, m/s, m/s^2):
    ``bias + density * sqrt(sample_rate_hz / 2) * z`` with z standard normal drawn by
    ``numpy.random.default_rng([noise.seed, point_id, quantity_index])`` (quantity_index in
    :data:`SENSOR_QUANTITIES`), so sample k is the same whatever ``count``. ``None``: no noise, an empty mapping."""
    if noise is None:
        return {}
    sigma_scale = np.sqrt(sample_rate_hz / 2.0)
    series = {}
    for point_id in point_ids:
        for index, quantity in enumerate(SENSOR_QUANTITIES):
            spec = getattr(noise, quantity)
            generator = np.random.default_rng([noise.seed, point_id, index])
            series[(point_id, quantity)] = spec.bias + spec.density * sigma_scale * generator.standard_normal(count)
    return series
