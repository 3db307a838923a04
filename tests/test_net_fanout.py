"""Fan-out, caps, TLS and tokens: the driving view gets every tick whatever the watchers do, watchers get
a bounded rate, connections are capped, a gone client is forgotten at once, TLS and slowed wrong tokens.
Real sockets on 127.0.0.1, ephemeral ports; counts of ticks, never wall-clock assertions."""

from __future__ import annotations

import asyncio
import json
import logging
import socket
import time

import pytest
from netutil import make_certificate, run, server_for

from dhkit.errors import InvalidParameterError
from dhkit.net import auth, codec, fanout
from dhkit.net import protocol as proto
from dhkit.net.clients import ConnectionRefused, InputClient, ViewClient
from dhkit.net.server import ServerConfig

WAIT = 20.0


async def until(predicate, timeout: float = WAIT):
    async def poll():
        while not predicate():
            await asyncio.sleep(0.01)

    await asyncio.wait_for(poll(), timeout)


async def raw_view(server, *, feedback=False, name="watcher", small_buffer=False):
    sock = socket.socket()
    if small_buffer:  # a reader that stops reading fills its buffers in a moment
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.connect(server.address)
    reader, writer = await asyncio.open_connection(sock=sock)
    writer.write(codec.encode({"type": "hello", "version": 1, "role": "view", "feedback": feedback, "name": name}))
    await writer.drain()
    return reader, writer


async def count_commands(reader, seqs: list):
    while True:
        line = await reader.readline()
        if not line:
            return
        msg = json.loads(line)
        if msg["type"] == "command":
            seqs.append(msg["seq"])


def test_the_driving_view_gets_every_tick_and_each_tick_is_serialised_once(youbot, monkeypatch):
    encoded = []
    real_encode = codec.encode
    monkeypatch.setattr(codec, "encode", lambda m: encoded.append(m.get("type")) or real_encode(m))

    async def main():
        async with server_for(youbot, rate=100.0, watch_rate=10.0) as server:
            driving = ViewClient(youbot, *server.address, keep_history=True, name="robot")
            await driving.connect()
            task = asyncio.create_task(driving.run())
            await until(lambda: server.session.state_from is not None)
            readers = [await raw_view(server) for _ in range(30)]
            stuck = [await raw_view(server, name="never reads") for _ in range(10)]  # never read
            counts = [[] for _ in readers]
            tasks = [asyncio.create_task(count_commands(r, c)) for (r, _), c in zip(readers, counts)]
            await until(lambda: len(server.session.views) == 41)
            first = server.session.seq
            encoded.clear()
            async with InputClient(*server.address) as client:
                await client.run(lambda t: proto.ControlInput(axes=(0.2, 0.0, 0.1)), rate=100.0, duration=2.0)
            ticks = server.session.seq - first
            await until(lambda: driving.commands and driving.last_command.seq >= server.session.seq)
            task.cancel()
            for t in tasks:
                t.cancel()
            for _, w in readers + stuck:
                w.close()
            seqs = [m["seq"] for _, m in driving.received]
            assert seqs == list(range(seqs[0], seqs[-1] + 1)), "the driving view missed a tick"
            assert ticks > 50
            assert encoded.count("command") == ticks  # once per tick, not once per view
            every = server.config.watch_every
            assert every == 10
            for c in counts:  # each watcher: one tick in ten, spread over the ticks
                got = [s for s in c if s > first]
                assert got and all(s % every == got[0] % every for s in got)
                assert len(got) <= ticks // every + 1
            assert len({c[-1] % every for c in counts if c}) > 1  # phases differ
            await driving.close()

    run(main())


