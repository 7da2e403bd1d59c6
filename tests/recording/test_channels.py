"""Schemas and JSON of the channels, without a writer process."""

from __future__ import annotations

import json
import math

import jsonschema
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from recording_schema_rules import assert_foxglove_reads, without_nulls

from cabs_rig.can.codec import Codec
from cabs_rig.recording.channels import SignalsChannel, encode_json, infer_schema, record_schema

json_scalars = st.none() | st.booleans() | st.integers(-(2**63), 2**63) | st.floats(allow_nan=False) | st.text()
json_values = st.recursive(json_scalars, lambda inner: st.lists(inner, max_size=4)
                           | st.dictionaries(st.text(max_size=5), inner, max_size=4), max_leaves=20)
messages = st.dictionaries(st.text(max_size=8), json_values, max_size=6)


@given(messages)
def test_an_inferred_schema_is_readable_by_foxglove_and_fits_its_message(message: dict) -> None:
    schema = record_schema("/t", message)
    jsonschema.Draft202012Validator.check_schema(schema)
    assert_foxglove_reads(schema)
    jsonschema.validate(without_nulls(json.loads(encode_json(message))), schema)


awkward = st.floats() | st.sampled_from([np.float64(1.5), np.float32(0.25), np.int64(-3), b"\x00\xfe", {3, 1}])
any_values = st.recursive(json_scalars | awkward, lambda inner: st.lists(inner, max_size=4) | st.tuples(inner, inner)
                          | st.dictionaries(st.text(max_size=5), inner, max_size=4), max_leaves=20)


@given(any_values)
def test_the_prebuilt_json_encoder_writes_what_jsonencoder_writes(value: object) -> None:
    # encode_json calls the C encoder it made once; JSONEncoder.encode (the reference) builds
    # it anew each call: the same bytes, NaN and infinities as null, numpy values plain
    from cabs_rig.recording.channels import _ENCODER, json_ready

    try:
        want = _ENCODER.encode(value).encode()
    except ValueError:
        want = _ENCODER.encode(json_ready(value)).encode()
    assert encode_json(value) == want


def test_inference_rules() -> None:
    assert infer_schema(True) == {"type": "boolean"} and infer_schema(1) == {"type": "number"}
    assert infer_schema(None) is None and infer_schema([]) is None and infer_schema([1, "a"]) is None
    assert infer_schema([[1]]) is None  # Foxglove has no arrays of arrays
    assert infer_schema([1, 2.5, None]) == {"type": "array", "items": {"type": "number"}}
    merged = infer_schema([{"a": 1}, {"b": "x"}, {"a": "clash"}])
    assert merged == {"type": "array", "items": {"type": "object", "properties": {"b": {"type": "string"}},
                                                 "additionalProperties": True}}
    assert record_schema("/t", {"x": None})["properties"] == {}
    with pytest.raises(TypeError):
        infer_schema(object())


def test_json_of_awkward_values() -> None:
    assert json.loads(encode_json({"n": math.nan, "i": [math.inf, 1.0]})) == {"n": None, "i": [None, 1.0]}
    assert json.loads(encode_json({"f": np.float32(0.5), "a": np.arange(3), "b": b"\x01\xff", "s": {2, 1}})) == {
        "f": 0.5, "a": [0, 1, 2], "b": "01ff", "s": [1, 2]}
    assert json.loads(encode_json({"nan32": np.float32("nan")})) == {"nan32": None}
    with pytest.raises(TypeError):
        encode_json({"c": 1j})


def test_signals_schemas_of_the_dbc(codec: Codec) -> None:
    for mc in codec.messages.values():
        sc = SignalsChannel(mc)
        assert sc.topic == f"/signals/{mc.name}"
        assert_foxglove_reads(sc.schema)
        jsonschema.Draft202012Validator.check_schema(sc.schema)
    status = SignalsChannel(codec.message("RigStatus")).schema["properties"]
    states = ["idle", "armed", "run", "safe", "fault", "check", "not_available"]
    assert status["rig_state_name"]["enum"] == sorted(states)
    assert status["fault_bits_names"]["type"] == "array" and "fault_bits_name" not in status
    assert status["cbd_temp_c"]["type"] == "number" and status["rig_state"]["type"] == "integer"
    assert "degC" in status["cbd_temp_c"]["description"]
