"""Message validation: every malformed case is a ProtocolError that names the field."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dhkit.control import ControlInput
from dhkit.errors import ProtocolError
from dhkit.net import codec
from dhkit.net import protocol as proto

DIMS = proto.Dimensions(n=4, m=1)  # the knuckle crane: 4 arm joints, a 1-joint winch
ARM_ONLY = proto.Dimensions(n=5, m=0)


def parse(obj, dims=DIMS):
    line = obj if isinstance(obj, bytes) else json.dumps(obj).encode()
    return proto.parse_line(line, dims)


def test_valid_messages():
    hello = parse({"type": "hello", "version": 1, "role": "view", "feedback": False, "name": "x"})
    assert hello == proto.Hello(role="view", version=1, feedback=False, name="x")
    msg = parse(
        {
            "type": "input",
            "seq": 3,
            "axes": [0.5, -1, 0],
            "buttons": [True, 0],
            "sub": [0.2],
            "mode": "velocity",
            "chain": "end_effector",
        }
    )
    assert msg.seq == 3 and msg.input.buttons == (True, False) and msg.input.mode == "velocity"
    np.testing.assert_array_equal(msg.input.axes, [0.5, -1.0, 0.0])
    state = parse({"type": "state", "theta_a": [0, 0, 0, 1], "theta_sub_a": [2.0]})
    assert state.theta_a.shape == (4,) and state.theta_sub_a.tolist() == [2.0] and state.thetadot_a is None
    assert parse({"type": "mapping", "k_p": 2, "x_w": [1, 2, 3]}).changes["k_p"] == 2.0
    assert parse({"type": "ping", "id": 7}).id == 7
    assert isinstance(parse({"type": "bye"}), proto.Bye)
    # Unknown fields are ignored (forward compatibility); an empty axes list is a released stick.
    assert parse({"type": "input", "axes": [], "future": 1}).input.axes.shape == (0,)


@pytest.mark.parametrize(
    "line,field,match",
    [
        (b"{not json", None, "malformed JSON"),
        (b"\xff\xfe{}", None, "not UTF-8"),
        (b"[1, 2]", None, "JSON object"),
        (b'{"type": "input", "axes": [NaN]}', None, "NaN is not allowed"),
        (b'{"type": "input", "axes": [Infinity]}', None, "Infinity is not allowed"),
        (b'{"type": "input", "axes": [1e999]}', "axes[0]", "finite"),
        (b'{"axes": [0]}', "type", "missing"),
        (b'{"type": 5}', "type", "unknown message type"),
        (b'{"type": "launch"}', "type", "unknown message type"),
        (b'{"type": "hello", "role": "input"}', "version", "missing"),
        (b'{"type": "hello", "version": 2, "role": "input"}', "version", "not supported"),
        (b'{"type": "hello", "version": "1", "role": "input"}', "version", "integer"),
        (b'{"type": "hello", "version": 1}', "role", "missing"),
        (b'{"type": "hello", "version": 1, "role": "admin"}', "role", "not a role"),
        (b'{"type": "hello", "version": 1, "role": "input", "token": 5}', "token", "string"),
        (b'{"type": "hello", "version": 1, "role": "input", "takeover": "yes"}', "takeover", "true or false"),
        (b'{"type": "input"}', "axes", "missing"),
        (b'{"type": "input", "axes": 0.5}', "axes", "list of numbers"),
        (b'{"type": "input", "axes": [0.5, "a"]}', "axes[1]", "number"),
        (b'{"type": "input", "axes": [true]}', "axes[0]", "number"),
        (b'{"type": "input", "axes": [1.5]}', "axes[0]", "outside"),
        (b'{"type": "input", "axes": [' + b",".join([b"0"] * 17) + b"]}", "axes", "17 values"),
        (b'{"type": "input", "axes": [0], "buttons": 1}', "buttons", "list"),
        (b'{"type": "input", "axes": [0], "buttons": [2]}', "buttons[0]", "0/1"),
        (b'{"type": "input", "axes": [0], "sub": [0, 0]}', "sub", "2 values; expected 1"),
        (b'{"type": "input", "axes": [0], "mode": "turbo"}', "mode", "not a mode"),
        (b'{"type": "input", "axes": [0], "chain": "leg"}', "chain", "not a chain"),
        (b'{"type": "input", "axes": [0], "seq": 1.5}', "seq", "integer"),
        (b'{"type": "state"}', "theta_a", "missing"),
        (b'{"type": "state", "theta_a": [0, 0, 0]}', "theta_a", "3 values; expected 4"),
        (b'{"type": "state", "theta_a": [0, 0, 0, null]}', "theta_a[3]", "number"),
        (b'{"type": "state", "theta_a": [0, 0, 0, 0], "thetadot_a": [0]}', "thetadot_a", "expected 4"),
        (b'{"type": "state", "theta_a": [0, 0, 0, 0], "theta_sub_a": [0, 1]}', "theta_sub_a", "expected 1"),
        (b'{"type": "mapping"}', "k_p", "at least one"),
        (b'{"type": "mapping", "k_p": -1}', "k_p", ">= 0"),
        (b'{"type": "mapping", "x_w": [1, 2]}', "x_w", "expected 3"),
        (b'{"type": "ping", "id": {"a": 1}}', "id", "string or a number"),
    ],
)
def test_malformed_messages_name_the_field(line, field, match):
    with pytest.raises(ProtocolError, match=match) as info:
        proto.parse_line(line, DIMS)
    assert info.value.field == field
    err = proto.error_message(info.value)
    assert err["type"] == "error" and err["field"] == field and match.split()[0] in err["message"]


def test_sub_chain_fields_on_a_robot_without_one():
    with pytest.raises(ProtocolError) as info:
        parse({"type": "input", "axes": [0], "sub": [0.1]}, ARM_ONLY)
    assert info.value.field == "sub"
    with pytest.raises(ProtocolError) as info:
        parse({"type": "input", "axes": [0], "chain": "end_effector"}, ARM_ONLY)
    assert info.value.field == "chain"
    with pytest.raises(ProtocolError) as info:
        parse({"type": "state", "theta_a": [0] * 5, "theta_sub_a": [1]}, ARM_ONLY)
    assert info.value.field == "theta_sub_a"


def test_line_limit_and_nesting():
    with pytest.raises(ProtocolError, match="over the limit"):
        codec.decode_line(b" " * (codec.MAX_LINE + 1))
    with pytest.raises(ProtocolError):
        codec.decode_line(b"[" * 100000 + b"]" * 100000)


def test_encode_round_trip_is_strict_json():
    s = ControlInput(axes=[0.1, -0.2, 0.3], buttons=(True,), sub=[0.5], mode="velocity")
    line = codec.encode(proto.input_message(s, seq=9))
    assert line.endswith(b"\n") and b"\n" not in line[:-1]
    back = proto.parse_line(line[:-1], DIMS)
    assert back.seq == 9 and back.input.sub.tolist() == [0.5] and back.input.buttons == (True,)
    assert json.loads(codec.encode({"x": float("nan"), "y": np.float32(1.5)})) == {"x": None, "y": 1.5}
