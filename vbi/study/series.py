"""The store's per-crossing time series: their names, dimensions, dtype and codec."""

from __future__ import annotations

import numpy as np

#: dtype of the time series (crossing, sample, ...): float32 halves the store (7 significant digits, far below
#: any sensor's noise); times and ground truth are float64.
SERIES_DTYPE = np.float32
#: Codec of the time series: Blosc LZ4 with byte shuffle, faster to write and smaller than Zarr's default zstd
#: (bench/README.md: codecs measured).
SERIES_COMPRESSOR = {"name": "blosc", "configuration": {"cname": "lz4", "clevel": 5, "shuffle": "shuffle"}}
#: The per-crossing time series: name -> (third dimension, units, description).
SERIES = {
    "displacement": ("point", "m", "deck displacement at the point, up positive"),
    "velocity": ("point", "m/s", "deck velocity at the point, up positive"),
    "acceleration": ("point", "m/s2", "deck acceleration at the point, up positive, without g"),
    "tyre_loads": ("tyre", "N", "tyre-road contact force, down positive (on the deck or, off it, on the road)"),
    "contact_displacement": ("tyre", "m", "deck displacement under the tyre (drive-by contact-point response)"),
    "vehicle_acceleration": ("dof", "m/s2 or rad/s2", "second derivative of the vehicle's DOFs"),
}
#: Whether the store's ``acceleration`` is a + g (no: a, the deck's own; the logs' Imu streams carry a + g).
ACCELERATION_INCLUDES_GRAVITY = False
#: The arrays a block writes.
BLOCK_ARRAYS = (*SERIES, "valid_samples", "error", "completed")
