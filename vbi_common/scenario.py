"""The scenario: one typed, validated description of a vehicle–bridge run.

Every parameter of the model (paper §3.1 and Appendix A) is read from a YAML scenario file through
:func:`load_scenario`; the physics core, the ROS nodes and the CLI all take a :class:`Scenario`.
Bad input raises :class:`ScenarioError` with one line naming the file, the field and what is allowed.

Coordinates: x along the bridge (0 at the first simply supported end, +x the travel direction), y across
it (0 at the right border seen by a vehicle driving in +x), z up. Deflections are positive upwards (§2.1).
"""

from __future__ import annotations

import hashlib
import os
import re
import stat
from pathlib import Path
from typing import Annotated, Literal

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from vbi_common.choices import DAMPING_KIND, ROAD_CLASS
from vbi_common.errors import ScenarioError
from vbi_common.scenario_limits import (
    MAX_DAMAGE_REGIONS,
    MAX_ENTRY_TIME_S,
    MAX_LINEAR_DOFS,
    MAX_LONGITUDINAL_TERMS,
    MAX_NOISE,
    MAX_SEED,
    MAX_SPEED_M_S,
    MAX_TRAFFIC_VEHICLES,
    MAX_TRANSVERSE_TERMS,
    MIN_SPEED_M_S,
)

PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegativeFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]

#: The name of a scenario's single ``vehicle:`` (its streams are under /vehicle/NAME/...).
SINGLE_VEHICLE_NAME = "vehicle"
#: A token of a ROS 2 topic name as rmw_validate_full_topic_name accepts it (letters, digits and _, not starting with a
#: digit), lower-case here, as the scenario's names are.
ROS_NAME_TOKEN = re.compile(r"^[a-z_][a-z0-9_]*$")


