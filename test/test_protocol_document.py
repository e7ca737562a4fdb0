"""docs/protocol.md and msg_config/vehicles/README.md say what the code does (issue 22, items 22, 24, 26): every
drop reason the code counts is listed, the tyre names of every vehicle model are the models' own, every field of
every vehicle format and g are documented."""

import re

import pytest

from test.conftest import PAPER_SCENARIO, ROOT
from vbi_common.constants import GRAVITY_M_S2
from vbi_common.input_files import read_yaml
from vbi_common.scenario import load_scenario
from vbi_common.vehicle_schema import (
    ConstantForceVehicle,
    LinearTyre,
    LinearVehicleModel,
    PointForce,
    SevenDofVehicle,
    SprungMassVehicle,
)
from vehicle_sim.models import vehicle_from_config

PROTOCOL = (ROOT / "docs" / "protocol.md").read_text()
VEHICLES = (ROOT / "msg_config" / "vehicles" / "README.md").read_text()
#: Where drop reasons are counted: the state machines, the codec, the nodes, the independent client.
SOURCES = ["vbi/bridge_session.py", "vbi/vehicle_client.py", "vbi/ros/lockstep.py", "vbi/ros/bridge_node.py",
           "vbi/ros/vehicle_node.py", "test/external_vehicle_client.py"]
REASON_PATTERNS = [r'dropped\["(\w+)"\]', r'\bdrop\("(\w+)"', r'_drop\("(\w+)"', r'return "(\w+)", (?:0|part)\b',
                   r'return None, "(\w+)"', r'self\.drop\("malformed" if hello is None else "(\w+)"\)']


def documented_reasons() -> set[str]:
    section = PROTOCOL[PROTOCOL.index("## Dropped and counted"):PROTOCOL.index("## Sign conventions")]
    return set(re.findall(r"^\| `(\w+)` \|", section, flags=re.MULTILINE))


def counted_reasons() -> set[str]:
    reasons = set()
    for source in SOURCES:
        text = (ROOT / source).read_text()
        for pattern in REASON_PATTERNS:
            reasons.update(re.findall(pattern, text))
    return reasons - {"superseded"}  # not a drop: the bridge's statistics


def test_every_drop_reason_counted_is_documented():
    counted = counted_reasons()
    assert {"duplicate", "unexpected_window_or_iteration", "rejected_hello", "wrong_positions", "bad_key"} <= counted
    assert counted == documented_reasons()
    assert "**`superseded`**" in PROTOCOL


def tyre_name_table() -> dict[str, str]:
    rows = re.findall(r"^\| `(\w+)` \| (.+) \|$", PROTOCOL[PROTOCOL.index("Tyre names by vehicle model"):],
                      flags=re.MULTILINE)
    return dict(rows[:4])


@pytest.mark.parametrize("config", [
    load_scenario(PAPER_SCENARIO).vehicle,
    SprungMassVehicle(model="sprung_mass", mass_kg=1000.0, stiffness_n_m=1e6),
    ConstantForceVehicle(model="constant_forces", forces=[PointForce(load_n=1.0), PointForce(load_n=2.0)]),
    LinearVehicleModel.model_validate(read_yaml((ROOT / "msg_config/vehicles/five_axle_articulated.yaml")
                                                .read_text())["vehicle"]),
], ids=lambda config: config.model)
def test_the_documented_tyre_names_are_the_models(config):
    names = [tyre.name for tyre in vehicle_from_config(config).tyres]
    row = tyre_name_table()[config.model]
    documented = re.findall(r"`(\w+)`", row)
    if config.model == "constant_forces":
        assert names == documented[: len(names)] == ["force_1", "force_2"]
    elif config.model == "linear":
        assert names == [tyre.name for tyre in config.tyres] and "`tyres[i].name`" in row
    else:
        assert names == documented


@pytest.mark.parametrize("model", [SevenDofVehicle, SprungMassVehicle, ConstantForceVehicle, PointForce,
                                   LinearVehicleModel, LinearTyre], ids=lambda model: model.__name__)
def test_every_field_of_every_vehicle_format_is_documented(model):
    missing = [name for name in model.model_fields if f"`{name}`" not in VEHICLES]
    assert not missing, f"msg_config/vehicles/README.md does not document {model.__name__}: {', '.join(missing)}"


def test_g_and_the_offsets_are_documented():
    assert f"g = {GRAVITY_M_S2:g} m/s²" in VEHICLES and f"g = {GRAVITY_M_S2:g} m/s²" in PROTOCOL.replace("\n  ", " ")
    assert "**x offset**" in PROTOCOL and "**x offset**" in VEHICLES
