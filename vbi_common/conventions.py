"""Topic names, message types, QoS and the lockstep key, read once from ``msg_config/topics.yaml``.

One concern, the suite's topic conventions; no ROS import here: the nodes turn these plain descriptions into rclpy
objects, the recorder writes them into the MCAP channel metadata, and tests read them to know what to expect.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from vbi_common.choices import SENSOR_QUANTITIES
from vbi_common.errors import ScenarioError
from vbi_common.input_files import read_yaml_file

PACKAGE = "vbi"
#: A vehicle's own streams: Imu of the body and axles (vehicles with those DOFs), its DOFs and its tyre loads.
VEHICLE_STREAMS = ("body", "front_axle", "rear_axle", "dofs", "tyre_loads")
#: The DOFs (translation, roll, pitch) each Imu stream reads; a vehicle without the translation has no such stream.
IMU_STREAM_DOFS = {"body": ("z", "phi", "theta"), "front_axle": ("z1", "phi1", None), "rear_axle": ("z2", "phi2", None)}


class _Closed(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class QosProfile(_Closed):
    history: Literal["keep_all", "keep_last"]
    depth: int = Field(ge=0)
    reliability: Literal["reliable", "best_effort"]
    durability: Literal["volatile", "transient_local"]
    deadline_s: float = Field(0.0, ge=0)
    lifespan_s: float = Field(0.0, ge=0)
    liveliness: Literal["automatic", "manual_by_topic"] = "automatic"
    liveliness_lease_duration_s: float = Field(0.0, ge=0)
    avoid_ros_namespace_conventions: bool = False


class TopicSpec(_Closed):
    topic: str = Field(min_length=2, pattern=r"^/")
    type: str = Field(pattern=r"^[a-z0-9_]+/msg/[A-Za-z0-9]+$")
    qos: str


class Lockstep(_Closed):
    status: TopicSpec
    deflection: TopicSpec  # bridge -> vehicle {vehicle}
    loads: TopicSpec  # vehicle {vehicle} -> bridge
    road: TopicSpec  # bridge -> vehicle {vehicle}: the road under its tyres, latched


class Sensors(_Closed):
    displacement: TopicSpec
    velocity: TopicSpec
    acceleration: TopicSpec


class VehicleTopics(_Closed):
    body: TopicSpec
    front_axle: TopicSpec
    rear_axle: TopicSpec
    dofs: TopicSpec
    tyre_loads: TopicSpec


class Conventions(_Closed):
    """The content of topics.yaml."""

    qos_profiles: dict[str, QosProfile]
    lockstep: Lockstep
    clock: TopicSpec
    sensors: Sensors
    vehicle: VehicleTopics

    def sensor(self, point_id: int, quantity: str) -> TopicSpec:
        """The topic of one sensor point and quantity (displacement, velocity, acceleration)."""
        spec: TopicSpec = getattr(self.sensors, quantity)
        return spec.model_copy(update={"topic": spec.topic.format(point=point_id)})

    def vehicle_stream(self, vehicle: str, stream: str) -> TopicSpec:
        """The topic of one of vehicle ``vehicle``'s streams (:data:`VEHICLE_STREAMS`)."""
        spec: TopicSpec = getattr(self.vehicle, stream)
        return spec.model_copy(update={"topic": spec.topic.format(vehicle=vehicle)})

    def lockstep_topic(self, kind: str, vehicle: str) -> TopicSpec:
        """The deflection or road (bridge to vehicle) or loads (vehicle to bridge) topic of one vehicle."""
        spec: TopicSpec = getattr(self.lockstep, kind)
        return spec.model_copy(update={"topic": spec.topic.format(vehicle=vehicle)})

    def qos(self, spec: TopicSpec) -> QosProfile:
        return self.qos_profiles[spec.qos]

    def recorded_topics(self, point_ids: list[int], vehicle_streams: dict[str, list[str]]) -> list[TopicSpec]:
        """What a run records by default: every committed stream (sensors, each vehicle's streams by name, /clock),
        no lockstep traffic."""
        topics = [self.clock]
        topics += [self.sensor(point, quantity) for point in point_ids for quantity in SENSOR_QUANTITIES]
        topics += [self.vehicle_stream(name, stream) for name, streams in vehicle_streams.items() for stream in streams]
        return topics


def vehicle_streams(dof_names) -> list[str]:
    """The streams a vehicle with these DOFs publishes: the Imu streams whose translation DOF it has, its DOFs (if
    any) and its tyre loads."""
    streams = [name for name, dofs in IMU_STREAM_DOFS.items() if dofs[0] in dof_names]
    return streams + (["dofs"] if len(dof_names) else []) + ["tyre_loads"]


def config_dir() -> Path:
    """msg_config/: $VBI_CONFIG_DIR, the source tree (editable install), or the installed share/vbi/msg_config."""
    candidates = []
    if os.environ.get("VBI_CONFIG_DIR"):
        candidates.append(Path(os.environ["VBI_CONFIG_DIR"]))
    candidates.append(Path(__file__).resolve().parent.parent / "msg_config")
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p] + [sys.prefix]
    candidates += [Path(prefix) / "share" / PACKAGE / "msg_config" for prefix in prefixes]
    for candidate in candidates:
        if (candidate / "topics.yaml").is_file():
            return candidate
    raise ScenarioError(f"cannot find msg_config/topics.yaml (looked in {', '.join(map(str, candidates))})")


@cache
def load_conventions(path: str | None = None) -> Conventions:
    """Parse and validate topics.yaml (default: the one in :func:`config_dir`)."""
    source = Path(path) if path else config_dir() / "topics.yaml"
    _, data = read_yaml_file(source, "topic conventions")
    try:
        conventions = Conventions.model_validate(data)
    except ValidationError as error:
        raise ScenarioError(f"{source}: invalid topic conventions: {str(error).splitlines()[0]}") from None
    specs = [conventions.clock, *conventions.lockstep.__dict__.values(), *conventions.sensors.__dict__.values(),
             *conventions.vehicle.__dict__.values()]
    for spec in specs:
        if spec.qos not in conventions.qos_profiles:
            raise ScenarioError(f"{source}: topic {spec.topic} names an unknown QoS profile {spec.qos!r}")
    return conventions


@dataclass(frozen=True)
class LockstepKey:
    """Identifies a lockstep message: run, window, iteration, first sample and kind (deflection, loads, commit,
    finish). Carried in ``header.frame_id`` as ``run_id/window/iteration/start/kind`` (docs/protocol.md)."""

    run_id: str
    window: int
    iteration: int
    start: int
    kind: str

    KINDS = ("deflection", "loads", "commit", "finish")

    def encode(self) -> str:
        return f"{self.run_id}/{self.window}/{self.iteration}/{self.start}/{self.kind}"

    @classmethod
    def decode(cls, text: str) -> LockstepKey | None:
        fields = text.split("/")
        if len(fields) != 5 or not fields[0] or not all(field.isdigit() for field in fields[1:4]) or \
                fields[4] not in cls.KINDS:
            return None
        return cls(fields[0], int(fields[1]), int(fields[2]), int(fields[3]), fields[4])
