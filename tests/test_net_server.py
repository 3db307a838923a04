"""The server over real sockets on 127.0.0.1 (ephemeral ports): handshake, safety, robustness, recording.

Nothing here asserts on wall-clock durations; waits are bounded only so that a broken server fails
the test instead of hanging it.
"""

from __future__ import annotations

import asyncio
import json
import logging
import time

import numpy as np
import pytest
from netutil import run, server_for

from dhkit.control import ControlInput, Controller, Mapping
from dhkit.devices.replay import ReplaySource, read_recording, replay_commands
from dhkit.errors import InvalidParameterError
from dhkit.net import protocol as proto
from dhkit.net.clients import ConnectionRefused, InputClient, ViewClient
from dhkit.net.config import ServerConfig, token_from_env
from dhkit.net.server import ControlServer
from dhkit.solvers.base import Solver

WAIT = 5.0  # [s] upper bound of any wait: only reached when something is broken


class Raw:
    """A bare connection for sending arbitrary bytes and reading the answers."""

    def __init__(self, reader, writer):
        self.reader, self.writer = reader, writer

    @classmethod
    async def open(cls, server, hello: dict | None = None):
        reader, writer = await asyncio.open_connection(*server.address)
        raw = cls(reader, writer)
        if hello is not None:
            await raw.send(hello)
            welcome = await raw.expect("welcome")
            assert welcome["version"] == proto.PROTOCOL_VERSION
        return raw

    async def send(self, data) -> None:
        self.writer.write(data if isinstance(data, bytes) else json.dumps(data).encode() + b"\n")
        await self.writer.drain()

    async def recv(self, timeout: float = WAIT) -> dict | None:
        line = await asyncio.wait_for(self.reader.readline(), timeout)
        return json.loads(line) if line else None

    async def expect(self, kind: str, timeout: float = WAIT, **match) -> dict:
        deadline = time.monotonic() + timeout
        while True:
            msg = await self.recv(max(0.01, deadline - time.monotonic()))
            assert msg is not None, f"connection closed while waiting for {kind}"
            if msg["type"] == kind and all(msg.get(k) == v for k, v in match.items()):
                return msg

    def close(self):
        self.writer.close()


async def until(predicate, timeout: float = WAIT):
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "condition not reached"
        await asyncio.sleep(0.005)


INPUT_HELLO = {"type": "hello", "version": 1, "role": "input"}
VIEW_HELLO = {"type": "hello", "version": 1, "role": "view"}


def test_handshake_and_welcome(knuckle):
    async def main():
        async with server_for(knuckle) as server:
            host, port = server.address
            assert host == "127.0.0.1" and port > 0
            raw = await Raw.open(server)
            await raw.send({"type": "ping", "id": 1})  # before hello: refused, but the connection stays
            err = await raw.expect("error")
            assert err["field"] == "type" and "hello first" in err["message"] and not err["fatal"]
            await raw.send(VIEW_HELLO)
            welcome = await raw.expect("welcome")
            assert welcome["robot"]["name"] == "knuckle" and welcome["robot"]["n"] == 4
            assert welcome["robot"]["sub"]["m"] == 1 and welcome["solver"] == "dls"
            assert welcome["rate"] == 50.0 and welcome["deadman_s"] == 0.25
            assert len(welcome["mapping"]["x_w"]) == 3
            await raw.send({"type": "ping", "id": "abc"})
            assert (await raw.expect("pong"))["id"] == "abc"
            await raw.send(VIEW_HELLO)
            assert "already" in (await raw.expect("error"))["message"]
            raw.close()

    run(main())


