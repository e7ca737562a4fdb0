"""ros2msg schema text for MCAP channels, built from the installed .msg files as rosbag2 does: the type's own
definition, then each dependency after a line of 80 '=' and 'MSG: pkg/Type'."""

from __future__ import annotations

import os
import sys
from functools import cache
from pathlib import Path

PRIMITIVES = {
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32",
    "int64", "uint64", "string", "wstring",
}
SEPARATOR = "=" * 80


def _share_prefixes() -> list[Path]:
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p] + [sys.prefix]
    return [Path(prefix) / "share" for prefix in prefixes]


@cache
def _msg_text(package: str, name: str) -> str:
    for share in _share_prefixes():
        path = share / package / "msg" / f"{name}.msg"
        if path.is_file():
            return path.read_text()
    raise FileNotFoundError(f"no definition of {package}/msg/{name} in {', '.join(map(str, _share_prefixes()))}")


def _field_types(package: str, text: str) -> list[tuple[str, str]]:
    """(package, name) of every non-primitive field type in a .msg text."""
    found = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        tokens = line.split()
        if len(tokens) > 1 and "=" in tokens[1]:
            continue  # a constant
        base = tokens[0].split("[", 1)[0].split("<=", 1)[0]
        if base in PRIMITIVES:
            continue
        if "/" in base:
            parts = base.split("/")
            found.append((parts[0], parts[-1]))
        else:
            found.append((package, base))
    return found


@cache
def message_definition(type_name: str) -> str:
    """The full ros2msg definition of 'pkg/msg/Type' with its dependencies."""
    package, _, name = type_name.split("/")
    order: list[tuple[str, str]] = []

    def visit(pkg: str, msg: str) -> None:
        for dependency in _field_types(pkg, _msg_text(pkg, msg)):
            if dependency not in order:
                order.append(dependency)
                visit(*dependency)

    visit(package, name)
    text = _msg_text(package, name).rstrip("\n") + "\n"
    for pkg, msg in order:
        text += f"{SEPARATOR}\nMSG: {pkg}/{msg}\n{_msg_text(pkg, msg).rstrip()}\n"
    return text
