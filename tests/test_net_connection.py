"""A server connection's queue and error budget, without a socket (a writer that has no transport)."""

from __future__ import annotations

import asyncio
import json

from dhkit.errors import ProtocolError
from dhkit.net.connection import MAX_ERRORS, MAX_UNREAD_ERRORS, Connection


class Writer:
    def get_extra_info(self, name):
        return ("127.0.0.1", 1)


def connection(queue_size: int = 3) -> Connection:
    return Connection(None, Writer(), queue_size=queue_size)


def lines(c: Connection) -> list:
    return [None if d is None else json.loads(d) for d in c.pending()]


def test_errors_in_a_row_end_with_one_fatal_error_and_nothing_after():
    async def main():
        c = connection()
        for _ in range(MAX_ERRORS - 1):
            assert c.error(ProtocolError("bad", field="x"))
        assert not c.closing and c.errors_in_a_row == MAX_ERRORS - 1
        assert c.error(ProtocolError("bad", field="x"))
        got = lines(c)
        assert got[-1] is None and got[-2]["fatal"] and "errors in a row" in got[-2]["message"]
        assert c.closing and c.why.startswith("too many errors")
        assert not c.error("more")  # closing: nothing more is queued, nor counted
        c.send({"type": "command"})
        assert lines(c) == got

    asyncio.run(main())


def test_unread_errors_are_bounded_too():
    async def main():
        c = connection()
        for _ in range(MAX_UNREAD_ERRORS):
            c.error("bad")
            c.errors_in_a_row = 0  # valid messages between them: only the unread ones count
        assert c.closing and lines(c)[-2]["fatal"]

    asyncio.run(main())


def test_a_fatal_error_closes_after_it_is_sent_and_the_queue_drains_in_order():
    async def main():
        c = connection(queue_size=2)
        c.send({"i": 0})
        c.error("refused", fatal=True)
        assert [m and m.get("i", m.get("message")) for m in lines(c)] == [0, "refused", None]
        assert [await c.next_message() for _ in range(3)][-1] is None

    asyncio.run(main())
