"""Probe for issue 27: one iteration of each half as a single fused, compiled loop over the samples (numba), against
today's numpy solve, on the arrays of a real crossing; reports, asserts nothing.

The inputs are captured from one crossing of the paper scenario at 20 m/s on the rough road (the contact
window's last iteration: its tyre loads for the bridge, its deflection and rate for the vehicle). The fused
loops compute per sample what the numpy code computes per kernel over the window: the bridge's modal forces,
the all-pole modal filters and their three-tap outputs T and T', the deflection and its rate under every tyre;
the vehicle's contact input, its complex modal recurrences and its tyre loads (in complex arithmetic, and again
with Re and Im as separate real arrays). The shapes along the tyre paths are laid out once per crossing as
(samples, modes) per tyre, and T, T' are written as (samples, modes), so that a sample's modes are contiguous
(written as today's (modes, samples), the same loop ran 1.5-2x slower).

numba is not a dependency of the project: run with it on the path, e.g.
  pip install --target /tmp/numba-pkgs --no-deps numba llvmlite
  PYTHONPATH=/tmp/numba-pkgs .venv/bin/python bench/fused_kernel_probe.py [--modal-basis converged]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml
from threadpoolctl import threadpool_limits

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from bridge_sim.response import BridgeHalf  # noqa: E402
from timing import median_seconds  # noqa: E402
from vbi.coupling import build_crossing_model, solve_crossings  # noqa: E402
from vbi_common.scenario import load_scenario  # noqa: E402
from vehicle_sim.crossing import VehicleHalf  # noqa: E402

SCENARIO = REPO / "msg_config" / "paper_three_span.yaml"


def capture(model):
    """The arguments of the contact window's last bridge and vehicle solves of one rough-road crossing."""
    seen, sizes = {}, {"bridge": 0, "vehicle": 0}
    bridge_solve, vehicle_solve = BridgeHalf.solve, VehicleHalf.solve

    def bridge(self, tyre_x_m, speeds, loads, start=None, initial_state=None):
        if np.shape(tyre_x_m)[1] >= sizes["bridge"]:
            sizes["bridge"] = np.shape(tyre_x_m)[1]
            seen["bridge"] = (self, [np.array(tyre_x_m), np.array(speeds), np.array(loads), start])
        return bridge_solve(self, tyre_x_m, speeds, loads, start, initial_state=initial_state)

    def vehicle(self, start, deflection, rate, initial_state=None):
        if np.shape(deflection)[1] >= sizes["vehicle"]:
            sizes["vehicle"] = np.shape(deflection)[1]
            seen["vehicle"] = (self, [start, np.array(deflection), np.array(rate), np.array(self.state)])
        return vehicle_solve(self, start, deflection, rate, initial_state=initial_state)

    BridgeHalf.solve, VehicleHalf.solve = bridge, vehicle
    try:
        solve_crossings(model, [20.0], road_surface="rough")
    finally:
        BridgeHalf.solve, VehicleHalf.solve = bridge_solve, vehicle_solve
    return seen["bridge"], seen["vehicle"]