def test_the_connection_cap_refuses_the_rest_with_an_error(youbot):
    async def main():
        async with server_for(youbot, max_clients=3) as server:
            held = [await raw_view(server) for _ in range(3)]
            await until(lambda: len(server._clients) == 3)
            reader, writer = await asyncio.open_connection(*server.address)
            msg = json.loads(await asyncio.wait_for(reader.readline(), WAIT))
            assert msg["type"] == "error" and msg["fatal"] and "full: 3 connections" in msg["message"]
            assert await asyncio.wait_for(reader.readline(), WAIT) == b""  # and closed
            with pytest.raises(ConnectionRefused, match="full"):
                await ViewClient(youbot, *server.address).connect()
            held[0][1].close()
            await until(lambda: len(server._clients) == 2)
            view = ViewClient(youbot, *server.address)
            await view.connect()  # room again
            await view.close()
            for _, w in held[1:]:
                w.close()
            assert server.stats["full"] == 2

    run(main())


def test_a_gone_client_is_forgotten_at_once_and_logged_once_with_who_and_why(youbot, caplog):
    async def main():
        async with server_for(youbot) as server:
            view = ViewClient(youbot, *server.address, name="robot")
            await view.connect()
            await until(lambda: server.session.state_from is not None)
            watcher = ViewClient(youbot, *server.address, feedback=False, name="w")
            await watcher.connect()
            statuses = []
            watcher.on_status = statuses.append
            task = asyncio.create_task(watcher.run())
            view._conn.writer.transport.abort()  # as a process killed: no bye
            await until(lambda: server.session.state_from is None and len(server.session.views) == 1)
            await until(lambda: any(s["event"] == "view_disconnected" for s in statuses))
            await until(lambda: watcher.last_command is not None and watcher.last_command.reason == "no driving view")
            task.cancel()
            await watcher.close()

    with caplog.at_level(logging.INFO, logger="dhkit.net.server"):
        run(main())
    left = [r.message for r in caplog.records if "(view 'robot')" in r.message and "left" in r.message]
    assert len(left) == 1, left
    assert "127.0.0.1:" in left[0] and ("closed the connection" in left[0] or "connection lost" in left[0])


def test_a_watcher_that_reads_nothing_is_dropped(youbot, monkeypatch):
    monkeypatch.setattr(fanout, "WATCHER_STALL", 0.2)

    async def main():
        async with server_for(youbot, rate=100.0, watch_rate=100.0) as server:
            view = ViewClient(youbot, *server.address)
            await view.connect()
            task = asyncio.create_task(view.run())
            reader, writer = await raw_view(server, name="stuck", small_buffer=True)
            reader._transport.pause_reading()  # reads nothing: its socket buffers fill
            async with InputClient(*server.address) as client:
                big = proto.ControlInput(axes=(0.5, 0.5, 0.5))

                async def drive():
                    await client.run(lambda t: big, rate=100.0, duration=60.0)

                driving = asyncio.create_task(drive())
                await until(lambda: server.stats["watcher_drops"] == 1, timeout=60.0)
                driving.cancel()
            assert len(server.session.views) == 1 and server.session.views[0] is server.session.state_from
            task.cancel()
            writer.close()
            await view.close()

    run(main(), timeout=90.0)


def test_rates_the_loop_cannot_keep_are_refused_with_the_limit():
    with pytest.raises(InvalidParameterError, match="at most 1000 Hz"):
        ServerConfig(rate=1e9)
    with pytest.raises(InvalidParameterError, match="watch rate"):
        ServerConfig(watch_rate=0)
    with pytest.raises(InvalidParameterError, match="--tls-cert and --tls-key"):
        ServerConfig(tls_cert="c.pem")


def test_tls_with_a_certificate_made_here(youbot, tmp_path):
    cert, key = make_certificate(tmp_path)
    other, _ = make_certificate(tmp_path, "localhost")

    async def main():
        async with server_for(youbot, tls_cert=cert, tls_key=key, token="s3cret") as server:
            view = ViewClient(youbot, *server.address, token="s3cret", tls_ca=cert)
            await view.connect()
            assert view._conn.writer.get_extra_info("ssl_object") is not None
            task = asyncio.create_task(view.run(max_commands=5))
            async with InputClient(*server.address, token="s3cret", tls_ca=cert) as client:
                await client.run(lambda t: proto.ControlInput(axes=(0.1, 0, 0)), rate=50.0, duration=0.5)
            assert await asyncio.wait_for(task, WAIT) == 5
            await view.close()
            with pytest.raises(ConnectionRefused, match="TLS"):  # plain TCP to a TLS port
                await ViewClient(youbot, *server.address, token="s3cret")._conn.open(timeout=2.0)
            with pytest.raises(ConnectionRefused, match="not the one --tls-ca vouches for"):
                await ViewClient(youbot, *server.address, token="s3cret", tls_ca=other).connect()

    run(main())
    with pytest.raises(InvalidParameterError, match="no such file"):
        ServerConfig(tls_cert=str(tmp_path / "none.pem"), tls_key=key).ssl_context()
    with pytest.raises(InvalidParameterError, match="not a PEM"):
        ServerConfig(tls_cert=key, tls_key=cert).ssl_context()