class _Strict(BaseModel):
    """Base: unknown keys are errors, numbers must be numbers (no '1.0' strings)."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class ModalBasis(_Strict):
    """Rayleigh–Ritz basis sizes of eq 12 and the number of modes kept in eq 2."""

    longitudinal_terms: int = Field(9, ge=1, le=MAX_LONGITUDINAL_TERMS)
    transverse_terms: int = Field(5, ge=1, le=MAX_TRANSVERSE_TERMS)
    modes: int = Field(13, ge=1)

    @model_validator(mode="after")
    def _modes_fit_basis(self) -> ModalBasis:
        size = self.longitudinal_terms * self.transverse_terms
        if self.modes > size:
            raise ValueError(
                f"modes must be at most longitudinal_terms x transverse_terms = {size}, got {self.modes}"
            )
        return self


#: Named bases: the paper's (9 x 5 terms, 13 modes: its tables), and the smallest found to bring the point
#: deflections under the paper's vehicle moving at 20 m/s within 0.5 % of a converged thin-plate solution
#: (bench/convergence_study.py; docs/validation.md, "Basis and modes").
MODAL_BASIS_PRESETS = {
    "paper": {"longitudinal_terms": 9, "transverse_terms": 5, "modes": 13},
    "converged": {"longitudinal_terms": 25, "transverse_terms": 17, "modes": 100},
}


_RAYLEIGH, _EXPLICIT, _MODAL = DAMPING_KIND.choices


class RayleighDamping(_Strict):
    """Proportional damping (eqs 4–5) fitted to the ratios of two modes (1-based)."""

    kind: Literal[_RAYLEIGH] = _RAYLEIGH
    mode_a: int = Field(1, ge=1)
    ratio_a: float = Field(0.02, ge=0, lt=1)
    mode_b: int = Field(2, ge=1)
    ratio_b: float = Field(0.02, ge=0, lt=1)

    @model_validator(mode="after")
    def _distinct_modes(self) -> RayleighDamping:
        if self.mode_a == self.mode_b:
            raise ValueError("mode_a and mode_b must differ")
        return self


class ExplicitDamping(_Strict):
    """Modal damping ratios given mode by mode (eq 3, third relation)."""

    kind: Literal[_EXPLICIT]
    ratios: list[Annotated[float, Field(ge=0, lt=1)]] = Field(min_length=1)


class ModalDamping(_Strict):
    """Modal damping (eq 3, third relation) without eq 5: ``ratio`` on every mode, ``ratios`` on modes 1, 2, ...
    in the order of the state's frequencies (the modes beyond the list at ``ratio``). Recommended with the
    ``converged`` basis, where eq 5 fitted to modes 1-2 grows with the frequency towards 1 at its
    high modes."""

    kind: Literal[_MODAL]
    ratio: float | None = Field(None, ge=0, lt=1, allow_inf_nan=False)
    ratios: list[Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False)]] | None = Field(None, min_length=1)

    @model_validator(mode="after")
    def _given(self) -> ModalDamping:
        if self.ratio is None and self.ratios is None:
            raise ValueError("give ratio (every mode), ratios (mode by mode), or both (ratio beyond the list)")
        return self

    def mode_ratios(self, count: int) -> list[float]:
        """zeta_k of modes 1..count."""
        listed = list(self.ratios or [])[:count]
        return listed + [self.ratio] * (count - len(listed))


#: The deck's damping: one of the kinds above, chosen by ``kind``.
Damping = Annotated[RayleighDamping | ExplicitDamping | ModalDamping, Field(discriminator="kind")]


class DamageRegion(_Strict):
    """A rectangle of the deck whose flexural rigidity D (i.e. E) is multiplied by ``stiffness_factor`` (mass
    unchanged): x along the deck from the first end support, y across it from the right border (y = 0)."""

    x_m: list[FiniteFloat] = Field(min_length=2, max_length=2)
    y_m: list[FiniteFloat] = Field(min_length=2, max_length=2)
    stiffness_factor: float = Field(gt=0, le=1, allow_inf_nan=False)

    @model_validator(mode="after")
    def _ordered(self) -> DamageRegion:
        for name, (low, high) in (("x_m", self.x_m), ("y_m", self.y_m)):
            if not low < high:
                raise ValueError(f"{name} must be [low, high] with low < high, got [{low:g}, {high:g}]")
        return self


class Temperature(_Strict):
    """A uniform deck temperature: E(T) = E (1 + modulus_coefficient_per_c (deck_c - reference_c)); the default
    coefficient 0 changes nothing."""

    reference_c: float = Field(20.0, ge=-100.0, le=100.0, allow_inf_nan=False)
    deck_c: float = Field(20.0, ge=-100.0, le=100.0, allow_inf_nan=False)
    modulus_coefficient_per_c: float = Field(0.0, ge=-0.05, le=0.05, allow_inf_nan=False)

    @property
    def modulus_factor(self) -> float:
        """E(T) / E."""
        return 1.0 + self.modulus_coefficient_per_c * (self.deck_c - self.reference_c)

    @model_validator(mode="after")
    def _positive_modulus(self) -> Temperature:
        if self.modulus_factor <= 0.0:
            raise ValueError(f"1 + modulus_coefficient_per_c (deck_c - reference_c) must be positive, got "
                             f"{self.modulus_factor:g}")
        return self


class Bridge(_Strict):
    """N-span continuous isotropic Kirchhoff plate (§2.2, Figure 2; data of §3.1), in a state: regions of reduced
    stiffness (``damage``, overlapping rectangles multiply) and a uniform temperature."""

    span_lengths_m: list[PositiveFloat] = Field(min_length=1, max_length=20)
    width_m: PositiveFloat
    thickness_m: PositiveFloat
    youngs_modulus_pa: PositiveFloat
    poisson_ratio: float = Field(gt=-1.0, lt=0.5, allow_inf_nan=False)
    mass_per_area_kg_m2: PositiveFloat
    modal_basis: ModalBasis = ModalBasis()
    damping: Damping = RayleighDamping()
    damage: list[DamageRegion] = Field(default_factory=list, max_length=MAX_DAMAGE_REGIONS)
    temperature: Temperature = Temperature()

    @property
    def length_m(self) -> float:
        return float(sum(self.span_lengths_m))

    @property
    def support_positions_m(self) -> list[float]:
        """x of every line support, both simply supported ends included."""
        positions = [0.0]
        for span in self.span_lengths_m:
            positions.append(positions[-1] + span)
        return positions

    @property
    def flexural_rigidity_n_m(self) -> float:
        """Plate flexural stiffness D = E h^3 / 12(1 - nu^2) (eq 9)."""
        return self.youngs_modulus_pa * self.thickness_m**3 / (12.0 * (1.0 - self.poisson_ratio**2))

    @field_validator("modal_basis", mode="before")
    @classmethod
    def _named_basis(cls, value):
        if isinstance(value, str):
            if value not in MODAL_BASIS_PRESETS:
                raise ValueError(f"a named basis must be one of {', '.join(MODAL_BASIS_PRESETS)}, or a mapping of "
                                 f"longitudinal_terms, transverse_terms and modes; got {value!r}")
            return MODAL_BASIS_PRESETS[value]
        return value

    @model_validator(mode="after")
    def _damage_on_deck(self) -> Bridge:
        length, width = self.length_m, self.width_m
        for index, region in enumerate(self.damage):
            for name, (low, high), limit in (("x_m", region.x_m, length), ("y_m", region.y_m, width)):
                if low < 0.0 or high > limit * (1 + 1e-12):
                    raise ValueError(f"damage[{index}].{name} must lie in [0, {limit:g}] m, got [{low:g}, {high:g}]")
        return self

    @model_validator(mode="after")
    def _damping_covers_modes(self) -> Bridge:
        modes = self.modal_basis.modes
        if isinstance(self.damping, ExplicitDamping) and len(self.damping.ratios) < modes:
            raise ValueError(f"damping.ratios needs at least modal_basis.modes = {modes} entries")
        damping = self.damping
        if isinstance(damping, ModalDamping) and damping.ratio is None and len(damping.ratios) < modes:
            raise ValueError(f"damping.ratios needs at least modal_basis.modes = {modes} entries, or damping.ratio "
                             f"for the modes beyond its {len(damping.ratios)}")
        if isinstance(self.damping, RayleighDamping):
            highest = max(self.damping.mode_a, self.damping.mode_b)
            if highest > modes:
                raise ValueError(f"damping modes must be at most modal_basis.modes = {modes}")
        return self


class SevenDofVehicle(_Strict):
    """The seven-DOF vehicle of Figure 3, named as in Appendix A.

    The reading that reproduces Table 2: a1, a2 are the front and rear axle distances from the body's centre
    of gravity; d is the trackwidth (lateral distance between left and right tyres) and s the lateral distance
    between left and right suspensions; k1, c1 (k2, c2) are the stiffness and damping of EACH front (rear)
    tyre and ks1, cs1 (ks2, cs2) those of EACH front (rear) suspension, one per side; Jx1, Jx2 are the roll
    inertias of the front and rear axle, Jx and Jy the body's roll and pitch inertias.
    """

    model: Literal["seven_dof"] = "seven_dof"
    a1_m: PositiveFloat
    a2_m: PositiveFloat
    d_m: PositiveFloat
    s_m: PositiveFloat
    ms_kg: PositiveFloat
    m1_kg: PositiveFloat
    m2_kg: PositiveFloat
    jy_kg_m2: PositiveFloat
    jx_kg_m2: PositiveFloat
    jx1_kg_m2: PositiveFloat
    jx2_kg_m2: PositiveFloat
    k1_n_m: PositiveFloat
    k2_n_m: PositiveFloat
    ks1_n_m: PositiveFloat
    ks2_n_m: PositiveFloat
    c1_n_s_m: NonNegativeFloat
    c2_n_s_m: NonNegativeFloat
    cs1_n_s_m: NonNegativeFloat
    cs2_n_s_m: NonNegativeFloat

    @property
    def track_width_m(self) -> float:
        return self.d_m


class SprungMassVehicle(_Strict):
    """A single sprung mass on one spring-dashpot contact (quarter car), for validation."""

    model: Literal["sprung_mass"]
    mass_kg: PositiveFloat
    stiffness_n_m: PositiveFloat
    damping_n_s_m: NonNegativeFloat = 0.0

    @property
    def track_width_m(self) -> float:
        return 0.0


class PointForce(_Strict):
    """One constant vertical force (downwards), placed relative to the vehicle reference point."""

    x_offset_m: FiniteFloat = 0.0
    y_offset_m: FiniteFloat = 0.0
    load_n: PositiveFloat


class ConstantForceVehicle(_Strict):
    """A set of moving constant forces (axle loads, no dynamics)."""

    model: Literal["constant_forces"]
    forces: list[PointForce] = Field(min_length=1)

    @property
    def track_width_m(self) -> float:
        offsets = [force.y_offset_m for force in self.forces]
        return max(offsets) - min(offsets)


_LINEAR_NAME = re.compile(r"[a-z0-9_]+")


def _check_names(names: list[str], what: str) -> list[str]:
    """Names matching [a-z0-9_]+, each once."""
    for name in names:
        if not _LINEAR_NAME.fullmatch(name):
            raise ValueError(f"{what} {name!r} must match [a-z0-9_]+")
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        raise ValueError(f"{what}s must be unique, repeated: {', '.join(repeated)}")
    return names


def _check_matrix(rows: list[list[float]], dof_names: list[str] | None, definite: bool):
    """An n x n symmetric matrix (relative 1e-9), positive definite or semidefinite within round-off."""
    import numpy as np

    if dof_names is None:
        return rows
    n = len(dof_names)
    if len(rows) != n or any(len(row) != n for row in rows):
        shape = f"{len(rows)} rows of {sorted({len(row) for row in rows})} entries"
        raise ValueError(f"must be {n} x {n} (n = len(dof_names)), got {shape}")
    matrix = np.array(rows, dtype=float)
    scale = float(np.max(np.abs(matrix)))
    asymmetry = np.abs(matrix - matrix.T)
    if asymmetry.max() > 1e-9 * scale:
        i, j = np.unravel_index(np.argmax(asymmetry), asymmetry.shape)
        raise ValueError(f"must be symmetric (relative 1e-9): [{i}][{j}] = {matrix[i, j]:g} but [{j}][{i}] = "
                         f"{matrix[j, i]:g}")
    eigenvalues = np.linalg.eigvalsh(0.5 * (matrix + matrix.T))
    largest = max(eigenvalues[-1], 0.0)
    if definite and not eigenvalues[0] > 1e-12 * largest:
        raise ValueError(f"must be positive definite with its smallest eigenvalue above 1e-12 times its largest "
                         f"({largest:g}), i.e. above {1e-12 * largest:.3g}; got {eigenvalues[0]:g}")
    if not definite and eigenvalues[0] < -1e-9 * largest:
        raise ValueError(f"must be positive semidefinite with its smallest eigenvalue at least -1e-9 times its "
                         f"largest ({largest:g}), i.e. at least {-1e-9 * largest:.3g}; got {eigenvalues[0]:g}")
    return rows


class LinearTyre(_Strict):
    """One tyre of a linear vehicle: x_m ahead of and y_m to the left of the vehicle reference point, a spring
    and a dashpot, and the coupling row g_l (the axle point above the tyre moves as g_l . q)."""

    name: str
    x_m: FiniteFloat
    y_m: FiniteFloat
    stiffness_n_m: PositiveFloat
    damping_n_s_m: NonNegativeFloat = 0.0
    coupling: list[FiniteFloat] = Field(min_length=1, max_length=MAX_LINEAR_DOFS)


class LinearVehicleModel(_Strict):
    """Any linear vehicle on tyres (§2.3, §4): M q'' + C q' + K q = tyre forces, q from static equilibrium.

    ``damping_matrix`` and ``stiffness_matrix`` hold the suspension only (the tyres are added from ``tyres``);
    the weight loads the DOFs as -g M r with r = ``gravity_influence`` (1 on vertical translations). SI units.
    """

    model: Literal["linear"]
    name: str | None = Field(None, min_length=1, max_length=100, pattern=r"^[a-z0-9_]+$")
    dof_names: list[str] = Field(min_length=1, max_length=MAX_LINEAR_DOFS)
    mass_matrix: list[list[FiniteFloat]]
    damping_matrix: list[list[FiniteFloat]]
    stiffness_matrix: list[list[FiniteFloat]]
    gravity_influence: list[FiniteFloat]
    tyres: list[LinearTyre] = Field(min_length=1)

    @field_validator("dof_names")
    @classmethod
    def _dof_names(cls, value: list[str]) -> list[str]:
        return _check_names(value, "DOF name")

    @field_validator("mass_matrix")
    @classmethod
    def _mass(cls, value, info):
        return _check_matrix(value, info.data.get("dof_names"), definite=True)

    @field_validator("damping_matrix", "stiffness_matrix")
    @classmethod
    def _suspension(cls, value, info):
        return _check_matrix(value, info.data.get("dof_names"), definite=False)

    @field_validator("gravity_influence")
    @classmethod
    def _gravity(cls, value, info):
        names = info.data.get("dof_names")
        if names is not None and len(value) != len(names):
            raise ValueError(f"must have n = len(dof_names) = {len(names)} entries, got {len(value)}")
        return value

    @field_validator("tyres")
    @classmethod
    def _tyres(cls, value: list[LinearTyre], info) -> list[LinearTyre]:
        _check_names([tyre.name for tyre in value], "tyre name")
        names = info.data.get("dof_names")
        for index, tyre in enumerate(value):
            if names is not None and len(tyre.coupling) != len(names):
                raise ValueError(f"tyres[{index}].coupling must have n = len(dof_names) = {len(names)} entries, got "
                                 f"{len(tyre.coupling)}")
        return value

    @model_validator(mode="after")
    def _stable(self) -> LinearVehicleModel:
        """Statically stable on its tyres: K + sum k_l g_l g_l^T positive definite."""
        import numpy as np

        coupling = np.array([tyre.coupling for tyre in self.tyres])
        stiffness = np.array([tyre.stiffness_n_m for tyre in self.tyres])
        total = np.array(self.stiffness_matrix) + coupling.T @ (stiffness[:, None] * coupling)
        eigenvalues, vectors = np.linalg.eigh(0.5 * (total + total.T))
        if not eigenvalues[0] > 1e-12 * eigenvalues[-1]:
            dof = self.dof_names[int(np.argmax(np.abs(vectors[:, 0])))]
            raise ValueError(f"tyres: the vehicle is not statically stable on its tyres: K + sum k g g^T is not "
                             f"positive definite (smallest eigenvalue {eigenvalues[0]:g}); DOF {dof!r} is held by "
                             "no tyre or spring")
        return self

    @property
    def track_width_m(self) -> float:
        offsets = [tyre.y_m for tyre in self.tyres]
        return max(offsets) - min(offsets)


VehicleConfig = Annotated[
    SevenDofVehicle | SprungMassVehicle | ConstantForceVehicle | LinearVehicleModel, Field(discriminator="model")
]


class TrafficVehicle(_Strict):
    """One vehicle of the traffic: its model, lane, direction, entry time and speed.

    ``lane_offset_m`` is the y of the tyres on the vehicle's y = 0 side (its right side driving in +x, its left
    driving in -x); ``entry_time_s`` is when its first axle reaches its entry end of the deck (x = 0 for +x,
    x = L for -x), on the scenario's time axis."""

    name: str = Field(min_length=1, max_length=64)
    vehicle: VehicleConfig
    lane_offset_m: NonNegativeFloat = 1.0
    direction: Literal["+x", "-x"] = "+x"
    entry_time_s: float = Field(0.0, ge=0.0, le=MAX_ENTRY_TIME_S, allow_inf_nan=False)
    speed_m_s: float = Field(ge=MIN_SPEED_M_S, le=MAX_SPEED_M_S, allow_inf_nan=False)

    @field_validator("name")
    @classmethod
    def _ros_token(cls, value: str) -> str:
        """The name is a token of the vehicle's topics (/vehicle/NAME/..., /vbi/lockstep/NAME/...)."""
        if not ROS_NAME_TOKEN.match(value):
            raise ValueError(f"{value!r} is not a ROS topic token (it names the vehicle's topics): lower-case letters, "
                             "digits and _, starting with a letter or _")
        return value