def test_every_malformed_message_gets_an_error_and_the_server_keeps_serving(youbot):
    bad_lines = [
        b"{not json\n",
        b"\xff\xfe\n",
        b"[]\n",
        b'{"type":"input","axes":[NaN]}\n',
        b'{"type":"nope"}\n',
        b'{"type":"input"}\n',
        b'{"type":"input","axes":"x"}\n',
        b'{"type":"input","axes":[5]}\n',
        b'{"type":"input","axes":[0],"sub":[0]}\n',
        b'{"type":"state","theta_a":[0]}\n',
        b'{"type":"hello","version":1,"role":"input"}\n',
        b'{"type":"mapping","k_p":-2}\n',
        b"x" * 3000 + b"\n",  # over the 1024-byte limit of this server
    ]

    async def main():
        async with server_for(youbot, max_line=1024) as server:
            view = ViewClient(youbot, *server.address, keep_history=True)
            await view.connect()
            view_task = asyncio.create_task(view.run())
            raw = await Raw.open(server, INPUT_HELLO)
            for line in bad_lines:
                await raw.send(line)
                err = await raw.expect("error")
                assert err["message"] and not err["fatal"], err
            await raw.send(b"y" * 5000)  # a partial line over the limit, then its end
            assert "over the limit" in (await raw.expect("error"))["message"]
            await raw.send(b"zzz\n")
            # The same connection still drives: a valid input produces a command carrying its seq.
            await raw.send({"type": "input", "seq": 42, "axes": [0.01, 0, 0]})
            await until(lambda: any(m.get("input_seq") == 42 for _, m in view.received))
            rng = np.random.default_rng(0)  # seeded garbage: random bytes, deep nesting
            for _ in range(50):
                junk = bytes(rng.integers(0, 256, int(rng.integers(1, 200)), dtype=np.uint8).tolist())
                await raw.send(b"#" + junk.replace(b"\n", b" ") + b"\n")  # "#": never a blank line
                assert (await raw.expect("error"))["field"] is None
            await raw.send(b"[" * 5000 + b"\n")
            assert "over the limit" in (await raw.expect("error"))["message"]
            await raw.send(b"[" * 900 + b"\n")
            assert (await raw.expect("error"))["message"]
            await raw.send({"type": "ping", "id": 2})
            await raw.expect("pong", id=2)
            assert server.stats["errors"] >= len(bad_lines) + 51
            await until(lambda: view.commands > 5)
            assert not view.errors  # the other client never saw any of it
            raw.close()
            view_task.cancel()

    run(main())


def test_role_violations(youbot):
    async def main():
        async with server_for(youbot) as server:
            view = await Raw.open(server, VIEW_HELLO)
            await view.send({"type": "input", "axes": [0]})
            assert (await view.expect("error"))["field"] == "type"
            inp = await Raw.open(server, INPUT_HELLO)
            await inp.send({"type": "state", "theta_a": [0] * 5})
            assert "view" in (await inp.expect("error"))["message"]
            await view.send({"type": "mapping", "k_p": 1})
            assert "driving input" in (await view.expect("error"))["message"]

    run(main())


def test_second_input_is_refused_unless_it_takes_over(youbot):
    async def main():
        async with server_for(youbot) as server:
            first = InputClient(*server.address)
            await first.connect()
            with pytest.raises(ConnectionRefused, match="already driving.*takeover"):
                await InputClient(*server.address).connect()
            assert server.session.driver is not None and server.stats["refused"] == 1
            second = InputClient(*server.address, takeover=True)
            await second.connect()
            await until(lambda: first.closed_by_server)
            assert any(s["event"] == "taken_over" for s in first.statuses)
            await second.send(ControlInput(axes=[0, 0, 0]))
            assert server.session.driver.hello.takeover
            await second.close()

    run(main())


def test_dead_man_holds_and_resumes(youbot):
    async def main():
        async with server_for(youbot, deadman=0.1) as server:
            view = ViewClient(youbot, *server.address, keep_history=True)
            await view.connect()
            view_task = asyncio.create_task(view.run())
            async with InputClient(*server.address) as client:
                await client.send(ControlInput(axes=[0.1, 0, 0], mode="velocity"))
                await until(lambda: any(not m["hold"] for _, m in view.received))
                # ...and then nothing: the dead man holds, and says so to the views.
                await until(lambda: any(s["event"] == "deadman" for s in view.statuses))
                await until(lambda: view.received[-1][1]["hold"])
                last = view.received[-1][1]
                assert last["reason"].startswith("dead man") and not any(last["qdot"])
                theta = view.actuators.theta
                n = view.commands
                await until(lambda: view.commands > n + 3)
                np.testing.assert_array_equal(view.actuators.theta, theta)  # holding still
                await client.send(ControlInput(axes=[0.1, 0, 0], mode="velocity"))
                await until(lambda: any(s["event"] == "resumed" for s in view.statuses))
                await until(lambda: not view.received[-1][1]["hold"])
            # The input client gone: hold, and the views are told.
            await until(lambda: any(s["event"] == "input_disconnected" for s in view.statuses))
            await until(lambda: view.received[-1][1]["reason"] == "no input client")
            view_task.cancel()

    run(main())


