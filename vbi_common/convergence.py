"""Convergence control of the iterative procedure of Figure 4, used by the in-process coupler and by the
ROS vehicle node alike."""

from __future__ import annotations

import math

import numpy as np

from vbi_common.errors import VbiError

_DIVERGING_ITERATIONS = 3
_GROWTH = 2.0
_ABSURD_DEFLECTION_M = 1e3
_MINIMUM_SCALE_M = 1e-12


class CouplingError(VbiError, RuntimeError):
    """The vehicle–bridge iteration did not converge; the message names the window, iteration and residual."""


def deflection_residual(new: np.ndarray, old: np.ndarray) -> tuple[float, float]:
    """(max |w_new - w_old| / max |w_new|, max |w_new|) under the tyres over the window; the first is scale-free
    for a linear problem, the second watches for divergence. Not finite if either deflection is not."""
    magnitude = float(np.abs(new).max(initial=0.0))
    change = float(np.abs(new - old).max(initial=0.0))
    if not (math.isfinite(magnitude) and math.isfinite(change)):
        return float("inf"), magnitude
    return change / max(magnitude, _MINIMUM_SCALE_M), magnitude


class IterationMonitor:
    """Counts the iterations of one window and decides: converged, go on, diverged, or out of iterations."""

    def __init__(self, tolerance: float, max_iterations: int, window: int = 0):
        self.tolerance = tolerance
        self.max_iterations = max_iterations
        self.window = window
        self.iterations = 0
        self.residuals: list[float] = []
        self.magnitudes: list[float] = []

    def converged(self, residual: float, magnitude_m: float) -> bool:
        """Record one iteration's residual and max |w|; True when within tolerance, CouplingError on failure."""
        self.iterations += 1
        self.residuals.append(residual)
        self.magnitudes.append(magnitude_m)
        if residual <= self.tolerance and math.isfinite(magnitude_m):
            return True
        where = f"window {self.window} at iteration {self.iterations}"
        if not (math.isfinite(residual) and math.isfinite(magnitude_m)):
            raise CouplingError(
                f"coupling diverged in {where}: the deflection is not finite "
                "(check the time step against the highest mode and the tyre stiffness)"
            )
        recent = self.magnitudes[-(_DIVERGING_ITERATIONS + 1) :]
        growing = len(recent) > _DIVERGING_ITERATIONS and all(b > _GROWTH * a for a, b in zip(recent, recent[1:]))
        if magnitude_m > _ABSURD_DEFLECTION_M or (residual > 0.5 and growing):
            raise CouplingError(
                f"coupling diverged in {where}: residual {residual:.3g}, deflection under the tyres grew to "
                f"{magnitude_m:.3g} m (the iteration of Figure 4 cannot converge for this vehicle-bridge pair; "
                "check tyre stiffness and time step)"
            )
        if self.iterations >= self.max_iterations:
            raise CouplingError(
                f"coupling did not converge in window {self.window} within {self.max_iterations} iterations: "
                f"residual {residual:.3g} > tolerance {self.tolerance:g}"
            )
        return False
