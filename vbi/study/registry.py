"""The study factors, in the order of the full factorial (the first slowest) and of a sampled design's columns.
Adding a factor: a :class:`vbi.study.factor.Factor` in its own module, and one line here."""

from __future__ import annotations

from vbi.study.bridge_factors import StateFactor, TemperatureFactor
from vbi.study.factor import Factor
from vbi.study.motion_factors import RoadProfilesFactor, SpeedFactor
from vbi.study.noise_factor import NoiseFactor
from vbi.study.vehicle_factor import VehicleFactor

#: Every factor a study file may give, in design order.
FACTORS: list[Factor] = [StateFactor(), TemperatureFactor(), VehicleFactor(), SpeedFactor(), RoadProfilesFactor(),
                         NoiseFactor()]
