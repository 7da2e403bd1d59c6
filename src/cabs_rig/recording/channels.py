"""What goes on each channel of a recording: the message dicts, their JSON and JSON schemas.

The layout is documented in :mod:`cabs_rig.recording.layout`; this module builds it. It
runs in the writer process (and in tests), never in the real-time loop.

The schemas are written for Foxglove's JSON-schema reader (``parseJsonSchema`` in
Foxglove's ``mcap-support`` package): the root an ``object``, every property one
``type`` string of ``boolean``, ``string``, ``number``, ``integer``, ``object`` or
``array``, every array's ``items`` one of those but ``array``. It fails a whole channel on
a type list like ``["number", "null"]``, so nullability is not in the types: any field
may be ``null`` (not available, not finite, or ``None`` from the loop).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from json.encoder import c_make_encoder, encode_basestring_ascii  # type: ignore[attr-defined]
from typing import Any

from cabs_rig.can.codec import Decoded, MessageCodec
from cabs_rig.recording import layout

__all__ = ["SignalsChannel", "encode_json", "frame_message", "frame_schema", "infer_schema", "json_ready"]

JsonSchema = dict[str, Any]


def _json_default(obj: object) -> object:
    # numpy scalars and arrays (and anything else with the same protocol)
    for attr in ("tolist", "item"):
        method = getattr(obj, attr, None)
        if callable(method):
            return method()
    if isinstance(obj, (bytes, bytearray, memoryview)):
        return bytes(obj).hex()
    if isinstance(obj, (set, frozenset)):
        return sorted(obj, key=repr)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


_ENCODER = json.JSONEncoder(separators=(",", ":"), allow_nan=False, default=_json_default)
# The same encoder's C core, made once: ``JSONEncoder.encode`` builds it (and a dict for
# finding cycles, and a closure) anew on every call, a third of the writer's JSON time
# (11 messages a cycle). Same arguments as ``_ENCODER`` but no cycle check (a message is a
# tree; a cycle would end in RecursionError instead of ValueError), so it keeps no state
# between calls. Without the C module (another Python): ``_ENCODER.encode``.
_C_ENCODE: Any = None if c_make_encoder is None else c_make_encoder(
    None, _json_default, encode_basestring_ascii, None, ":", ",", False, False, False)


def json_ready(obj: Any) -> Any:
    """``obj`` for strict JSON: every non-finite float ``None`` (JSON has no NaN), keys
    strings, numpy values plain numbers and lists, bytes hex, sets sorted lists; raises
    :class:`TypeError` for anything else JSON cannot carry."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k): json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_ready(v) for v in obj]
    converted = _json_default(obj) if not isinstance(obj, (str, int, bool, type(None))) else obj
    return converted if converted is obj else json_ready(converted)


def encode_json(obj: Any) -> bytes:
    """Compact UTF-8 JSON of ``obj``; NaN and infinities become ``null``, numpy values plain.

    Raises :class:`TypeError` for a value JSON cannot carry.
    """
    try:
        if _C_ENCODE is None:
            return _ENCODER.encode(obj).encode()
        return "".join(_C_ENCODE(obj, 0)).encode()
    except ValueError:  # a non-finite float somewhere: rare, so only then walk the tree
        return _ENCODER.encode(json_ready(obj)).encode()


def infer_schema(value: Any) -> JsonSchema | None:
    """A permissive JSON schema for values shaped like ``value`` (a decoded JSON value).

    One ``type`` per field, as Foxglove's JSON-schema reader demands (it rejects type
    lists such as ``["number", "null"]``, a missing type, and arrays of arrays), so:
    numbers are ``number`` (an int now may be a float later), objects list the
    properties seen and allow others, an array's items are described by what all of
    them share (objects: the union of their keys). A value whose type cannot be told or
    said that way (``null``, an empty or mixed array, an array of arrays) gives ``None``:
    the caller leaves the property out (``additionalProperties`` allows it). Any field
    may be ``null`` in a message. Raises :class:`TypeError` for a value that is not JSON.
    """
    return _shared_schema([value])


def _shared_schema(values: list[Any]) -> JsonSchema | None:
    """The one schema that every non-null value of ``values`` fits, or ``None``."""
    values = [v for v in values if v is not None]
    for v in values:
        if not isinstance(v, (bool, int, float, str, Mapping, list, tuple)):
            raise TypeError(f"{type(v).__name__} is not a JSON value")
    if not values:
        return None
    if all(isinstance(v, Mapping) for v in values):
        props: dict[str, JsonSchema] = {}
        for key in dict.fromkeys(k for v in values for k in v):
            sub = _shared_schema([v[key] for v in values if key in v])
            if sub is not None:
                props[str(key)] = sub
        return {"type": "object", "properties": props, "additionalProperties": True}
    if all(isinstance(v, (list, tuple)) for v in values):
        items = _shared_schema([item for v in values for item in v])
        if items is None or items["type"] == "array":
            return None
        return {"type": "array", "items": items}
    if all(isinstance(v, bool) for v in values):
        return {"type": "boolean"}
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return {"type": "number"}
    if all(isinstance(v, str) for v in values):
        return {"type": "string"}
    return None


