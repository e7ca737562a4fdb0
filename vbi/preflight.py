"""One validation path for every command: what the model and the size of the work allow, checked before any work.

:func:`checked_crossing_model` builds a scenario's crossing model (modal model, vehicle, sensor shapes, static
envelope) after :func:`check_crossing_size` has estimated the memory and the road of the slowest crossing, and
reports every failure as a :class:`ScenarioError` naming the file and the field. ``vbi modes``, ``simulate``,
``campaign`` and ``run`` call it, so the same bad scenario gets the same line from each.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from vbi_common.bridge_schema import Temperature
from vbi_common.choices import BRIDGE_MODEL, INTEGRATION_METHOD
from vbi_common.crossing import crossing_step_count
from vbi_common.errors import InputError, ScenarioError
from vbi_common.scenario import Scenario, with_overrides

#: Memory of a coupled crossing per solver step: a fixed part, per mode, per point (tracemalloc's peaks times 1.5
#: for what it does not see; bench/README.md, "Memory of a crossing").
BYTES_PER_STEP = 1800
BYTES_PER_MODE_STEP = 180
BYTES_PER_POINT_STEP = 72
#: Memory of the approach run-in per step (vehicle states, road under the tyres).
BYTES_PER_APPROACH_STEP = 400
#: Most road stations a crossing may generate (2**24: 0.27 GB per track for the FFT of eq 18).
MAX_ROAD_STATIONS = 2**24


def memory_limit_bytes() -> int:
    """Half of this machine's physical memory: what one crossing may take."""
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2


@dataclass(frozen=True)
class CrossingSize:
    steps: int
    approach_steps: int
    road_stations: int
    memory_bytes: float


def crossing_size(scenario: Scenario, speed_m_s: float, tyre_x_offsets_m: np.ndarray) -> CrossingSize:
    """Steps, approach steps, road stations and estimated memory of one crossing at ``speed_m_s``."""
    offsets = np.asarray(tyre_x_offsets_m, dtype=float)
    dt = scenario.solver.time_step_s
    steps = crossing_step_count(scenario, speed_m_s, offsets)
    approach = scenario.crossing.approach_length_m
    approach_steps = int(np.ceil(approach / (speed_m_s * dt)))
    modes = scenario.bridge.modal_basis.modes
    points = len(scenario.sensor_points)
    per_step = BYTES_PER_STEP + BYTES_PER_MODE_STEP * modes + BYTES_PER_POINT_STEP * points
    road_length = approach + scenario.bridge.length_m + 2 * (offsets.max() - offsets.min()) + \
        speed_m_s * scenario.crossing.free_vibration_tail_s
    stations = 0 if scenario.road.surface == "csv" else int(road_length / scenario.road.sample_spacing_m) + 1
    return CrossingSize(steps, approach_steps, stations,
                        float(steps) * per_step + float(approach_steps) * BYTES_PER_APPROACH_STEP)


#: The fields a crossing's size grows with, and the value the paper uses for each (to name the one to blame).
_SIZE_FIELDS = {
    "bridge.span_lengths_m": ("bridge", "span_lengths_m", [26.4, 26.4, 26.4]),
    "solver.time_step_s": ("solver", "time_step_s", 0.001),
    "crossing.free_vibration_tail_s": ("crossing", "free_vibration_tail_s", 1.0),
    "crossing.approach_length_m": ("crossing", "approach_length_m", 0.0),
    "road.sample_spacing_m": ("road", "sample_spacing_m", 0.02),
    "bridge.modal_basis.modes": ("bridge.modal_basis", "modes", 13),
}


def _culprit(scenario: Scenario, speed_m_s: float, offsets, speed_option: str, measure) -> str:
    """The field (or the speed option, if slower than the paper's 20 m/s) whose paper value shrinks ``measure``
    the most."""
    best, best_value = speed_option, measure(scenario, max(speed_m_s, 20.0))
    if speed_m_s >= 20.0:
        best_value = np.inf
    for name, (section, key, paper) in _SIZE_FIELDS.items():
        try:
            reset = with_overrides(scenario, **{section: {key: paper}})
        except ScenarioError:
            continue
        value = measure(reset, speed_m_s)
        if value < best_value:
            best, best_value = name, value
    return best


def _field_value(scenario: Scenario, name: str):
    target = scenario
    for part in name.split("."):
        target = getattr(target, part)
    return target


