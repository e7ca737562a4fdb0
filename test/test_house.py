"""The layout's promises (issue 23): module and function sizes, thin nodes, imports that point down only, ROS
imports only under vbi/ros and launch/, and no import cycle between the project's modules. Read from the source
with :mod:`ast`, so nothing here imports the code it checks."""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

from test.conftest import ROOT

PRODUCTION_PACKAGES = ("vbi_common", "bridge_sim", "vehicle_sim", "vbi", "launch")
MODULE_LINE_LIMIT = 500
FUNCTION_LINE_LIMIT = 60
NODE_CLASS_LINE_LIMIT = 250
#: functions allowed past FUNCTION_LINE_LIMIT: the command line's parser table (one add_parser block a command)
LONG_FUNCTIONS = {("vbi/cli.py", "build_parser")}
THIN_NODES = {"vbi/ros/bridge_node.py": "BridgeNode", "vbi/ros/vehicle_node.py": "VehicleNode"}
#: the layers, lowest first; a layer imports only from layers below it (vbi.ros and the command from vbi, the
#: launch file from vbi.ros); bridge_sim and vehicle_sim are peers that do not import each other
ALLOWED_IMPORTS = {
    "vbi_common": set(),
    "bridge_sim": {"vbi_common"},
    "vehicle_sim": {"vbi_common"},
    "vbi": {"vbi_common", "bridge_sim", "vehicle_sim"},
    "vbi.ros": {"vbi_common", "bridge_sim", "vehicle_sim", "vbi"},
    "vbi.command": {"vbi_common", "bridge_sim", "vehicle_sim", "vbi", "vbi.ros"},
    "launch": {"vbi_common", "vbi", "vbi.ros"},
}
#: top-level modules of ROS 2 (rclpy, the message packages, launch) that only vbi/ros and launch/ may import
ROS_MODULES = {"rclpy", "rosidl_runtime_py", "rosidl_parser", "rpyutils", "launch", "launch_ros", "std_msgs",
               "sensor_msgs", "geometry_msgs", "rosgraph_msgs", "builtin_interfaces", "rcl_interfaces",
               "lifecycle_msgs", "rosbag2_py", "rmw", "rcl"}
ROS_ALLOWED = ("vbi.ros", "launch")


@dataclass(frozen=True)
class Module:
    path: Path
    name: str  # dotted, e.g. vbi.ros.bridge_node; launch files as launch.vbi_run.launch
    tree: ast.Module
    line_count: int

    @property
    def relative(self) -> str:
        return self.path.relative_to(ROOT).as_posix()


def layer(module_name: str) -> str:
    """The layer a dotted module name belongs to: vbi.ros.* is vbi.ros, vbi.cli and vbi.commands.* the command."""
    parts = module_name.split(".")
    if parts[0] == "vbi" and len(parts) > 1 and parts[1] == "ros":
        return "vbi.ros"
    if parts[0] == "vbi" and len(parts) > 1 and parts[1] in {"cli", "commands"}:
        return "vbi.command"
    return parts[0]


def production_modules() -> list[Module]:
    modules = []
    for package in PRODUCTION_PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            relative = path.relative_to(ROOT).with_suffix("")
            parts = list(relative.parts)
            if parts[-1] == "__init__":
                parts.pop()
            text = path.read_text()
            modules.append(Module(path, ".".join(parts), ast.parse(text, str(path)), text.count("\n")))
    return modules


MODULES = production_modules()
MODULE_NAMES = {module.name for module in MODULES}


def runtime_nodes(tree: ast.AST):
    """Every node of the tree but those under ``if TYPE_CHECKING:`` (imports for type hints only)."""
    for child in ast.iter_child_nodes(tree):
        if isinstance(child, ast.If) and isinstance(child.test, ast.Name) and child.test.id == "TYPE_CHECKING":
            yield from (node for branch in child.orelse for node in [branch, *runtime_nodes(branch)])
            continue
        yield child
        yield from runtime_nodes(child)


def imported_names(module: Module, runtime_only: bool = True) -> list[tuple[str, int]]:
    """Every module name an import statement of the module names when it runs (at any depth: lazy imports count;
    type-checking-only ones only if not ``runtime_only``), absolute, with its line."""
    found = []
    package = module.name if module.path.name == "__init__.py" else module.name.rpartition(".")[0]
    for node in runtime_nodes(module.tree) if runtime_only else ast.walk(module.tree):
        if isinstance(node, ast.Import):
            found += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            found.append((base, node.lineno))
            found += [(f"{base}.{alias.name}", node.lineno) for alias in node.names
                      if f"{base}.{alias.name}" in MODULE_NAMES]
    return found


