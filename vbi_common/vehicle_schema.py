"""The scenario's vehicle models (Figure 3, Appendix A; any linear vehicle, §2.3) as typed, validated models (no
other concern here)."""

from __future__ import annotations

import re
from typing import Annotated, Literal

from pydantic import Field, field_validator, model_validator

from vbi_common.scenario_limits import MAX_LINEAR_DOFS
from vbi_common.schema_types import FiniteFloat, NonNegativeFloat, PositiveFloat, Strict


class SevenDofVehicle(Strict):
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


class SprungMassVehicle(Strict):
    """A single sprung mass on one spring-dashpot contact (quarter car), for validation."""

    model: Literal["sprung_mass"]
    mass_kg: PositiveFloat
    stiffness_n_m: PositiveFloat
    damping_n_s_m: NonNegativeFloat = 0.0

    @property
    def track_width_m(self) -> float:
        return 0.0


class PointForce(Strict):
    """One constant vertical force (downwards), placed relative to the vehicle reference point."""

    x_offset_m: FiniteFloat = 0.0
    y_offset_m: FiniteFloat = 0.0
    load_n: PositiveFloat


class ConstantForceVehicle(Strict):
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


class LinearTyre(Strict):
    """One tyre of a linear vehicle: x_m ahead of and y_m to the left of the vehicle reference point, a spring
    and a dashpot, and the coupling row g_l (the axle point above the tyre moves as g_l . q)."""

    name: str
    x_m: FiniteFloat
    y_m: FiniteFloat
    stiffness_n_m: PositiveFloat
    damping_n_s_m: NonNegativeFloat = 0.0
    coupling: list[FiniteFloat] = Field(min_length=1, max_length=MAX_LINEAR_DOFS)


class LinearVehicleModel(Strict):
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