def check_crossing_size(scenario: Scenario, speeds_m_s, tyre_x_offsets_m, source: str,
                        speed_option: str = "--speed-m-s") -> CrossingSize:
    """Refuse a crossing whose estimated memory exceeds :func:`memory_limit_bytes` or whose road exceeds
    :data:`MAX_ROAD_STATIONS`, naming the field most to blame (or the speed), the estimate and the limit."""
    slowest = float(np.min(speeds_m_s))
    size = crossing_size(scenario, slowest, tyre_x_offsets_m)
    limit = memory_limit_bytes()

    def blame(measure) -> str:
        name = _culprit(scenario, slowest, tyre_x_offsets_m, speed_option, measure)
        if name == speed_option:
            return f"{speed_option} = {slowest:g}"
        value = _field_value(scenario, name)
        shown = f"{value:g}" if isinstance(value, (int, float)) else str(value)
        return f"{source}: {name} = {shown}"

    if size.memory_bytes > limit:
        where = blame(lambda s, v: crossing_size(s, v, tyre_x_offsets_m).memory_bytes)
        raise ScenarioError(
            f"{where}: a crossing at {slowest:g} m/s takes {size.steps + size.approach_steps:,} steps and about "
            f"{size.memory_bytes / 1e9:.3g} GB, more than the {limit / 1e9:.3g} GB allowed (half this machine's "
            "memory)")
    if size.road_stations > MAX_ROAD_STATIONS:
        where = blame(lambda s, v: crossing_size(s, v, tyre_x_offsets_m).road_stations)
        raise ScenarioError(
            f"{where}: the crossing's road needs {size.road_stations:,} stations, more than the "
            f"{MAX_ROAD_STATIONS:,} allowed")
    return size


def check_traffic_size(scenario: Scenario, vehicles, source: str) -> CrossingSize:
    """The size check of a traffic event: its steps (first entry to last exit plus the tail), the approach
    run-in of the slowest vehicle and the road over every vehicle's stretch, each against its limit."""
    from vbi_common.crossing import plan_traffic, vehicle_motion
    from vehicle_sim.crossing import road_extent_m

    motions = [vehicle_motion(scenario, entry, vehicle.tyre_x_offsets_m, vehicle.tyre_y_offsets_m)
               for entry, vehicle in zip(scenario.traffic, vehicles)]
    plan = plan_traffic(scenario, motions)
    dt = scenario.solver.time_step_s
    approach = max(motion.approach_steps(plan.start_time_s, dt) for motion in motions)
    per_step = BYTES_PER_STEP + BYTES_PER_MODE_STEP * scenario.bridge.modal_basis.modes + \
        BYTES_PER_POINT_STEP * len(scenario.sensor_points)
    tyres = sum(motion.tyre_x_offsets_m.size for motion in motions)
    memory = float(plan.step_count) * per_step * max(1.0, tyres / 4) + float(approach) * BYTES_PER_APPROACH_STEP
    start, end = road_extent_m(plan)
    lines = np.unique(plan.tyre_y_m).size
    stations = 0 if scenario.road.surface == "csv" else int((end - start) / scenario.road.sample_spacing_m) + 1
    size = CrossingSize(plan.step_count, approach, stations * lines, memory)
    limit = memory_limit_bytes()
    if size.memory_bytes > limit:
        raise ScenarioError(
            f"{source}: traffic: the event takes {size.steps + approach:,} steps and about "
            f"{size.memory_bytes / 1e9:.3g} GB, more than the {limit / 1e9:.3g} GB allowed (half this machine's "
            "memory); shorten the entry times, raise the slowest speed or solver.time_step_s")
    if size.road_stations > MAX_ROAD_STATIONS:
        raise ScenarioError(
            f"{source}: traffic: the event's road needs {stations:,} stations on each of {lines} wheel lines, more "
            f"than the {MAX_ROAD_STATIONS:,} allowed in all")
    return size


@dataclass(frozen=True)
class StaticDeflection:
    """The deck's largest static deflection relative to its span (downwards, m): under its own weight plus the
    worst position of the heaviest-deflecting vehicle, at the grid point (x, y) of span ``span_m``."""

    deflection_m: float
    own_weight_m: float
    vehicle_m: float
    x_m: float
    y_m: float
    span_m: float

    @property
    def span_over_deflection(self) -> float:
        return self.span_m / self.deflection_m if self.deflection_m > 0 else np.inf


