"""Input files read defensively: a regular file of bounded size (never a FIFO or a device), YAML of bounded nodes
with YAML 1.2 numbers and no key given twice (no other concern here)."""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path

import yaml

from vbi_common.errors import ScenarioError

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