def kernels(numba, cache: bool, fastmath: bool):
    @numba.njit(cache=cache, fastmath=fastmath)
    def bridge_window(values, slopes, first, count, loads, speed, pole_sum, pole_product, d_taps, v_taps,
                      before_last, last, displacement, velocity, deflection, rate):
        """values/slopes[tyre]: (n_tyre, M) from sample first[tyre]; loads (S, T); d/v_taps (3, M); y_-2, y_-1 (M);
        T, T' out as (S, M)."""
        samples, tyres = loads.shape
        modes = pole_sum.size
        y2 = before_last.copy()
        y1 = last.copy()
        force = np.empty(modes)
        for k in range(samples):
            force[:] = 0.0
            for tyre in range(tyres):
                j = k - first[tyre]
                if 0 <= j < count[tyre]:
                    p = loads[k, tyre]
                    for m in range(modes):
                        force[m] += values[tyre, j, m] * p
            for m in range(modes):
                y = force[m] + (pole_sum[m] * y1[m] + (-pole_product[m]) * y2[m])
                displacement[k, m] = d_taps[0, m] * y + d_taps[1, m] * y1[m] + d_taps[2, m] * y2[m]
                velocity[k, m] = v_taps[0, m] * y + v_taps[1, m] * y1[m] + v_taps[2, m] * y2[m]
                y2[m] = y1[m]
                y1[m] = y
            for tyre in range(tyres):
                j = k - first[tyre]
                if 0 <= j < count[tyre]:
                    w = 0.0
                    wt = 0.0
                    wx = 0.0
                    for m in range(modes):
                        w += values[tyre, j, m] * displacement[k, m]
                        wt += values[tyre, j, m] * velocity[k, m]
                        wx += slopes[tyre, j, m] * displacement[k, m]
                    deflection[k, tyre] = w
                    rate[k, tyre] = wt + wx * speed[k, tyre]
                else:
                    deflection[k, tyre] = 0.0
                    rate[k, tyre] = 0.0

    @numba.njit(cache=cache, fastmath=fastmath)
    def vehicle_window(deflection, rate, elevation, road_rate, z0, eigenvalues, start_gain, end_gain,
                       output, direct, static, loads):
        """Tyre loads (S, T) of the exact first-order hold in modal form; returns z at the last sample."""
        samples, tyres = deflection.shape
        coordinates, inputs = start_gain.shape
        w = np.empty(inputs)
        w_next = np.empty(inputs)
        z = z0.copy()
        for t in range(tyres):
            w_next[t] = deflection[0, t] + elevation[0, t]
            w_next[tyres + t] = rate[0, t] + road_rate[0, t]
        for k in range(samples):
            w[:] = w_next
            for t in range(tyres):
                total = static[t]
                for c in range(coordinates):
                    total += output[t, c].real * z[c].real - output[t, c].imag * z[c].imag
                for i in range(inputs):
                    total += direct[t, i] * w[i]
                loads[k, t] = -total
            if k + 1 == samples:
                break
            for t in range(tyres):
                w_next[t] = deflection[k + 1, t] + elevation[k + 1, t]
                w_next[tyres + t] = rate[k + 1, t] + road_rate[k + 1, t]
            for c in range(coordinates):
                f = 0j
                for i in range(inputs):
                    f += start_gain[c, i] * w[i] + end_gain[c, i] * w_next[i]
                z[c] = eigenvalues[c] * z[c] + f
        return z

    @numba.njit(cache=cache, fastmath=fastmath)
    def vehicle_window_real(deflection, rate, elevation, road_rate, z0_real, z0_imag, transition_real,
                            transition_imag, gains, output_real, output_imag, direct, static, loads):
        """The same in real arithmetic: gains (2c, 2m) map [w_k, w_k+1] to [Re f; Im f], coordinates innermost."""
        samples, tyres = deflection.shape
        coordinates = z0_real.size
        inputs = 2 * tyres
        both = np.empty(2 * inputs)
        forcing = np.empty(2 * coordinates)
        zr = z0_real.copy()
        zi = z0_imag.copy()
        for t in range(tyres):
            both[inputs + t] = deflection[0, t] + elevation[0, t]
            both[inputs + tyres + t] = rate[0, t] + road_rate[0, t]
        for k in range(samples):
            for i in range(inputs):
                both[i] = both[inputs + i]
            for t in range(tyres):
                total = static[t]
                for c in range(coordinates):
                    total += output_real[t, c] * zr[c] - output_imag[t, c] * zi[c]
                for i in range(inputs):
                    total += direct[t, i] * both[i]
                loads[k, t] = -total
            if k + 1 == samples:
                break
            for t in range(tyres):
                both[inputs + t] = deflection[k + 1, t] + elevation[k + 1, t]
                both[inputs + tyres + t] = rate[k + 1, t] + road_rate[k + 1, t]
            forcing[:] = 0.0
            for i in range(2 * inputs):
                value = both[i]
                for r in range(2 * coordinates):
                    forcing[r] += gains[i, r] * value
            for c in range(coordinates):
                real = transition_real[c] * zr[c] - transition_imag[c] * zi[c] + forcing[c]
                zi[c] = transition_real[c] * zi[c] + transition_imag[c] * zr[c] + forcing[coordinates + c]
                zr[c] = real

    return bridge_window, vehicle_window, vehicle_window_real