def static_deflection(modal_model, bridge, vehicles=(), tyre_y_m=()) -> StaticDeflection:
    """The largest static deflection over span (downwards) on a grid of the deck (39 points inside every span,
    11 across and every tyre line): w = sum_k Phi_k F_k / omega_k^2 (eq 2 at rest) with F_k the deck's own weight
    (m g, :func:`bridge_sim.modal.uniform_load_modal_forces`) plus, of the ``vehicles`` (each on its tyre lines
    ``tyre_y_m``, in order) moved alone across the deck in steps of a 40th of the shortest span, the largest."""
    from bridge_sim.modal import uniform_load_modal_forces
    from bridge_sim.response import static_deflection_history
    from vbi_common.constants import GRAVITY_M_S2

    supports = np.asarray(bridge.support_positions_m)
    spans = np.diff(supports)
    inside = np.linspace(0.0, 1.0, 41)[1:-1]
    x = (supports[:-1, None] + spans[:, None] * inside[None, :]).ravel()
    span_of_x = np.repeat(spans, inside.size)
    lines = np.unique(np.concatenate([np.linspace(0.0, bridge.width_m, 11), np.asarray(tyre_y_m, dtype=float)]))
    grid_x, grid_y = np.meshgrid(x, lines, indexing="ij")
    shapes = modal_model.shapes(grid_x.ravel(), grid_y.ravel())
    omega2 = modal_model.angular_frequencies_rad_s**2
    own = -(shapes @ (uniform_load_modal_forces(modal_model, bridge.mass_per_area_kg_m2 * GRAVITY_M_S2) / omega2))
    traffic = np.zeros_like(own)
    start = 0
    for vehicle in vehicles:
        offsets = np.asarray(vehicle.tyre_x_offsets_m, dtype=float)
        tyre_y = np.asarray(tyre_y_m[start:start + offsets.size], dtype=float)
        start += offsets.size
        reference = np.arange(-offsets.max(), bridge.length_m - offsets.min() + spans.min() / 40, spans.min() / 40)
        history = static_deflection_history(modal_model, shapes, reference[:, None] + offsets[None, :], tyre_y,
                                            vehicle.static_tyre_loads_n)
        traffic = np.maximum(traffic, np.max(-history, axis=0))
    total = own + traffic
    span = np.repeat(span_of_x, lines.size)
    worst = int(np.argmax(total / span))
    return StaticDeflection(float(total[worst]), float(own[worst]), float(traffic[worst]), float(grid_x.ravel()[worst]),
                            float(grid_y.ravel()[worst]), float(span[worst]))


def _softest_region(bridge, x_m: float, y_m: float) -> int:
    """The damage region of the lowest factor covering (x, y), else of the lowest factor on the deck."""
    regions = bridge.damage
    covering = [i for i, r in enumerate(regions) if r.x_m[0] <= x_m <= r.x_m[1] and r.y_m[0] <= y_m <= r.y_m[1]]
    return min(covering or range(len(regions)), key=lambda index: regions[index].stiffness_factor)


def check_linear_validity(scenario: Scenario, modal_model, source: str, bridge_model: str = BRIDGE_MODEL.default,
                          vehicles=(), tyre_y_m=()) -> StaticDeflection:
    """Refuse a state the linear model cannot stand behind (docs/validity.md): the deck's static deflection under
    its own weight and the vehicles' (:func:`static_deflection`) beyond span / MIN_SPAN_OVER_DEFLECTION. The line
    names what makes it so: the temperature (exactly, as E scales every deflection), else a damage region (when the
    undamaged deck at the reference temperature is within the bound), else the deck's and vehicles' own data."""
    from bridge_sim.modal import MIN_SPAN_OVER_DEFLECTION, bridge_modal_model

    bridge = scenario.bridge
    found = static_deflection(modal_model, bridge, vehicles, tyre_y_m)
    allowed_m = found.span_m / MIN_SPAN_OVER_DEFLECTION
    if found.deflection_m <= allowed_m:
        return found
    parts = (f" (own weight {found.own_weight_m:.3g} m, vehicle {found.vehicle_m:.3g} m)" if len(vehicles) else
             " under its own weight")
    where = (f"the deck's static deflection is {found.deflection_m:.3g} m{parts} at x = {found.x_m:.4g} m, "
             f"y = {found.y_m:.4g} m: span/"
             f"{found.span_over_deflection:.3g} of its {found.span_m:g} m span, beyond the span/"
             f"{MIN_SPAN_OVER_DEFLECTION:g} the linear model stands behind (docs/validity.md)")
    temperature = bridge.temperature
    factor = temperature.modulus_factor
    if factor < 1.0 and found.deflection_m * factor <= allowed_m:
        needed = found.deflection_m * factor / allowed_m
        change = temperature.deck_c - temperature.reference_c
        bound = (needed - 1.0) / change
        raise ScenarioError(
            f"{source}: bridge.temperature.modulus_coefficient_per_c = {temperature.modulus_coefficient_per_c:g} at "
            f"deck_c = {temperature.deck_c:g} (E times {factor:.3g}): {where}; at this temperature it must be "
            f"{'at least' if change > 0 else 'at most'} {bound:.4g} (E times at least {needed:.3g})")
    if bridge.damage:
        undamaged = bridge.model_copy(update={"damage": [], "temperature": Temperature()})
        healthy = static_deflection(bridge_modal_model(undamaged, bridge_model), undamaged, vehicles, tyre_y_m)
        if healthy.deflection_m <= healthy.span_m / MIN_SPAN_OVER_DEFLECTION:
            index = _softest_region(bridge, found.x_m, found.y_m)
            raise ScenarioError(f"{source}: bridge.damage[{index}].stiffness_factor = "
                                f"{bridge.damage[index].stiffness_factor:g}: {where}")
    if found.vehicle_m > found.own_weight_m:
        blame = "vehicle: its weight" if scenario.traffic is None else "traffic: a vehicle's weight"
    else:
        material = "youngs_modulus_pa" if bridge.orthotropy is None else "orthotropy"
        blame = f"bridge.{material}, thickness_m and mass_per_area_kg_m2"
    raise ScenarioError(f"{source}: {blame}: {where}")


