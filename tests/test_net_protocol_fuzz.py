"""Property tests (hypothesis) over the protocol parser: random JSON values and structures, random
bytes, huge numbers, deep nesting. Only :class:`ProtocolError` (or a valid message), never another
exception, never a hang. The example count is bounded so the suite stays fast; the deadline is a bound
for a hang (a case takes well under a millisecond), not a timing assertion."""

from __future__ import annotations

import json
from datetime import timedelta

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dhkit.errors import ProtocolError
from dhkit.net import protocol as proto

SETTINGS = settings(
    max_examples=100, deadline=timedelta(seconds=2), suppress_health_check=[HealthCheck.too_slow], derandomize=True
)
DIMS = proto.Dimensions(
    n=4,
    m=1,
    lower=(-3.0, -0.3, -2.6, 0.0),
    upper=(3.0, 1.4, 0.3, 8.0),
    names=("a", "b", "c", "d"),
    sub_lower=(1.0,),
    sub_upper=(40.0,),
    sub_names=("rope",),
)
MESSAGES = (proto.Hello, proto.InputMsg, proto.StateMsg, proto.MappingMsg, proto.Ping, proto.Bye)
FIELDS = ["type", "version", "role", "token", "takeover", "feedback", "name", "axes", "buttons", "sub", "mode",
          "chain", "seq", "theta_a", "thetadot_a", "theta_sub_a", "thetadot_sub_a", "k_p", "x_w", "k_v", "id"]

numbers = st.one_of(
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=False, allow_infinity=False),
    st.sampled_from([0, 1, -1, 0.5, 1e308, -1e308, 2**53 + 1, 1e-320]),
)
scalars = st.one_of(st.none(), st.booleans(), numbers, st.text(max_size=30), st.sampled_from(proto.CLIENT_TYPES))
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=8), st.dictionaries(st.sampled_from(FIELDS) | st.text(max_size=8), inner, max_size=8)
    ),
    max_leaves=40,
)
small = st.one_of(scalars, st.lists(st.one_of(numbers, st.booleans()), max_size=8), st.lists(scalars, max_size=3))
messages = st.builds(
    lambda kind, rest: {**rest, "type": kind},
    st.sampled_from(proto.CLIENT_TYPES),
    st.dictionaries(st.sampled_from(FIELDS[1:]), small, max_size=6),
)


def parses_or_refuses(line: bytes) -> None:
    try:
        msg = proto.parse_line(line, DIMS)
    except ProtocolError as exc:
        assert str(exc)  # a message a user can read
        return
    assert isinstance(msg, MESSAGES)


@SETTINGS
@given(messages)
def test_random_messages_of_every_type(obj):
    parses_or_refuses(json.dumps(obj).encode())


@SETTINGS
@given(values)
def test_random_json_values(obj):
    parses_or_refuses(json.dumps(obj).encode())


@SETTINGS
@given(st.binary(max_size=300))
def test_random_bytes(data):
    parses_or_refuses(data)


@SETTINGS
@given(st.binary(max_size=40), st.binary(max_size=40), st.sampled_from(FIELDS))
def test_random_bytes_inside_a_valid_message(before, after, field):
    parses_or_refuses(b'{"type": "input", "' + field.encode() + b'": ' + before + b', "axes": [0]' + after + b"}")


@SETTINGS
@given(st.integers(min_value=1, max_value=3000), st.sampled_from([b"[", b'{"a":', b'{"type": "input", "axes": [']))
def test_deep_nesting(depth, opener):
    parses_or_refuses(opener * depth)


@SETTINGS
@given(st.integers(min_value=1, max_value=6000), st.sampled_from(["axes", "seq", "version", "id", "k_p"]))
def test_huge_numbers(digits, field):
    value = "9" * digits
    body = f"[{value}]" if field in ("axes", "k_p") else value
    parses_or_refuses(f'{{"type": "{"input" if field in ("axes", "seq") else "hello"}", "{field}": {body}}}'.encode())
    parses_or_refuses(f'{{"type": "state", "theta_a": [0, 0, 0, 1e{value[:400]}]}}'.encode())


def test_an_integer_longer_than_pythons_limit_is_a_protocol_error():
    """Found by the fuzzing: json.loads raises ValueError (not JSONDecodeError) for > 4300 digits."""
    for line in (b"1" * 5000, b'{"type": "input", "axes": [' + b"1" * 5000 + b"]}"):
        try:
            proto.parse_line(line, DIMS)
        except ProtocolError as exc:
            assert "too long" in str(exc)
        else:
            raise AssertionError("accepted")
