"""Message definitions and type hashes from the installed interface files, as rosbag2 finds them.

rosbag2 looks types up through the ament index; the PyPI wheels install them under
``<sys.prefix>/share/<pkg>/msg`` without an ament index, so both places are searched.
The ``ros2msg`` text follows rosbag2's LocalMessageDefinitionSource: the type's .msg text, then each
dependency once, depth first in sorted order, each preceded by a line of 80 '=' and ``MSG: <type>``
(the type as written in the field, with the package added to bare names).
"""

from __future__ import annotations

import functools
import importlib
import json
import os
import re
import sys
from pathlib import Path

from snake_sim.bag.errors import UnknownTypeError

# A field's type at the start of a line ("geometry_msgs/Point position", "float64[] x").
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
PRIMITIVE_TYPES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
                             "int32", "uint32", "int64", "uint64", "string", "wstring"})
SEPARATOR = "=" * 80


def share_dirs() -> list[Path]:
    """The share/ folders message definitions are looked up in (AMENT_PREFIX_PATH, then this prefix)."""
    dirs = [Path(p) / "share" for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    dirs.append(Path(sys.prefix) / "share")
    return dirs


def split_type(type_name: str) -> tuple[str, str, str]:
    """'pkg/msg/Type' or 'pkg/Type' -> (pkg, 'msg', Type)."""
    parts = type_name.split("/")
    if len(parts) == 2:
        return parts[0], "msg", parts[1]
    if len(parts) == 3:
        return parts[0], parts[1], parts[2]
    raise UnknownTypeError(f"not a ROS type name: {type_name!r}")


def interface_file(type_name: str, extension: str) -> Path:
    """The .msg (or .srv, .idl) file of ``type_name``; BagError if none is installed."""
    pkg, ns, name = split_type(type_name)
    for share in share_dirs():
        candidate = share / pkg / ns / f"{name}.{extension}"
        if candidate.is_file():
            return candidate
    raise UnknownTypeError(f"no {extension} file for {type_name} under {', '.join(map(str, share_dirs()))}")


def dependencies(text: str, package: str) -> set[str]:
    """The message types a definition's fields use (``package`` for names without one)."""
    deps = set()
    for match in _FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in PRIMITIVE_TYPES:
            continue
        deps.add(field_type if "/" in field_type else f"{package}/{field_type}")
    return deps


@functools.cache
def full_definition(type_name: str) -> str:
    """The complete ros2msg definition of ``type_name`` ('pkg/msg/Type')."""
    seen: set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise UnknownTypeError(f"definition of {type_name} nests too deeply")
        text = interface_file(name, "msg").read_text()
        out = text
        for dep in sorted(dependencies(text, split_type(name)[0])):
            if dep not in seen:
                seen.add(dep)
                out += f"\n{SEPARATOR}\nMSG: {dep}\n" + append(dep, depth - 1)
        return out

    return append(type_name, 50)


@functools.cache
def type_hash(type_name: str) -> str:
    """RIHS01 hash of the type (what discovery reports as the topic type hash)."""
    data = json.loads(interface_file(type_name, "json").read_text())
    return data["type_hashes"][0]["hash_string"]


def message_class(type_name: str):
    """The Python class of a message type."""
    pkg, ns, name = split_type(type_name)
    try:
        return getattr(importlib.import_module(f"{pkg}.{ns}"), name)
    except (ImportError, AttributeError):
        raise UnknownTypeError(f"message type {type_name} is not installed") from None
