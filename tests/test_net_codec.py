"""The line format: orjson's fast path and the standard library's give the same value or the same error."""

from __future__ import annotations

import pytest

from dhkit.errors import ProtocolError
from dhkit.net import codec

LINES = [
    b'{"type": "input", "seq": 3, "axes": [0.1, -0.2, 0.3]}',
    b' {"a": 1} ',
    b'{"a": 1, "a": 2}',  # the last of a repeated key
    b'{"a": NaN}',
    b'{"a": -Infinity}',
    b'[1, 2]',
    b'{"a": 1e400}',  # the standard library reads inf (the fields refuse it later)
    b'{"a": "\\ud800"}',  # a lone surrogate escape: the standard library takes it
    b'\xff{"a": 1}',
    b'{"a": 123456789012345678901234567890}',  # beyond 64 bits: kept an exact integer
    b'{"a": 18446744073709551615}',
    b'{"a": ' + b"9" * 5000 + b"}",
    b"[" * 3000 + b"]" * 3000,
    b'{"a": 1}x',
    b'{"a": "\x01"}',
    b'{"a": 1',
]


def outcome(decode, line):
    try:
        return "value", decode(line)
    except ProtocolError as exc:
        return "error", str(exc)


@pytest.mark.parametrize("line", LINES)
def test_the_fast_path_decodes_as_the_standard_library_does(line):
    fast, slow = outcome(codec.decode_line, line), outcome(codec._decode_slowly, line)
    assert fast == slow
    if fast[0] == "value" and "123456789012345678901234567890" in line.decode("utf-8", "replace"):
        assert isinstance(fast[1]["a"], int)