class Crossing(_Strict):
    """How the vehicle crosses (§3.2): right tyres at a lateral offset from the right border."""

    right_tyre_offset_m: NonNegativeFloat = 1.0
    approach_length_m: NonNegativeFloat = 0.0
    free_vibration_tail_s: NonNegativeFloat = 1.0


class Road(_Strict):
    """Road surface: smooth, Gaussian roughness with the PSD of eq 16, or a measured profile from a CSV file.

    ``roughness_class`` is one of the paper's classes (§2.4: good, ordinary, damaged) or an ISO 8608 class
    A–H; ``roughness_coefficient_m_cycle`` overrides the class's coefficient a of eq 16. The cut-offs default
    to Figure 13 (gamma_0 = 0.015, gamma_J = 10 cycles/m).
    """

    surface: Literal["smooth", "rough", "csv"] = "smooth"
    roughness_class: Literal[ROAD_CLASS.choices] = ROAD_CLASS.default
    roughness_coefficient_m_cycle: PositiveFloat | None = None
    cutoff_low_cycles_m: PositiveFloat = 0.015
    cutoff_high_cycles_m: PositiveFloat = 10.0
    sample_spacing_m: PositiveFloat = 0.02
    seed: int = Field(0, ge=0, le=MAX_SEED)
    profile_csv: str | None = None

    @model_validator(mode="after")
    def _consistent(self) -> Road:
        if self.cutoff_low_cycles_m >= self.cutoff_high_cycles_m:
            raise ValueError(
                "cutoff_low_cycles_m must be below cutoff_high_cycles_m, got "
                f"{self.cutoff_low_cycles_m} >= {self.cutoff_high_cycles_m}"
            )
        nyquist_spacing = 0.5 / self.cutoff_high_cycles_m
        if self.sample_spacing_m > nyquist_spacing * (1 + 1e-12):
            raise ValueError(
                f"sample_spacing_m must be at most 1 / (2 cutoff_high_cycles_m) = {nyquist_spacing:g} m, "
                f"got {self.sample_spacing_m:g}"
            )
        if self.surface == "csv" and not self.profile_csv:
            raise ValueError("surface 'csv' needs profile_csv, the path of a CSV file with x_m,left_m,right_m")
        return self


