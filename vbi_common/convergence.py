"""Convergence control of the iterative procedure of Figure 4, used by the in-process coupler and by the
ROS vehicle node alike."""

from __future__ import annotations

import numpy as np

from vbi_common.errors import VbiError

_DIVERGING_ITERATIONS = 3
_MINIMUM_SCALE_M = 1e-12


class CouplingError(VbiError, RuntimeError):
    """The vehicle–bridge iteration did not converge; the message names the window, iteration and residual."""


def deflection_residual(new: np.ndarray, old: np.ndarray) -> float:
    """max |w_new - w_old| / max |w_new| under the tyres over the window (scale-free for a linear problem)."""
    if not (np.all(np.isfinite(new)) and np.all(np.isfinite(old))):
        return float("inf")
    scale = max(float(np.max(np.abs(new), initial=0.0)), _MINIMUM_SCALE_M)
    return float(np.max(np.abs(new - old), initial=0.0)) / scale


class IterationMonitor:
    """Counts the iterations of one window and decides: converged, go on, diverged, or out of iterations."""

    def __init__(self, tolerance: float, max_iterations: int, window: int = 0):
        self.tolerance = tolerance
        self.max_iterations = max_iterations
        self.window = window
        self.iterations = 0
        self.residuals: list[float] = []

    def converged(self, residual: float) -> bool:
        """Record one iteration's residual; True when within tolerance, raise CouplingError on failure."""
        self.iterations += 1
        self.residuals.append(residual)
        if not np.isfinite(residual):
            raise CouplingError(
                f"coupling diverged in window {self.window} at iteration {self.iterations}: residual is not finite "
                "(check the time step against the highest mode and the tyre stiffness)"
            )
        if residual <= self.tolerance:
            return True
        recent = self.residuals[-(_DIVERGING_ITERATIONS + 1) :]
        if residual > 1.0 and len(recent) > _DIVERGING_ITERATIONS and all(b > a for a, b in zip(recent, recent[1:])):
            raise CouplingError(
                f"coupling diverged in window {self.window} at iteration {self.iterations}: residual {residual:.3g} "
                f"grew for {_DIVERGING_ITERATIONS} iterations (tolerance {self.tolerance:g})"
            )
        if self.iterations >= self.max_iterations:
            raise CouplingError(
                f"coupling did not converge in window {self.window} within {self.max_iterations} iterations: "
                f"residual {residual:.3g} > tolerance {self.tolerance:g}"
            )
        return False
