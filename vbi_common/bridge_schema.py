"""The scenario's bridge: the deck (§2.2, §3.1), its Rayleigh–Ritz basis (eq 12), damping (eqs 3–5), damage and
temperature, as typed, validated models (no other concern here)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, field_validator, model_validator

from vbi_common.choices import DAMPING_KIND
from vbi_common.scenario_limits import (
    MAX_DAMAGE_REGIONS,
    MAX_DECK_TEMPERATURE_C,
    MAX_LONGITUDINAL_TERMS,
    MAX_TRANSVERSE_TERMS,
    MIN_DECK_TEMPERATURE_C,
)
from vbi_common.schema_types import FiniteFloat, PositiveFloat, Strict


class ModalBasis(Strict):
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


class RayleighDamping(Strict):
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


class ExplicitDamping(Strict):
    """Modal damping ratios given mode by mode (eq 3, third relation)."""

    kind: Literal[_EXPLICIT]
    ratios: list[Annotated[float, Field(ge=0, lt=1)]] = Field(min_length=1)


class ModalDamping(Strict):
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


class DamageRegion(Strict):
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


class Temperature(Strict):
    """A uniform deck temperature: E(T) = E (1 + modulus_coefficient_per_c (deck_c - reference_c)); the default
    coefficient 0 changes nothing."""

    reference_c: float = Field(20.0, ge=MIN_DECK_TEMPERATURE_C, le=MAX_DECK_TEMPERATURE_C, allow_inf_nan=False)
    deck_c: float = Field(20.0, ge=MIN_DECK_TEMPERATURE_C, le=MAX_DECK_TEMPERATURE_C, allow_inf_nan=False)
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


class Orthotropy(Strict):
    """A specially orthotropic plate's material, x along the span and y across it (issue 26).

    With the thickness h and nu_yx = nu_xy E_y / E_x (Timoshenko & Woinowsky-Krieger, Theory of Plates and Shells,
    §86; Szilard, Theories and Applications of Plate Analysis, on orthotropic plates):
    D_x = E_x h^3 / 12 (1 - nu_xy nu_yx), D_y = E_y h^3 / 12 (1 - nu_xy nu_yx), D_1 = nu_xy D_y (= nu_yx D_x) and
    D_xy = G_xy h^3 / 12, in the strain energy U = 1/2 int [D_x w_xx^2 + 2 D_1 w_xx w_yy + D_y w_yy^2 + 4 D_xy w_xy^2]
    dA (eq 13's place). It is positive definite if E_x, E_y, G_xy > 0 and nu_xy^2 < E_x / E_y (refused otherwise).
    """

    youngs_modulus_x_pa: PositiveFloat
    youngs_modulus_y_pa: PositiveFloat
    shear_modulus_pa: PositiveFloat
    poisson_ratio_xy: FiniteFloat

    @model_validator(mode="after")
    def _positive_definite(self) -> Orthotropy:
        ratio = self.youngs_modulus_x_pa / self.youngs_modulus_y_pa
        if not self.poisson_ratio_xy**2 < ratio:
            raise ValueError(f"poisson_ratio_xy^2 must be less than youngs_modulus_x_pa / youngs_modulus_y_pa = "
                             f"{ratio:.6g} (a positive definite strain energy), got {self.poisson_ratio_xy:g}")
        return self

    @property
    def poisson_ratio_yx(self) -> float:
        """nu_yx = nu_xy E_y / E_x."""
        return self.poisson_ratio_xy * self.youngs_modulus_y_pa / self.youngs_modulus_x_pa

    def rigidities_n_m(self, thickness_m: float) -> tuple[float, float, float, float]:
        """(D_x, D_y, D_1, D_xy) [N m] of a plate of thickness h (the class's formulas).

        Parameters
        ----------
        thickness_m : float
            h [m].

        Returns
        -------
        tuple of float
            D_x, D_y, D_1, D_xy [N m].
        """
        cube = thickness_m**3 / 12.0
        denominator = 1.0 - self.poisson_ratio_xy * self.poisson_ratio_yx
        d_y = self.youngs_modulus_y_pa * cube / denominator
        return (self.youngs_modulus_x_pa * cube / denominator, d_y, self.poisson_ratio_xy * d_y,
                self.shear_modulus_pa * cube)


class Bridge(Strict):
    """N-span continuous Kirchhoff plate (§2.2, Figure 2; data of §3.1), in a state: regions of reduced stiffness
    (``damage``, overlapping rectangles multiply) and a uniform temperature. Its material is isotropic
    (``youngs_modulus_pa``, ``poisson_ratio``) or orthotropic (``orthotropy``): one of the two, never both."""

    span_lengths_m: list[PositiveFloat] = Field(min_length=1, max_length=20)
    width_m: PositiveFloat
    thickness_m: PositiveFloat
    youngs_modulus_pa: PositiveFloat | None = None
    poisson_ratio: float | None = Field(None, gt=-1.0, lt=0.5, allow_inf_nan=False)
    orthotropy: Orthotropy | None = None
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
    def youngs_modulus_x_pa(self) -> float:
        """E along the span: ``youngs_modulus_pa``, or the orthotropy's E_x (the beam model of Table 1 bends with
        it)."""
        return self.youngs_modulus_pa if self.orthotropy is None else self.orthotropy.youngs_modulus_x_pa

    @property
    def flexural_rigidity_n_m(self) -> float:
        """Plate flexural stiffness D = E h^3 / 12(1 - nu^2) (eq 9); orthotropic, D_x (:class:`Orthotropy`)."""
        if self.orthotropy is not None:
            return self.orthotropy.rigidities_n_m(self.thickness_m)[0]
        return self.youngs_modulus_pa * self.thickness_m**3 / (12.0 * (1.0 - self.poisson_ratio**2))

    @property
    def rigidity_ratios(self) -> tuple[float, float, float, float]:
        """(D_x, D_y, D_1, D_xy) / :attr:`flexural_rigidity_n_m`; isotropic (1, 1, nu, (1 - nu) / 2), eq 13's."""
        if self.orthotropy is None:
            return 1.0, 1.0, self.poisson_ratio, 0.5 * (1.0 - self.poisson_ratio)
        d_x, d_y, d_1, d_xy = self.orthotropy.rigidities_n_m(self.thickness_m)
        return 1.0, d_y / d_x, d_1 / d_x, d_xy / d_x

    @model_validator(mode="after")
    def _one_material(self) -> Bridge:
        isotropic = [name for name in ("youngs_modulus_pa", "poisson_ratio") if getattr(self, name) is not None]
        if self.orthotropy is not None and isotropic:
            raise ValueError(f"give either youngs_modulus_pa and poisson_ratio (isotropic) or orthotropy, not both "
                             f"(got orthotropy and {' and '.join(isotropic)})")
        if self.orthotropy is None and len(isotropic) < 2:
            missing = "youngs_modulus_pa" if "youngs_modulus_pa" not in isotropic else "poisson_ratio"
            raise ValueError(f"{missing}: required field is missing (or give orthotropy instead of youngs_modulus_pa "
                             "and poisson_ratio)")
        return self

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