class SensorPoint(_Strict):
    """A virtual sensor on the deck (vertical displacement, velocity, acceleration)."""

    id: int = Field(ge=1)
    x_m: FiniteFloat
    y_m: FiniteFloat


class NoiseSpec(_Strict):
    """White noise of a virtual sensor: density in units/sqrt(Hz) (sigma = density sqrt(rate / 2)) and a bias, both
    at most 1e3 units (SI: m, m/s, m/s^2), so that every noisy sample stays finite."""

    density: float = Field(0.0, ge=0, le=MAX_NOISE, allow_inf_nan=False)
    bias: float = Field(0.0, ge=-MAX_NOISE, le=MAX_NOISE, allow_inf_nan=False)


class SensorNoise(_Strict):
    """Seeded sensor noise per quantity (the same seed gives the same noise, whatever the window size)."""

    seed: int = Field(0, ge=0, le=MAX_SEED)
    displacement: NoiseSpec = NoiseSpec()
    velocity: NoiseSpec = NoiseSpec()
    acceleration: NoiseSpec = NoiseSpec()


class Sensors(_Strict):
    """Virtual sensor points; by default points 1–9 of Figure 6 (see :func:`default_sensor_points`).

    Samples are taken every ``1 / sample_rate_hz`` from the solver's samples, so the rate must divide the solver
    rate 1 / solver.time_step_s."""

    points: list[SensorPoint] | None = None
    sample_rate_hz: PositiveFloat = 200.0
    noise: SensorNoise | None = None


