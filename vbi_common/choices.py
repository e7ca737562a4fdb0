"""The model's choices and ranges, each listed once with its default (no ROS import, no other concern here).

One row per choice: name, default, description, and the allowed choices or range (:class:`Parameter`, the row of
:data:`vbi_common.node_parameters.NODE_PARAMETERS` too). The scenario validates against these rows, the physics
takes its defaults from them, and the CLI's and the nodes' choices and ranges are theirs.
"""

from __future__ import annotations

from dataclasses import dataclass

from vbi_common.errors import InputError


@dataclass(frozen=True)
class Parameter:
    """A named value with its default and what is allowed: ``choices``, or the range ``low`` to ``high``."""

    name: str
    default: object
    description: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()

    def check(self, value, option: str) -> None:
        """Refuse a value that is not allowed.

        Parameters
        ----------
        value
            The value to check.
        option
            What the one-line error names (a command-line flag, a field).

        Raises
        ------
        InputError
            Naming ``option`` and the allowed range or choices, if ``value`` is not allowed.
        """
        if isinstance(self.default, bool) or not isinstance(self.default, (int, float)):
            if self.choices and value not in self.choices:
                raise InputError(f"{option}: must be one of {', '.join(self.choices)}, got {value!r}")
            return
        if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                (isinstance(self.default, int) and not isinstance(value, int)):
            kind = "an integer" if isinstance(self.default, int) else "a number"
            raise InputError(f"{option}: must be {kind}, got {value!r}")
        if self.low is not None and not (self.low <= value <= self.high):
            shown = (str if isinstance(self.default, int) else "{:g}".format)
            raise InputError(f"{option}: must be in [{shown(self.low)}, {shown(self.high)}], got {shown(value)}")


#: The paper's roughness classes (§2.4) and the ISO 8608 classes, in order of increasing roughness.
PAPER_ROAD_CLASSES = ("good", "ordinary", "damaged")
ISO_8608_ROAD_CLASSES = ("A", "B", "C", "D", "E", "F", "G", "H")

BRIDGE_MODEL = Parameter("bridge_model", "plate", "deck model: plate (Rayleigh-Ritz) or beam",
                         choices=("plate", "beam"))
ROAD_CLASS = Parameter("roughness_class", "damaged", "road roughness class: the paper's good, ordinary, damaged "
                       "(§2.4) or ISO 8608 A-H", choices=PAPER_ROAD_CLASSES + ISO_8608_ROAD_CLASSES)
DAMPING_KIND = Parameter("damping_kind", "rayleigh", "the deck's damping: rayleigh (eqs 4-5, fitted to two modes), "
                         "explicit (a ratio per mode) or modal (one ratio and/or a ratio per mode)",
                         choices=("rayleigh", "explicit", "modal"))
SENSOR_QUANTITY = Parameter("quantity", "acceleration", "what a virtual sensor point reads (vertical)",
                            choices=("displacement", "velocity", "acceleration"))
VEHICLE_DAMPING_SCALE = Parameter("vehicle_damping_scale", 1.0, "factor on every vehicle damper", 0.0, 10.0)
INTEGRATION_METHOD = Parameter("integration_method", "exact", "vehicle integrator: exact or rk4",
                               choices=("exact", "rk4"))
ROAD_SURFACE = Parameter("surface", "smooth", "road surface: smooth, rough (eq 16) or csv (a measured profile)",
                         choices=("smooth", "rough", "csv"))
#: The surfaces a command line or a node may choose over the scenario's (a CSV profile is the scenario's to name).
GENERATED_ROAD_SURFACES = ROAD_SURFACE.choices[:2]

#: Every row above, by name.
CHOICES: dict[str, Parameter] = {row.name: row for row in
                                 (BRIDGE_MODEL, ROAD_CLASS, DAMPING_KIND, SENSOR_QUANTITY, VEHICLE_DAMPING_SCALE,
                                  INTEGRATION_METHOD, ROAD_SURFACE)}
#: Every sensor point reads these three, in this order (topics, noise streams, dataset channels).
SENSOR_QUANTITIES = SENSOR_QUANTITY.choices
