"""JSON Schemas that Foxglove loads: its well-known message types (the fields the fabric
fills), and the schemas of the fabric's msgspec types made loadable.

Foxglove reads a JSON Schema only in a narrow form (its ``parseJsonSchema``): an object
root with ``properties``, a ``type`` on every property (``boolean``, ``string``, with
``contentEncoding: base64`` for bytes, ``number``, ``integer``, ``object``, ``array`` of
one of those), no ``$ref``, and otherwise refuses the whole channel. :func:`loadable` turns
msgspec's schemas into that form.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import msgspec
from msgspec import Struct

# --- Foxglove's well-known schemas ------------------------------------------------------


class Time(Struct):
    sec: int
    nsec: int


class Vector3(Struct):
    x: float
    y: float
    z: float


class Quaternion(Struct):
    x: float
    y: float
    z: float
    w: float


class Color(Struct):
    r: float
    g: float
    b: float
    a: float


class PoseValue(Struct):
    position: Vector3
    orientation: Quaternion


class LocationFix(Struct):
    timestamp: Time
    frame_id: str
    latitude: float
    longitude: float
    altitude: float
    position_covariance: list[float]
    position_covariance_type: int  # 0: unknown
    heading: float  # radians, clockwise from north
    color: Color


class PoseInFrame(Struct):
    timestamp: Time
    frame_id: str
    pose: PoseValue


class RawImage(Struct):
    timestamp: Time
    frame_id: str
    width: int
    height: int
    encoding: str
    step: int
    data: bytes


class CompressedImage(Struct):
    timestamp: Time
    frame_id: str
    data: bytes
    format: str


FOXGLOVE_TYPES: frozenset[type[Struct]] = frozenset(
    {LocationFix, PoseInFrame, RawImage, CompressedImage}
)


# --- loadable schemas ------------------------------------------------------------------


def loadable(schema: dict[str, Any]) -> dict[str, Any]:
    """A msgspec JSON Schema as one Foxglove loads: the root type inlined (no ``$ref``), a
    ``type`` on every property, objects with ``properties``, nullable fields as their type;
    a property Foxglove cannot type (a tuple, ``Any``, a union) is left out."""
    defs = schema.get("$defs", {})
    root = _node(schema, defs)
    if root is None or root.get("type") != "object":
        raise ValueError("the root of a Foxglove schema must be an object")
    return root


def _node(node: dict[str, Any], defs: dict[str, Any]) -> dict[str, Any] | None:
    if "$ref" in node:
        return _node(defs[node["$ref"].rsplit("/", 1)[-1]], defs)
    if "anyOf" in node:
        options = [o for o in node["anyOf"] if o.get("type") != "null"]
        rest = {k: v for k, v in node.items() if k not in ("anyOf", "default")}
        return _node({**rest, **options[0]}, defs) if len(options) == 1 else None
    out = {k: v for k, v in node.items() if k not in ("$defs", "default", "prefixItems")}
    kind = node.get("type") or _enum_type(node.get("enum") or [node.get("const")])
    if kind == "object":
        props = {n: p for n, sub in node.get("properties", {}).items()
                 if (p := _node(sub, defs)) is not None}  # fmt: skip
        out["properties"] = props
        if "required" in node:
            out["required"] = [r for r in node["required"] if r in props]
        if isinstance(node.get("additionalProperties"), dict):
            out.pop("additionalProperties")  # a map's values: Foxglove types no map
    elif kind == "array":
        items = node.get("items")
        item = _node(items, defs) if isinstance(items, dict) else None
        if item is None or item["type"] == "array" or "contentEncoding" in item:
            return None
        out["items"] = item
    elif kind not in ("boolean", "string", "number", "integer"):
        return None
    if node.get("contentEncoding", "base64") != "base64":
        return None
    out["type"] = kind
    return out


def _enum_type(values: Sequence[Any]) -> str | None:
    if values and all(isinstance(v, str) for v in values):
        return "string"
    if values and all(isinstance(v, bool) for v in values):
        return "boolean"
    if values and all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return "integer"
    return None


_SCHEMAS: dict[tuple[type[Any], str], bytes] = {}


def schema_of(kind: type[Any], name: str) -> bytes:
    """The loadable JSON Schema of msgspec type ``kind``, titled ``name``, as bytes (made
    once per type)."""
    found = _SCHEMAS.get((kind, name))
    if found is None:
        body = loadable(msgspec.json.schema(kind))
        body["title"] = name
        found = _SCHEMAS[(kind, name)] = msgspec.json.encode(body)
    return found