class Solver(_Strict):
    """Time discretisation and the tolerance of the iterative procedure of Figure 4."""

    time_step_s: PositiveFloat = 0.001
    tolerance: PositiveFloat = 1.0e-6
    max_iterations: int = Field(50, ge=1)
    window_steps: int = Field(0, ge=0)


class Scenario(_Strict):
    """A complete scenario: bridge, vehicle, crossing, road, sensors and solver settings."""

    name: str = Field(min_length=1)
    description: str = ""
    bridge: Bridge
    vehicle: VehicleConfig | None = None
    traffic: list[TrafficVehicle] | None = Field(None, min_length=1, max_length=MAX_TRAFFIC_VEHICLES)
    crossing: Crossing = Crossing()
    road: Road = Road()
    sensors: Sensors = Sensors()
    solver: Solver = Solver()

    @model_validator(mode="after")
    def _points_on_deck(self) -> Scenario:
        length, width = self.bridge.length_m, self.bridge.width_m
        for index, point in enumerate(self.sensors.points or []):
            if not (0.0 <= point.x_m <= length):
                raise ValueError(f"sensors.points[{index}].x_m must be in [0, {length:g}] m, got {point.x_m:g}")
            if not (0.0 <= point.y_m <= width):
                raise ValueError(f"sensors.points[{index}].y_m must be in [0, {width:g}] m, got {point.y_m:g}")
        ratio = 1.0 / (self.solver.time_step_s * self.sensors.sample_rate_hz)
        if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-6 * ratio:
            raise ValueError(
                f"sensors.sample_rate_hz must divide the solver rate 1 / solver.time_step_s = "
                f"{1.0 / self.solver.time_step_s:g} Hz, got {self.sensors.sample_rate_hz:g}"
            )
        ids = [point.id for point in self.sensors.points or []]
        if len(set(ids)) != len(ids):
            raise ValueError("sensors.points ids must be unique")
        if self.vehicle is None and self.traffic is None:
            raise ValueError("vehicle: Field required (one vehicle, its speed from the command line), or traffic: a "
                             "list of vehicles with their speeds")
        if self.vehicle is not None and self.traffic is not None:
            raise ValueError("traffic: give either vehicle (one vehicle) or traffic (a list of vehicles), not both")
        if self.vehicle is not None:
            left_track = self.crossing.right_tyre_offset_m + self.vehicle.track_width_m
            if left_track > width:
                raise ValueError(
                    f"crossing.right_tyre_offset_m + the vehicle's trackwidth = {left_track:g} m puts the left tyres "
                    f"off the deck; must be at most bridge.width_m = {width:g} m"
                )
            return self
        names = [entry.name for entry in self.traffic]
        if len(set(names)) != len(names):
            raise ValueError(f"traffic names must be unique, got {', '.join(names)}")
        for index, entry in enumerate(self.traffic):
            far_side = entry.lane_offset_m + entry.vehicle.track_width_m
            if far_side > width:
                raise ValueError(
                    f"traffic[{index}].lane_offset_m + the vehicle's trackwidth = {far_side:g} m puts tyres of "
                    f"{entry.name!r} off the deck; must be at most bridge.width_m = {width:g} m"
                )
        return self

    def vehicles(self, speed_m_s: float | None = None) -> list[TrafficVehicle]:
        """The vehicles that cross: the traffic, or the single vehicle (named :data:`SINGLE_VEHICLE_NAME`, +x,
        entering at t = 0, its right tyres at ``crossing.right_tyre_offset_m``) at ``speed_m_s``."""
        if self.traffic is not None:
            return list(self.traffic)
        if speed_m_s is None:
            raise ScenarioError("the scenario has one vehicle and no traffic: its speed must be given")
        return [TrafficVehicle.model_construct(
            name=SINGLE_VEHICLE_NAME, vehicle=self.vehicle, lane_offset_m=self.crossing.right_tyre_offset_m,
            direction="+x", entry_time_s=0.0, speed_m_s=float(speed_m_s))]

    @property
    def sensor_points(self) -> list[SensorPoint]:
        """The scenario's points, or the default points 1–9 of Figure 6."""
        if self.sensors.points is not None:
            return list(self.sensors.points)
        return default_sensor_points(self.bridge)

    @property
    def sensor_decimation(self) -> int:
        """Solver samples per sensor sample."""
        return int(round(1.0 / (self.solver.time_step_s * self.sensors.sample_rate_hz)))

    def content_hash(self) -> str:
        """SHA-256 of the validated content: two nodes agree on a scenario iff the hashes agree."""
        return hashlib.sha256(self.model_dump_json().encode()).hexdigest()