def real_vehicle_inputs(arguments):
    """The real-arithmetic loop's arguments from the complex one's."""
    deflection, rate, elevation, road_rate, z0, eigenvalues, start_gain, end_gain, output, direct, static, _ = \
        arguments
    gains = np.vstack([np.hstack([start_gain.real.T, start_gain.imag.T]),
                       np.hstack([end_gain.real.T, end_gain.imag.T])])
    return [deflection, rate, elevation, road_rate, z0.real.copy(), z0.imag.copy(), eigenvalues.real.copy(),
            eigenvalues.imag.copy(), np.ascontiguousarray(gains), np.ascontiguousarray(output.real),
            np.ascontiguousarray(output.imag), direct, static, np.empty(deflection.shape)]


def bridge_inputs(half, tyre_x, speeds, loads, start):
    """The fused bridge loop's arguments: shapes as (samples, modes) per tyre, oscillator coefficients, y_-2/-1."""
    shapes = half.tyre_shapes(tyre_x, start)
    oscillators = half.system.oscillators
    modes, samples = oscillators.mode_count, loads.shape[1]
    longest = max(stop - first for first, stop in shapes.ranges)
    values = np.zeros((len(shapes.ranges), longest, modes))
    slopes = np.zeros_like(values)
    for tyre, ((first, stop), value, slope) in enumerate(zip(shapes.ranges, shapes.values, shapes.slopes)):
        values[tyre, : stop - first] = value[0].T
        slopes[tyre, : stop - first] = slope[0].T
    first = np.array([first for first, _ in shapes.ranges])
    count = np.array([stop - first for first, stop in shapes.ranges])
    forces0 = sum(value[0][:, 0] * loads[0, 0, tyre] for tyre, ((f, s), value) in
                  enumerate(zip(shapes.ranges, shapes.values)) if f == 0 and s > 0) + np.zeros(modes)
    state = np.zeros((1, 2 * modes))
    history = (oscillators.to_modal(state)[0] - oscillators.end_gain[:, 0] * forces0) / oscillators._history_gain
    before_last = history.imag / oscillators.transition.imag
    last = history.real + oscillators.transition.real * before_last
    speed = np.broadcast_to(speeds[0], (samples, loads.shape[2])).copy()
    outputs = [np.empty((samples, modes)), np.empty((samples, modes)), np.empty((samples, loads.shape[2])),
               np.empty((samples, loads.shape[2]))]
    return [values, slopes, first, count, np.ascontiguousarray(loads[0]), speed, oscillators._pole_sum,
            oscillators._pole_product, np.ascontiguousarray(oscillators._displacement_taps[:, :, 0]),
            np.ascontiguousarray(oscillators._velocity_taps[:, :, 0]), before_last, last, *outputs]


def vehicle_inputs(half, start, deflection, rate, state):
    integrator = half.integrator
    eigenvalues, output, inverse, gains = integrator._discrete._modal
    count = eigenvalues.size
    stop = start + deflection.shape[1]
    start_gain = gains[:count] + 1j * gains[count : 2 * count]
    end_gain = gains[2 * count : 3 * count] + 1j * gains[3 * count :]
    z0 = (state @ inverse.T)[0]
    return [np.ascontiguousarray(deflection[0]), np.ascontiguousarray(rate[0]),
            np.ascontiguousarray(half.road_elevation_m[0, start:stop]),
            np.ascontiguousarray(half.road_rate_m_s[0, start:stop]), z0, eigenvalues, start_gain, end_gain,
            integrator.c @ output, integrator.d, integrator.vehicle.static_tyre_loads_n,
            np.empty(deflection.shape[1:])]