def test_view_disconnect_and_resume_from_its_state(youbot):
    async def main():
        async with server_for(youbot) as server:
            view = ViewClient(youbot, *server.address)
            await view.connect()
            await view.run(max_commands=3)
            await view.close()
            ticks = server.stats["ticks"]
            await until(lambda: server.stats["ticks"] > ticks + 3)  # no view: the loop keeps going
            q_elsewhere = youbot.clamp(youbot.home + 0.3)
            async with InputClient(*server.address) as client:
                again = ViewClient(youbot, *server.address, q0=q_elsewhere, keep_history=True)
                await again.connect()
                task = asyncio.create_task(again.run())
                await client.send(ControlInput(axes=[0, 0, 0], mode="velocity"))
                await until(lambda: any(m["input_seq"] is not None for _, m in again.received))
                first_driven = next(m for _, m in again.received if m["input_seq"] is not None)
                np.testing.assert_allclose(first_driven["q"], q_elsewhere, atol=1e-12)  # resumed from there
                task.cancel()

    run(main())


def test_token(youbot, caplog):
    async def main():
        async with server_for(youbot, token="s3cret") as server:
            with pytest.raises(ConnectionRefused, match="token"):
                await InputClient(*server.address).connect()
            with pytest.raises(ConnectionRefused, match="token"):
                await ViewClient(youbot, *server.address, token="guess").connect()
            async with InputClient(*server.address, token="s3cret") as ok:
                assert ok.welcome["robot"]["name"] == "youbot"
            assert server.stats["refused"] == 2

    with caplog.at_level(logging.WARNING, logger="dhkit.net.server"):
        run(main())
    assert sum("refused" in r.message and "token" in r.message for r in caplog.records) == 2


def test_other_hosts_need_a_token(monkeypatch):
    with pytest.raises(InvalidParameterError, match="--token"):
        ServerConfig(host="0.0.0.0")
    with pytest.raises(InvalidParameterError, match="--tls-cert"):  # a token must not travel in clear
        ServerConfig(host="0.0.0.0", token="x")
    assert ServerConfig(host="0.0.0.0", token="x", tls_cert="c.pem", tls_key="k.pem").token == "x"
    assert ServerConfig(host="localhost").token is None
    monkeypatch.setenv("DHKIT_TOKEN", "from-env")
    assert token_from_env(None) == "from-env" and token_from_env("cli") == "cli"


def test_stuck_view_does_not_slow_the_others(youbot):
    async def main():
        async with server_for(youbot, rate=200.0, view_queue=4) as server:
            stuck = await Raw.open(server, VIEW_HELLO)  # says hello, then never reads
            good = ViewClient(youbot, *server.address, keep_history=True)
            await good.connect()
            task = asyncio.create_task(good.run())
            await until(lambda: good.commands > 150)
            seqs = [m["seq"] for _, m in good.received]
            assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # the good view missed nothing
            task.cancel()
            stuck.close()

    run(main())


def test_view_queue_drops_oldest():
    from dhkit.net.connection import Connection

    class W:
        def get_extra_info(self, name):
            return ("127.0.0.1", 1)

    async def main():
        c = Connection(None, W(), queue_size=3)
        for i in range(5):
            c.send({"i": i})
        c.send({"error": 1}, droppable=False)  # an error is never dropped ...
        for i in range(5, 8):
            c.send({"i": i})  # ... whatever comes after it
        got = [json.loads(d) for d in c.pending()]
        assert got == [{"error": 1}, {"i": 5}, {"i": 6}, {"i": 7}] and c.dropped == 5

    run(main())


class SleepySolver(Solver):
    """Ignores its deadline: the loop must keep sending (stale) commands while it sleeps."""

    name = "sleepy"

    def _solve(self, request):
        if getattr(self, "armed", False):
            time.sleep(0.15)
        return request.q_seed, 1, "slept"