def project_target(name: str) -> str | None:
    """The project module an imported name resolves to (the longest known prefix), or None if it is not ours."""
    parts = name.split(".")
    for end in range(len(parts), 0, -1):
        candidate = ".".join(parts[:end])
        if candidate in MODULE_NAMES:
            return candidate
    return None


def test_the_checks_see_the_code():
    """The walk finds the packages (a check over no modules could not fail)."""
    names = {module.name for module in MODULES}
    assert {"vbi.cli", "vbi.protocol", "bridge_sim.modal", "vehicle_sim.road", "vbi.ros.bridge_node"} <= names
    assert len(MODULES) > 40


def test_no_module_over_500_lines():
    over = {module.relative: module.line_count for module in MODULES if module.line_count > MODULE_LINE_LIMIT}
    assert not over, f"modules over {MODULE_LINE_LIMIT} lines: {over}"


def test_no_function_over_60_lines():
    over = {}
    for module in MODULES:
        for node in ast.walk(module.tree):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                length = node.end_lineno - node.lineno + 1
                if length > FUNCTION_LINE_LIMIT and (module.relative, node.name) not in LONG_FUNCTIONS:
                    over[f"{module.relative}:{node.lineno} {node.name}"] = length
    assert not over, f"functions over {FUNCTION_LINE_LIMIT} lines: {over}"


@pytest.mark.parametrize("relative, class_name", sorted(THIN_NODES.items()))
def test_nodes_are_thin(relative, class_name):
    module = next(module for module in MODULES if module.relative == relative)
    classes = [node for node in module.tree.body if isinstance(node, ast.ClassDef) and node.name == class_name]
    assert len(classes) == 1, f"{relative} defines {class_name} once"
    length = classes[0].end_lineno - classes[0].lineno + 1
    assert length <= NODE_CLASS_LINE_LIMIT, f"{class_name} is {length} lines"


def test_imports_point_down():
    upward = []
    for module in MODULES:
        mine = layer(module.name)
        for name, line in imported_names(module):
            target = project_target(name)
            if target is None or layer(target) == mine:
                continue
            if layer(target) not in ALLOWED_IMPORTS[mine]:
                upward.append(f"{module.relative}:{line} imports {target}")
    assert not upward, "imports against the layers:\n" + "\n".join(upward)


def test_ros_only_under_vbi_ros_and_launch():
    outside = [f"{module.relative}:{line} imports {name}"
               for module in MODULES if layer(module.name) not in ROS_ALLOWED
               for name, line in imported_names(module, runtime_only=False) if name.split(".")[0] in ROS_MODULES]
    assert not outside, "ROS imports outside vbi/ros and launch/:\n" + "\n".join(outside)


def test_no_import_cycles():
    """No two project modules import each other when they run, directly or through others (Tarjan's strongly
    connected components of the import graph, lazy imports included, type-checking-only ones not)."""
    graph = {module.name: set() for module in MODULES}
    for module in MODULES:
        for name, _ in imported_names(module):
            target = project_target(name)
            if target and target != module.name and not module.name.startswith(target + "."):
                graph[module.name].add(target)
    assert not strongly_connected_cycles(graph)


def test_the_cycle_check_finds_a_cycle():
    assert strongly_connected_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert strongly_connected_cycles({"a": {"b"}, "b": set()}) == []


def strongly_connected_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The components of more than one node (sorted names), by Tarjan's algorithm."""
    index, low, on_stack, stack, components = {}, {}, set(), [], []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for neighbour in sorted(graph.get(node, ())):
            if neighbour not in index:
                visit(neighbour)
                low[node] = min(low[node], low[neighbour])
            elif neighbour in on_stack:
                low[node] = min(low[node], index[neighbour])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                components.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return components


def test_the_code_map_names_every_module():
    """docs/architecture.md's map of the code has one row per production module, and no row for one that is
    gone."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    section = text[text.index("## Map of the code"):]
    section = section[: section.index("\n## ", 1)]
    rows = {line.split("|")[1].strip().strip("`") for line in section.splitlines() if line.startswith("| `")}
    modules = {module.relative for module in MODULES}
    assert sorted(modules - rows) == [], "modules without a row"
    assert sorted(rows - modules) == [], "rows without a module"