def default_sensor_points(bridge: Bridge) -> list[SensorPoint]:
    """Points 1–9 as read from Figure 6: mid-span of each span at three transverse positions.

    Per span s (s = 0, 1, 2, ...), point 3s+1 lies on the right border (y = 0, the edge nearest the
    vehicle's right tyres), point 3s+2 on the centreline (y = b/2) and point 3s+3 on the far border (y = b).
    """
    points = []
    supports = bridge.support_positions_m
    for span_index in range(len(bridge.span_lengths_m)):
        x_mid = 0.5 * (supports[span_index] + supports[span_index + 1])
        for offset, y in enumerate((0.0, 0.5 * bridge.width_m, bridge.width_m)):
            points.append(SensorPoint(id=3 * span_index + offset + 1, x_m=x_mid, y_m=y))
    return points


#: Largest scenario file read (the paper's is 3 KB; 10,000 sensor points take about 0.3 MiB).
MAX_SCENARIO_BYTES = 4 * 2**20
#: Most nodes of a YAML document, aliases counted at the size of the node they repeat (the paper's scenario has
#: about 110; 10,000 sensor points take 70,000). Bounds the loading time (bench/README.md) and an alias bomb.
MAX_YAML_NODES = 100_000

_FILE_KINDS = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISFIFO, "a FIFO"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def _not_regular(mode: int) -> str | None:
    """What a file of this mode is when it is not a regular file, else None."""
    if stat.S_ISREG(mode):
        return None
    return next((kind for test, kind in _FILE_KINDS if test(mode)), "not a regular file")