def test_repeated_wrong_tokens_from_one_address_are_slowed_down_and_logged(youbot, caplog):
    async def main():
        async with server_for(youbot, token="right") as server:
            for _ in range(auth.TOKEN_FREE_TRIES + 2):
                with pytest.raises(ConnectionRefused, match="token"):
                    await InputClient(*server.address, token="guess").connect()
            delays = server.gate.delay("127.0.0.1", time.monotonic())
            assert delays == 0.5 * 2**2  # doubling after the free tries: 0.5 s, 1 s, 2 s
            client = InputClient(*server.address, token="right")  # waits too, then gets in
            await client.connect()
            assert server.gate.delay("127.0.0.1", time.monotonic()) == 0  # a right token clears the address
            await client.close()

    with caplog.at_level(logging.WARNING, logger="dhkit.net.server"):
        run(main())
    wrong = [r.message for r in caplog.records if "wrong token" in r.message]
    assert len(wrong) == auth.TOKEN_FREE_TRIES + 2
    assert "4 wrong from 127.0.0.1" in wrong[-1] and "next hellos wait 2 s" in wrong[-1]


def test_takeover_is_what_a_refused_input_is_told_and_the_taken_over_one_hears_by_whom(youbot):
    async def main():
        async with server_for(youbot) as server:
            first = InputClient(*server.address, name="joystick")
            await first.connect()
            with pytest.raises(ConnectionRefused, match="dhkit input --takeover"):
                await InputClient(*server.address).connect()
            second = InputClient(*server.address, takeover=True, name="laptop")
            await second.connect()
            await until(lambda: first.closed_by_server)
            assert "input taken over by 127.0.0.1:" in first.closed_reason
            assert "(input 'laptop')" in first.closed_reason
            await second.close()
            await first.close()

    run(main())


def test_fan_out_decimates_the_watchers_and_drops_one_that_reads_nothing_without_a_socket():
    from dhkit.net.connection import Connection
    from dhkit.net.fanout import WATCHER_QUEUE, WATCHER_STALL, FanOut

    class Writer:
        transport = None

        def get_extra_info(self, name):
            return ("127.0.0.1", 1)

    async def main():
        driving, *watchers = (Connection(None, Writer(), queue_size=64) for _ in range(4))
        for phase, view in enumerate(watchers):
            view.phase = phase
        fan, dropped = FanOut(watch_every=3), []
        for seq in range(1, 13):
            fan.send(b"%d\n" % seq, seq, driving, [driving, *watchers], 0.0, dropped.append)
        assert driving.pending() == [b"%d\n" % s for s in range(1, 13)]  # every tick
        for view in watchers:  # one in three, its phase's, until it is WATCHER_QUEUE behind
            assert view.pending() == [b"%d\n" % s for s in range(1, 13) if s % 3 == view.phase][:WATCHER_QUEUE]
        stuck = watchers[0]
        fan.send(b"15\n", 15, driving, [driving, *watchers], 100.0, dropped.append)  # full: it loses this one
        assert stuck.full_since == 100.0 and not dropped
        while watchers[1].backlog:  # another watcher reads: it stays
            await watchers[1].next_message()
        fan.send(b"18\n", 18, driving, [driving, *watchers], 100.0 + WATCHER_STALL + 1, dropped.append)
        assert dropped == [stuck] and stuck.closing and stuck.why.startswith("dropped: read nothing")
        assert not watchers[1].closing and watchers[1].full_since is None

    run(main())
