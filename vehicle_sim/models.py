"""Vehicle instances built from the scenario: the seven-DOF truck (Figure 3, Appendix A), a sprung mass,
a set of moving constant forces and any linear vehicle given by its matrices (§4)."""

from __future__ import annotations

import numpy as np

from vbi_common.choices import VEHICLE_DAMPING_SCALE
from vbi_common.constants import GRAVITY_M_S2
from vbi_common.vehicle_schema import ConstantForceVehicle, LinearVehicleModel, SevenDofVehicle, SprungMassVehicle
from vehicle_sim.vehicle import LinearVehicle, Tyre, gravity_static_loads

SEVEN_DOF_NAMES = ("z", "theta", "phi", "z1", "phi1", "z2", "phi2")
SEVEN_DOF_MODES = (
    "body heave",
    "body pitch",
    "body roll",
    "front axle bounce",
    "front axle roll",
    "rear axle bounce",
    "rear axle roll",
)


def seven_dof_vehicle(config: SevenDofVehicle, damping_scale: float = 1.0) -> LinearVehicle:
    """The 7-DOF vehicle of Figure 3: body heave z, pitch theta, roll phi; axle bounce z1, z2 and roll phi1, phi2.

    Reference point: the body's centre of gravity. A body point (x ahead, y to the left) moves by
    z - x theta + y phi; an axle point at lateral y by z_i + y phi_i. Suspensions (ks, cs, one per side) sit at
    y = +-s/2 and tyres (k, c, one per side) at y = +-d/2; the front axle is a1 ahead, the rear a2 behind.
    Tyres are ordered as the paper's u_1l, u_1r, u_2l, u_2r. ``damping_scale`` multiplies every damper
    (Figure 15(c) uses 0.1).
    """
    mass = np.diag(
        [config.ms_kg, config.jy_kg_m2, config.jx_kg_m2, config.m1_kg, config.jx1_kg_m2, config.m2_kg, config.jx2_kg_m2]
    )
    stiffness = np.zeros((7, 7))
    damping = np.zeros((7, 7))
    tyres = []
    axles = (
        ("front", config.a1_m, 3, 4, config.ks1_n_m, config.cs1_n_s_m, config.k1_n_m, config.c1_n_s_m),
        ("rear", -config.a2_m, 5, 6, config.ks2_n_m, config.cs2_n_s_m, config.k2_n_m, config.c2_n_s_m),
    )
    for axle, x, bounce, roll, ks, cs, kt, ct in axles:
        for side, sign in (("left", 1.0), ("right", -1.0)):
            elongation = np.zeros(7)
            elongation[[0, 1, 2]] = [1.0, -x, sign * 0.5 * config.s_m]
            elongation[[bounce, roll]] = [-1.0, -sign * 0.5 * config.s_m]
            stiffness += ks * np.outer(elongation, elongation)
            damping += damping_scale * cs * np.outer(elongation, elongation)
            coupling = np.zeros(7)
            coupling[[bounce, roll]] = [1.0, sign * 0.5 * config.d_m]
            tyres.append(Tyre(f"{axle}_{side}", x, sign * 0.5 * config.d_m, kt, damping_scale * ct, coupling))
    vehicle = LinearVehicle(
        name="seven_dof",
        dof_names=SEVEN_DOF_NAMES,
        dof_modes=SEVEN_DOF_MODES,
        mass_matrix=mass,
        damping_matrix=damping,
        stiffness_matrix=stiffness,
        tyres=tuple(tyres),
        static_tyre_loads_n=np.zeros(4),
    )
    loads = gravity_static_loads(
        mass, np.array([1.0, 0, 0, 1.0, 0, 1.0, 0]), vehicle.total_stiffness(), vehicle.coupling_matrix,
        vehicle.tyre_stiffness_n_m,
    )
    return LinearVehicle(**{**vehicle.__dict__, "static_tyre_loads_n": loads})