def relative(a, b):
    return float(np.abs(a - b).max() / np.abs(b).max())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--modal-basis", default="paper", choices=("paper", "converged"))
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--fastmath", action="store_true", help="let LLVM reassociate (no longer bit for bit)")
    parser.add_argument("--cache", action="store_true", help="numba's on-disk cache (set NUMBA_CACHE_DIR)")
    arguments = parser.parse_args()
    started = time.perf_counter()
    import_seconds = float(subprocess.run(
        [sys.executable, "-c", "import time; t = time.perf_counter(); import numba; print(time.perf_counter() - t)"],
        capture_output=True, text=True, check=True).stdout)
    import numba

    limit = threadpool_limits(limits=1, user_api="blas")  # noqa: F841
    data = yaml.safe_load(SCENARIO.read_text())
    data["bridge"]["modal_basis"] = arguments.modal_basis
    path = Path("/tmp") / f"fused_probe_{arguments.modal_basis}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    model = build_crossing_model(load_scenario(path))
    (bridge_half, bridge_args), (vehicle_half, vehicle_args) = capture(model)
    bridge_window, vehicle_window, vehicle_window_real = kernels(numba, arguments.cache, arguments.fastmath)
    b_in = bridge_inputs(bridge_half, *bridge_args)
    v_in = vehicle_inputs(vehicle_half, *vehicle_args)
    v_real = real_vehicle_inputs(v_in)
    begin = time.perf_counter()
    bridge_window(*b_in)
    vehicle_window(*v_in)
    vehicle_window_real(*v_real)
    compile_seconds = time.perf_counter() - begin
    zero = np.zeros((1, 2 * bridge_half.mode_count))
    tyre_x, speeds, loads, start = bridge_args
    reference = bridge_half.solve(tyre_x, speeds, loads, start, initial_state=zero)
    v_start, deflection, rate, state = vehicle_args
    v_reference = vehicle_half.solve(v_start, deflection, rate, initial_state=state)
    print(f"numba {numba.__version__} (fastmath {arguments.fastmath}, cache {arguments.cache}): import "
          f"{import_seconds:.2f} s (own process), first calls (compile or cache load) {compile_seconds:.2f} s; "
          f"{bridge_half.mode_count} modes, window {loads.shape[1]} samples")
    differences = [("bridge deflection", b_in[14], reference.deflection_m[0]),
                   ("rate", b_in[15], reference.deflection_rate_m_s[0]),
                   ("T", b_in[12].T, reference.modal_displacement[0]),
                   ("T'", b_in[13].T, reference.modal_velocity[0]),
                   ("vehicle loads", v_in[-1], v_reference.tyre_loads_n[0]),
                   ("vehicle loads (real loop)", v_real[-1], v_reference.tyre_loads_n[0])]
    print("fused against numpy (max |difference| / max |numpy|): " +
          ", ".join(f"{name} {relative(fused, numpy):.1e}" for name, fused, numpy in differences))
    runs = {"bridge numpy": lambda: bridge_half.solve(tyre_x, speeds, loads, start, initial_state=zero),
            "bridge fused": lambda: bridge_window(*b_in),
            "vehicle numpy": lambda: vehicle_half.solve(v_start, deflection, rate, initial_state=state).tyre_loads_n,
            "vehicle fused": lambda: vehicle_window(*v_in),
            "vehicle real": lambda: vehicle_window_real(*v_real)}
    times = {name: [] for name in runs}
    for index in range(arguments.rounds):
        names = list(runs) if index % 2 == 0 else list(runs)[::-1]
        for name in names:
            times[name].append(median_seconds(runs[name], 3, warm_up=False))
    for name in ("bridge fused", "vehicle fused", "vehicle real"):
        numpy_s, fused_s = times[name.split()[0] + " numpy"], times[name]
        ratios = sorted(a / b for a, b in zip(numpy_s, fused_s))
        print(f"{name}, one iteration: numpy {1e3 * statistics.median(numpy_s):.2f} ms, fused "
              f"{1e3 * statistics.median(fused_s):.2f} ms, numpy / fused {statistics.median(ratios):.1f}x "
              f"({ratios[0]:.1f}-{ratios[-1]:.1f}; medians of {arguments.rounds} alternating rounds of medians of "
              f"3); fastest {1e3 * min(numpy_s):.2f} / {1e3 * min(fused_s):.2f} ms = "
              f"{min(numpy_s) / min(fused_s):.1f}x")
    print(f"total {time.perf_counter() - started:.1f} s")


if __name__ == "__main__":
    main()