def read_input_file(path: Path, max_bytes: int, what: str, error: type[Exception] = ScenarioError) -> bytes:
    """The bytes of a regular file of at most ``max_bytes``; else ``error`` naming the file and what is allowed.

    The file is stat'ed before it is opened (a FIFO, a device or a socket is never opened, so never blocks), opened
    without blocking and checked again on the open descriptor, and at most ``max_bytes`` + 1 bytes are read."""
    limit = f"at most {max_bytes:,} bytes ({max_bytes / 2**20:g} MiB)"
    try:
        kind = _not_regular(os.stat(path).st_mode)
    except FileNotFoundError:
        raise error(f"{path}: {what} does not exist") from None
    except OSError as problem:
        raise error(f"{path}: cannot read {what} ({problem.strerror or problem})") from None
    if kind:
        raise error(f"{path}: is {kind}, not a regular file; expected a {what}")
    try:
        descriptor = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as problem:
        raise error(f"{path}: cannot read {what} ({problem.strerror or problem})") from None
    with os.fdopen(descriptor, "rb") as handle:
        status = os.fstat(descriptor)
        kind = _not_regular(status.st_mode)
        if kind:
            raise error(f"{path}: is {kind}, not a regular file; expected a {what}")
        if status.st_size > max_bytes:
            raise error(f"{path}: {what} is {status.st_size:,} bytes, {limit}")
        try:
            data = handle.read(max_bytes + 1)
        except OSError as problem:
            raise error(f"{path}: cannot read {what} ({problem.strerror or problem})") from None
    if len(data) > max_bytes:
        raise error(f"{path}: {what} grew beyond {limit} while being read")
    return data


class YamlLimitError(yaml.YAMLError):
    """A YAML document beyond :data:`MAX_YAML_NODES` nodes, or an alias inside the node it repeats."""


class YamlDuplicateKeyError(yaml.YAMLError):
    """A key given twice in one mapping (YAML forbids it; PyYAML would keep the last silently)."""

    def __init__(self, key: object, mark, first_mark) -> None:
        super().__init__(f"duplicate key {key!r} at line {mark.line + 1}, column {mark.column + 1} (first at line "
                         f"{first_mark.line + 1}); each key may appear once in a mapping")