def test_slow_solver_keeps_the_rate(youbot):
    async def main():
        solver = SleepySolver(youbot)
        config = ServerConfig(port=0, rate=50.0)
        async with ControlServer(youbot, controller=Controller(youbot, solver), config=config) as server:
            view = ViewClient(youbot, *server.address, keep_history=True)
            await view.connect()
            task = asyncio.create_task(view.run())
            solver.armed = True
            async with InputClient(*server.address) as client:
                await client.send(ControlInput(axes=[0.1, 0, 0]))
                await until(lambda: any(m["stale"] for _, m in view.received))
                await client.send(ControlInput(axes=[0.1, 0, 0]))
                await until(lambda: server.stats["stale"] >= 3)
            stale = [m for _, m in view.received if m["stale"]]
            assert all(m["hold"] and not any(m["qdot"]) for m in stale)
            task.cancel()

    run(main())


def test_mapping_changes_at_run_time(youbot):
    async def main():
        async with server_for(youbot) as server:
            view = ViewClient(youbot, *server.address, keep_history=True)
            await view.connect()
            task = asyncio.create_task(view.run())
            async with InputClient(*server.address) as client:
                x_w = [0.3, 0.0, 0.3]
                await client.set_mapping(x_w=x_w, k_p=0.1)
                await until(lambda: client.mapping["x_w"] == x_w)
                await client.send(ControlInput(axes=[0.5, 0, 0]))
                await until(lambda: any(m["input_seq"] for _, m in view.received))
                target = next(m for _, m in view.received if m["input_seq"])["target"]
                np.testing.assert_allclose(target, [0.35, 0.0, 0.3])
            assert server.controller.mapping.k_p.tolist() == [0.1, 0.1, 0.1]
            task.cancel()

    run(main())


def test_recording_replays_the_same_commands(knuckle, tmp_path):
    """Commands re-run offline from the recording equal the served ones (1e-9 rad or m)."""
    from dhkit.live.session import run_local_async

    record = tmp_path / "rec.jsonl"

    def source(t):  # both modes, a button press and the winch: every branch of the controller
        mode = "position" if t < 0.5 else "velocity"
        return ControlInput(
            axes=[0.01 * np.sin(3 * t), 0.01, 0.02], buttons=(False, 0.7 < t < 0.8), sub=[0.3], mode=mode
        )

    source.finished = lambda t: t > 1.2
    res = run(run_local_async(knuckle, source, duration=1.5, rate=25.0, record=str(record), time_budget=0.5))
    assert res.inputs_sent > 10
    records = read_recording(record)
    kinds = {r["kind"] for r in records}
    assert {"header", "input", "state", "command", "sync", "event"} <= kinds
    head = records[0]
    controller = Controller(
        knuckle, head["solver"], Mapping(**head["mapping"]), mode=head["mode"], time_budget=0.5
    )
    pairs = replay_commands(records, controller)
    assert len(pairs) == sum(1 for r in records if r["kind"] == "command" and r["call"])
    assert any(not rec["hold"] for rec, _ in pairs) and any(
        rec["chain"] == "end_effector" for rec, _ in pairs
    )
    for recorded, replayed in pairs:
        np.testing.assert_allclose(replayed.q, recorded["q"], atol=1e-9)
        np.testing.assert_allclose(replayed.qdot, recorded["qdot"], atol=1e-9)
        np.testing.assert_allclose(replayed.q_sub, recorded["q_sub"], atol=1e-9)
        assert (replayed.mode, replayed.chain, replayed.hold) == (
            recorded["mode"],
            recorded["chain"],
            recorded["hold"],
        )

    # The recorded inputs play back as an input device, in order.
    replay = ReplaySource.from_file(record)
    inputs = [r for r in records if r["kind"] == "input"]
    assert len(replay.inputs) == len(inputs)
    np.testing.assert_allclose(replay(replay.times[3]).axes, inputs[3]["axes"])
    assert replay.finished(replay.duration + 0.1)

    # A crash mid-line loses only that line.
    with open(record, "a") as f:
        f.write('{"t": 9, "kind": "inp')
    assert len(read_recording(record)) == len(records)
