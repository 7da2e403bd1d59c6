"""What Foxglove's JSON-schema reader accepts, and messages seen with their nulls taken out.

The rules are those of ``parseJsonSchema`` in Foxglove's ``mcap-support`` package: the
root and every nested object ``"type": "object"`` with ``properties``; every property one
type string; an array's ``items`` one type string, not ``array``; no ``contentEncoding``
but base64. It throws (and the channel fails to load) on anything else, a type list such
as ``["number", "null"]`` or a missing type included.
"""

from __future__ import annotations

from typing import Any

FIELD_TYPES = {"boolean", "string", "number", "integer", "object", "array"}


def assert_foxglove_reads(schema: dict[str, Any], where: str = "root") -> None:
    assert schema.get("type") == "object", f"{where}: type {schema.get('type')!r}, not 'object'"
    assert isinstance(schema.get("properties"), dict), f"{where}: no properties"
    for name, field in schema["properties"].items():
        path = f"{where}.{name}"
        kind = field.get("type")
        assert kind in FIELD_TYPES, f"{path}: type {kind!r}"
        assert field.get("contentEncoding") in (None, "base64"), path
        if kind == "object":
            assert_foxglove_reads(field, path)
        elif kind == "array":
            items = field.get("items")
            assert isinstance(items, dict) and items.get("type") in FIELD_TYPES - {"array"}, f"{path}: items {items!r}"
            if items["type"] == "object":
                assert_foxglove_reads(items, path + "[]")


def without_nulls(value: Any) -> Any:
    """``value`` with every null member of an object and every null array item removed."""
    if isinstance(value, dict):
        return {k: without_nulls(v) for k, v in value.items() if v is not None}
    if isinstance(value, list):
        return [without_nulls(v) for v in value if v is not None]
    return value