def check_damage_resolution(bridge, source: str) -> None:
    """Refuse a damage cell softer than :data:`bridge_sim.damage.MIN_STIFFNESS_CONTRAST` times the deck's stiffest
    part (docs/validity.md), naming the region, or the overlapping regions, that make it."""
    from bridge_sim.damage import MIN_STIFFNESS_CONTRAST, softest_cell

    softest = softest_cell(bridge)
    if softest is not None and softest[1] < MIN_STIFFNESS_CONTRAST:
        raise ScenarioError(
            f"{source}: {softest[2]}: {softest[1]:.3g} times the stiffness of the deck's stiffest part; the Ritz "
            f"bases (eq 12, the beam's) follow a contrast down to {MIN_STIFFNESS_CONTRAST:g} (docs/validity.md): a "
            f"cell's factor must be at least {MIN_STIFFNESS_CONTRAST:g} times the highest")


def _model_error(error: Exception, source: str) -> ScenarioError:
    message = str(error).strip() or type(error).__name__
    return ScenarioError(message if message.startswith(source) else f"{source}: {message}")


def checked_modal_model(scenario: Scenario, source: str, bridge_model: str = BRIDGE_MODEL.default):
    """The deck's modal model, any failure of it a ScenarioError naming the file."""
    from bridge_sim.modal import bridge_modal_model

    check_damage_resolution(scenario.bridge, source)
    try:
        model = bridge_modal_model(scenario.bridge, bridge_model)
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as error:
        raise _model_error(error, source) from None
    check_linear_validity(scenario, model, source, bridge_model)
    return model


def checked_crossing_model(scenario: Scenario, source: str, speeds_m_s, bridge_model: str = BRIDGE_MODEL.default,
                           damping_scale: float = 1.0, integration_method: str = INTEGRATION_METHOD.default,
                           speed_option: str = "--speed-m-s"):
    """:func:`vbi.coupling.build_crossing_model` after the size check of the slowest of ``speeds_m_s``; every
    failure (sizes, the time step against the modes, a singular model) a ScenarioError naming the file."""
    from vbi.coupling import build_crossing_model
    from vehicle_sim.models import vehicle_from_config

    check_damage_resolution(scenario.bridge, source)
    try:
        vehicles = [vehicle_from_config(entry.vehicle, damping_scale) for entry in scenario.vehicles(1.0)]
    except ValueError as error:
        raise _model_error(error, source) from None
    if scenario.traffic is None:
        check_crossing_size(scenario, speeds_m_s, vehicles[0].tyre_x_offsets_m, source, speed_option)
    else:
        check_traffic_size(scenario, vehicles, source)
    try:
        model = build_crossing_model(scenario, bridge_model, damping_scale, integration_method)
    except ScenarioError:
        raise
    except (InputError, ValueError, ArithmeticError, np.linalg.LinAlgError) as error:
        raise _model_error(error, source) from None
    check_linear_validity(scenario, model.modal_model, source, bridge_model, model.vehicles, model.tyre_y_m)
    return model