class _Yaml12Loader(yaml.CSafeLoader):
    """The C (libyaml) safe loader, reading YAML 1.2 floats such as 1e-6 or 14.54e10 as numbers, not strings, and
    refusing a key repeated in one mapping (:class:`YamlDuplicateKeyError`)."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            first_marks: dict = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue  # merged keys may be overridden: that is what << is for
                key = self.construct_object(key_node, deep=True)
                try:
                    first = first_marks.setdefault(key, key_node.start_mark)
                except TypeError:
                    continue  # an unhashable key: the base constructor names it
                if first is not key_node.start_mark:
                    raise YamlDuplicateKeyError(key, key_node.start_mark, first)
        return super().construct_mapping(node, deep)


_Yaml12Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)


def _check_yaml_size(text: str) -> None:
    """Count the document's nodes from libyaml's events, each alias as the node it repeats, and stop at
    :data:`MAX_YAML_NODES` (so an alias bomb is refused before anything is built); raise YamlLimitError."""
    parser = yaml.CSafeLoader(text)
    try:
        nodes = 0
        repeated: dict[str, int] = {}
        open_collections: list[tuple[str | None, int]] = []
        while parser.check_event():
            event = parser.get_event()
            if isinstance(event, yaml.AliasEvent):
                if any(anchor == event.anchor for anchor, _ in open_collections):
                    raise YamlLimitError(f"alias *{event.anchor} at line {event.start_mark.line + 1} is inside the "
                                         "node it repeats (a recursive structure)")
                nodes += repeated.get(event.anchor, 1)
            elif isinstance(event, yaml.ScalarEvent):
                nodes += 1
                if event.anchor is not None:
                    repeated[event.anchor] = 1
            elif isinstance(event, yaml.CollectionStartEvent):
                nodes += 1
                open_collections.append((event.anchor, nodes - 1))
            elif isinstance(event, yaml.CollectionEndEvent):
                anchor, before = open_collections.pop()
                if anchor is not None:
                    repeated[anchor] = nodes - before
            if nodes > MAX_YAML_NODES:
                raise YamlLimitError(
                    f"YAML document exceeds {MAX_YAML_NODES:,} nodes at line {event.start_mark.line + 1} (an alias "
                    f"counts as the nodes it repeats); at most {MAX_YAML_NODES:,} allowed")
    finally:
        parser.dispose()


def read_yaml(text: str) -> object:
    """Parse YAML text with YAML 1.2 number rules (1e-6 is a float) and at most :data:`MAX_YAML_NODES` nodes;
    raises yaml.YAMLError (YamlLimitError beyond the limit)."""
    _check_yaml_size(text)
    return yaml.load(text, Loader=_Yaml12Loader)


_UNION_TAGS = {*DAMPING_KIND.choices, "seven_dof", "sprung_mass", "constant_forces", "linear"}


def _format_location(location: tuple) -> str:
    text = ""
    for part in location:
        if isinstance(part, int):
            text += f"[{part}]"
        elif part in _UNION_TAGS:
            continue
        else:
            text += ("." if text else "") + str(part)
    return text or "(top level)"


def _format_error(error: dict) -> str:
    location = _format_location(error["loc"])
    message = error["msg"]
    if message.startswith("Value error, "):
        message = message[len("Value error, ") :]
    if error["type"] == "extra_forbidden":
        message = "unknown key (not part of the scenario schema)"
    elif error["type"] == "missing":
        message = "required field is missing"
    elif "input" in error and error["type"] not in ("value_error",):
        shown = repr(error["input"])
        message = f"{message}, got {shown if len(shown) <= 80 else shown[:77] + '...'}"
    return message if location == "(top level)" else f"{location}: {message}"


def parse_scenario(data: object, source: str = "<scenario>") -> Scenario:
    """Validate a mapping as a scenario; raise ScenarioError naming the first bad field."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: the scenario must be a YAML mapping, got {type(data).__name__}")
    try:
        return Scenario.model_validate(data)
    except ValidationError as error:
        details = error.errors(include_url=False)
        first = _format_error(details[0])
        more = f" (and {len(details) - 1} more problem(s))" if len(details) > 1 else ""
        raise ScenarioError(f"{source}: {first}{more}") from None


def read_yaml_file(path: Path, what: str) -> tuple[str, object]:
    """The text and the parsed content of a YAML input file (a regular file of at most
    :data:`MAX_SCENARIO_BYTES` and :data:`MAX_YAML_NODES` nodes); ScenarioError with one line naming the file."""
    content = read_input_file(path, MAX_SCENARIO_BYTES, f"{what} YAML file")
    try:
        text = content.decode("utf-8")
    except UnicodeDecodeError as error:
        raise ScenarioError(f"{path}: cannot read {what} file ({error})") from None
    try:
        return text, read_yaml(text)
    except (YamlLimitError, YamlDuplicateKeyError) as error:
        raise ScenarioError(f"{path}: {error}") from None
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        line, column = (mark.line, mark.column) if mark else (0, 0)
        if mark and mark.index >= len(text):  # libyaml puts the end of the stream on a line of its own
            line, column = text.count("\n"), len(text) - text.rfind("\n") - 1
        where = f" at line {line + 1}, column {column + 1}" if mark else ""
        problem = getattr(error, "problem", None) or str(error).splitlines()[0]
        raise ScenarioError(f"{path}: YAML syntax error{where}: {problem}") from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario YAML file (eqs and data of §3.1 and Appendix A by default): a regular file of
    at most :data:`MAX_SCENARIO_BYTES` and :data:`MAX_YAML_NODES` nodes."""
    path = Path(path)
    _, data = read_yaml_file(path, "scenario")
    scenario = parse_scenario(data, str(path))
    csv_path = scenario.road.profile_csv
    if csv_path and not Path(csv_path).is_absolute():
        road = scenario.road.model_copy(update={"profile_csv": str((path.resolve().parent / csv_path).resolve())})
        scenario = scenario.model_copy(update={"road": road})
    return scenario


def with_sections(scenario: Scenario, **sections: dict) -> Scenario:
    """A copy of the scenario with whole top-level sections replaced (e.g. another vehicle model), validated."""
    data = scenario.model_dump()
    data.update(sections)
    return parse_scenario(data, f"scenario {scenario.name!r}")


def with_overrides(scenario: Scenario, **sections: dict) -> Scenario:
    """A copy of the scenario with some fields replaced, validated again (e.g. basis sizes from the CLI)."""
    data = scenario.model_dump()
    for section, values in sections.items():
        target = data
        keys = section.split(".")
        for key in keys:
            target = target[key]
        target.update(values)
    return parse_scenario(data, f"scenario {scenario.name!r}")