def sprung_mass_vehicle(config: SprungMassVehicle, damping_scale: float = 1.0) -> LinearVehicle:
    """A mass on a spring and dashpot to the contact point (one tyre at the reference point)."""
    return LinearVehicle(
        name="sprung_mass",
        dof_names=("z",),
        dof_modes=("bounce",),
        mass_matrix=np.array([[config.mass_kg]]),
        damping_matrix=np.zeros((1, 1)),
        stiffness_matrix=np.zeros((1, 1)),
        tyres=(Tyre("contact", 0.0, 0.0, config.stiffness_n_m, damping_scale * config.damping_n_s_m, np.ones(1)),),
        static_tyre_loads_n=np.array([config.mass_kg * GRAVITY_M_S2]),
    )


def constant_force_vehicle(config: ConstantForceVehicle) -> LinearVehicle:
    """Moving constant forces: no DOFs, the loads never change."""
    tyres = tuple(
        Tyre(f"force_{index + 1}", force.x_offset_m, force.y_offset_m, 0.0, 0.0, np.zeros(0))
        for index, force in enumerate(config.forces)
    )
    return LinearVehicle(
        name="constant_forces",
        dof_names=(),
        dof_modes=(),
        mass_matrix=np.zeros((0, 0)),
        damping_matrix=np.zeros((0, 0)),
        stiffness_matrix=np.zeros((0, 0)),
        tyres=tyres,
        static_tyre_loads_n=np.array([force.load_n for force in config.forces]),
    )


def linear_vehicle(config: LinearVehicleModel, damping_scale: float = 1.0) -> LinearVehicle:
    """A vehicle given by its matrices (M, suspension C and K) and tyres; each DOF names its own mode.

    Static tyre loads from the weight -g M r (r = gravity_influence) as for the 7-DOF vehicle; ``damping_scale``
    multiplies the suspension and tyre damping.
    """
    mass = np.array(config.mass_matrix, dtype=float)
    tyres = tuple(
        Tyre(tyre.name, tyre.x_m, tyre.y_m, tyre.stiffness_n_m, damping_scale * tyre.damping_n_s_m,
             np.array(tyre.coupling, dtype=float))
        for tyre in config.tyres
    )
    vehicle = LinearVehicle(
        name=config.name or "linear",
        dof_names=tuple(config.dof_names),
        dof_modes=tuple(config.dof_names),
        mass_matrix=mass,
        damping_matrix=damping_scale * np.array(config.damping_matrix, dtype=float),
        stiffness_matrix=np.array(config.stiffness_matrix, dtype=float),
        tyres=tyres,
        static_tyre_loads_n=np.zeros(len(tyres)),
    )
    # gravity_static_loads takes the diagonal of its mass argument: pass M r on a diagonal so that a full
    # mass matrix couples gravity into every DOF it loads.
    gravity_weights = mass @ np.array(config.gravity_influence, dtype=float)
    loads = gravity_static_loads(
        np.diag(gravity_weights), np.ones(vehicle.dof_count), vehicle.total_stiffness(), vehicle.coupling_matrix,
        vehicle.tyre_stiffness_n_m,
    )
    return LinearVehicle(**{**vehicle.__dict__, "static_tyre_loads_n": loads})


def vehicle_from_config(
    config: SevenDofVehicle | SprungMassVehicle | ConstantForceVehicle | LinearVehicleModel, damping_scale: float = 1.0
) -> LinearVehicle:
    """The scenario's vehicle as a :class:`LinearVehicle`."""
    low, high = VEHICLE_DAMPING_SCALE.low, VEHICLE_DAMPING_SCALE.high
    if not (low <= damping_scale <= high) or not np.isfinite(damping_scale):
        raise ValueError(f"vehicle damping scale must be in [{low:g}, {high:g}], got {damping_scale}")
    if isinstance(config, SevenDofVehicle):
        return seven_dof_vehicle(config, damping_scale)
    if isinstance(config, SprungMassVehicle):
        return sprung_mass_vehicle(config, damping_scale)
    if isinstance(config, LinearVehicleModel):
        return linear_vehicle(config, damping_scale)
    return constant_force_vehicle(config)
