"""Declaring a node's ROS parameters from the one table in :mod:`vbi_common.node_parameters`."""

from __future__ import annotations

from types import SimpleNamespace

from rclpy.node import Node

from vbi.ros.common import declare
from vbi_common.node_parameters import NODE_PARAMETERS


def declare_from_table(node: Node, table: str, name: str):
    """Declare parameter ``name`` of node ``table`` with its default, range and description; return its value
    (a value outside the choices is an InputError naming the parameter)."""
    parameter = NODE_PARAMETERS[table][name]
    value = declare(node, name, parameter.default, parameter.description, parameter.low, parameter.high)
    if parameter.choices:
        parameter.check(value, f"parameter {name}")
    return value


def declare_table(node: Node, table: str) -> SimpleNamespace:
    """Declare every parameter of node ``table`` in the order of the table (:func:`declare_from_table`); their
    values as attributes named like the parameters (docs/nodes.md)."""
    return SimpleNamespace(**{name: declare_from_table(node, table, name) for name in NODE_PARAMETERS[table]})