def record_schema(topic: str, first_message: Any) -> JsonSchema:
    """The schema of a JSON channel the loop records, inferred from its first message."""
    # plain JSON values, but NaN kept as a float: it says the field is a number
    schema = infer_schema(json.loads(json.dumps(first_message, default=_json_default)))
    if schema is None or schema["type"] != "object":
        schema = {"type": "object", "properties": {}, "additionalProperties": True}
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": topic, **schema}


def frame_schema(topic: str) -> JsonSchema:
    """The schema of ``/can/tx`` and ``/can/rx``."""
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": topic,
        "type": "object",
        "properties": {
            "timestamp_ns": {"type": "integer", "description": "ns since the Unix epoch (UTC)"},
            "arbitration_id": {"type": "integer"},
            "is_extended_id": {"type": "boolean"},
            "dlc": {"type": "integer"},
            "data": {"type": "string", "description": "payload, lower-case hex"},
            "name": {"type": "string", "description": "DBC message, null if unknown"},
        },
        "required": [k for k in layout.FRAME_KEYS if k != "name"],  # the rest is never null
        "additionalProperties": True,
    }


def frame_message(timestamp_ns: int, arbitration_id: int, is_extended_id: bool, dlc: int,
                  data: bytes, name: str | None) -> dict[str, Any]:
    """A raw-frame message (``/can/tx``, ``/can/rx``)."""
    return {"timestamp_ns": timestamp_ns, "arbitration_id": arbitration_id,
            "is_extended_id": is_extended_id, "dlc": dlc, "data": data.hex(), "name": name}


def _is_bit_table(choices: Mapping[int, str], raw_na: int) -> bool:
    keys = [k for k in choices if k != raw_na]
    return len(keys) >= 2 and all(k > 0 and k & (k - 1) == 0 for k in keys)


class SignalsChannel:
    """``/signals/<message>`` of one DBC message: its topic, schema and message dicts."""

    def __init__(self, codec: MessageCodec) -> None:
        self.codec = codec
        self.topic = layout.signals_topic(codec.name)
        # (signal, value table, is a bit-field table, the all-ones "not available" raw value)
        self._tables = tuple(
            (sp.name, sp.choices, _is_bit_table(sp.choices, sp.raw_na), sp.raw_na)
            for sp in codec.signals.values() if sp.choices
        )
        self.schema = self._schema()

    def _schema(self) -> JsonSchema:
        props: dict[str, JsonSchema] = {}
        for sp in self.codec.signals.values():
            desc = " ".join(p for p in (f"[{sp.unit}]" if sp.unit else "", sp.comment) if p)
            desc = f"{desc} (null when not available)" if desc else "null when not available"
            props[sp.name] = {"type": "integer" if sp.is_integer else "number", "description": desc}
        for name, choices, bits, _ in self._tables:
            if bits:
                props[name + layout.BITS_SUFFIX] = {
                    "type": "array", "items": {"type": "string"},
                    "description": f"names of the set bits of {name} (null when not available)"}
            else:
                props[name + layout.NAME_SUFFIX] = {
                    "type": "string", "enum": sorted(set(choices.values())),
                    "description": f"value-table name of {name} (null when not available or not in the table)"}
        props["counter"] = {"type": "integer", "description": "E2E counter"}
        props["crc_ok"] = {"type": "boolean", "description": "E2E CRC verdict"}
        props["not_available"] = {"type": "array", "items": {"type": "string"}}
        props["out_of_range"] = {"type": "array", "items": {"type": "string"}}
        return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": self.topic,
                "description": self.codec.comment or self.codec.name, "type": "object",
                "properties": props, "required": ["counter", "crc_ok", "not_available", "out_of_range"],
                "additionalProperties": True}

    def message(self, decoded: Decoded) -> dict[str, Any]:
        """The signals message of one decoded frame."""
        values = decoded.values
        msg: dict[str, Any] = {name: values.get(name) for name in self.codec.signal_names}
        for name, choices, bits, raw_na in self._tables:
            raw = values.get(name)
            if bits:
                msg[name + layout.BITS_SUFFIX] = (
                    None if raw is None else [choices[b] for b in sorted(choices) if b != raw_na and b & int(raw)])
            else:
                msg[name + layout.NAME_SUFFIX] = None if raw is None else choices.get(int(raw))
        msg["counter"] = decoded.counter
        msg["crc_ok"] = decoded.crc_ok
        msg["not_available"] = sorted(decoded.not_available)
        msg["out_of_range"] = sorted(decoded.out_of_range)
        return msg
