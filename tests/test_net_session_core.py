"""The session core's rules without a socket: roles, takeover, the dead man, hold reasons, state sequences."""

from __future__ import annotations

import numpy as np
import pytest

from dhkit.control.mapping import ControlInput
from dhkit.net import protocol as proto
from dhkit.net import session_core as core
from dhkit.net.auth import TOKEN_FREE_TRIES, TOKEN_MAX_DELAY, TokenGate
from dhkit.net.session_core import Peer, SessionCore

DEADMAN = 0.25  # [s]
THETA = np.array([0.1, 0.2, 0.3])


def kinds(actions) -> list[str]:
    return [type(a).__name__ for a in actions]


def events(actions) -> list[str]:
    return [a.message["event"] for a in actions if isinstance(a, core.Broadcast) and a.message["type"] == "status"]


def errors(actions) -> list[core.Error]:
    return [a for a in actions if isinstance(a, core.Error)]


def hello(session, peer, role, now=0.0, **kw):
    return session.receive(peer, proto.Hello(role=role, version=1, **kw), now)


def state(seq=None, theta=THETA):
    return proto.StateMsg(theta_a=theta, seq=seq)


def stick(x=0.1):
    return proto.InputMsg(input=ControlInput(axes=[x, 0.0, 0.0]), seq=1)


@pytest.fixture
def session():
    return SessionCore(DEADMAN)


def test_a_message_before_hello_is_answered_and_changes_nothing(session):
    p = Peer("127.0.0.1:1", "127.0.0.1")
    out = session.receive(p, stick(), 0.0)
    assert kinds(out) == ["Error"] and out[0].error.field == "type" and "hello first" in out[0].error.reason
    assert session.driver is None and p.hello is None
    hello(session, p, "input")
    out = hello(session, p, "input")
    assert kinds(out) == ["Error"] and "already received" in out[0].error.reason


def test_one_input_drives_a_second_is_refused_unless_it_takes_over(session):
    first, second, third = (Peer(f"127.0.0.1:{i}", "127.0.0.1") for i in (1, 2, 3))
    out = hello(session, first, "input", name="stick")
    assert kinds(out)[:2] == ["Welcome", "Broadcast"] and not out[0].driving and session.driver is first
    assert events(out) == ["input_connected"]
    out = hello(session, second, "input")
    (err,) = errors(out)
    assert err.fatal and err.error.field == "role" and "already driving" in err.error.reason
    assert err.why == "refused: 127.0.0.1:1 (input 'stick') is driving"
    assert session.driver is first and session.stats["refused"] == 1
    out = hello(session, third, "input", takeover=True)
    send, close, welcome = out[:3]
    assert isinstance(send, core.Send) and send.to is first and not send.droppable
    assert send.message["event"] == "taken_over" and send.message["by"] == third.who
    assert isinstance(close, core.Close) and close.peer is first and close.why.startswith("taken over by")
    assert isinstance(welcome, core.Welcome) and welcome.to is third and not welcome.driving
    assert session.driver is third
    out = session.disconnect(first, close.why)  # the old driver leaving does not stop the new one
    assert events(out) == [] and kinds(out) == ["Record"] and session.driver is third


def test_a_view_hears_whether_an_input_drives(session):
    hello(session, Peer("a:1", "a"), "input")
    out = hello(session, Peer("b:2", "b"), "view")
    assert out[0].driving and kinds(out) == ["Welcome", "Record"]


def test_the_first_view_to_report_is_the_robot_and_its_return_resumes_with_a_sync(session):
    watcher, robot, other = Peer("w:1", "w"), Peer("r:2", "r"), Peer("o:3", "o")
    hello(session, watcher, "view", feedback=False)
    hello(session, robot, "view")
    hello(session, other, "view")
    assert session.receive(watcher, state(), 0.0) == []  # a watcher's state is not the robot's
    out = session.receive(robot, state(), 0.0)
    assert session.state_from is robot and kinds(out) == ["Record"] and session.need_sync
    assert session.receive(other, state(theta=THETA * 2), 0.0) == [] and session.state.theta_a is THETA
    call, out = session.plan(0.0, 0.02, have_command=False)
    assert isinstance(out[0], core.Sync) and out[0].theta_a is THETA and not session.need_sync
    out = session.disconnect(robot, "closed the connection")
    assert events(out) == ["view_disconnected"] and session.state_from is None
    assert session.hold_reason(0.0) == "no driving view"
    out = session.receive(other, state(theta=THETA * 2), 0.0)
    assert events(out) == ["view_connected"] and session.state_from is other and session.need_sync


def test_a_state_never_answers_a_command_not_sent_nor_goes_back(session):
    view = Peer("v:1", "v")
    hello(session, view, "view")
    (err,) = errors(session.receive(view, state(seq=1), 0.0))
    assert err.error.field == "seq" and "never sent" in err.error.reason and session.state is None
    for _ in range(3):
        session.next_seq()
    session.receive(view, state(seq=2), 0.0)
    assert view.last_state_seq == 2
    for seq in (2, 1):
        (err,) = errors(session.receive(view, state(seq=seq), 0.0))
        assert "not after the previous state's 2" in err.error.reason
    assert kinds(session.receive(view, state(seq=3), 0.0)) == ["Record"]


def test_roles_are_checked_per_message(session):
    stick_peer, view = Peer("i:1", "i"), Peer("v:2", "v")
    hello(session, stick_peer, "input")
    hello(session, view, "view")
    assert "come from a view" in errors(session.receive(stick_peer, state(), 0.0))[0].error.reason
    assert "come from the input client" in errors(session.receive(view, stick(), 0.0))[0].error.reason
    vessel = proto.VesselMsg(pose=np.zeros(6), velocity=np.zeros(6))
    assert errors(session.receive(stick_peer, vessel, 0.0))
    assert kinds(session.receive(view, vessel, 0.0)) == ["Deliver"]
    change = proto.MappingMsg(changes={"k_p": 1.0})
    assert "only the driving input" in errors(session.receive(view, change, 0.0))[0].error.reason
    assert kinds(session.receive(stick_peer, change, 0.0)) == ["Deliver"]
    assert kinds(session.receive(view, proto.Bye(), 0.0)) == ["Close"]
    (pong,) = session.receive(view, proto.Ping(id=7), 0.0)
    assert pong.message["type"] == "pong" and pong.message["id"] == 7


def test_the_dead_man_holds_tells_once_and_resumes(session):
    stick_peer, view = Peer("i:1", "i"), Peer("v:2", "v")
    hello(session, stick_peer, "input")
    hello(session, view, "view")
    session.receive(view, state(), 0.0)
    call, out = session.plan(0.0, 0.02, have_command=False)
    assert call.kind == "hold" and call.reason == "no input client" and events(out) == []
    out = session.receive(stick_peer, stick(), 1.0)
    assert kinds(out) == ["Record", "Wake"]
    call, out = session.plan(1.0 + DEADMAN / 2, 0.02, have_command=True)
    assert call.kind == "step" and list(call.input.axes) == [0.1, 0.0, 0.0] and call.input_seq == 1
    assert events(out) == [] and call.theta_a is THETA
    call, out = session.plan(1.0 + 2 * DEADMAN, 0.02, have_command=True)
    assert call.kind == "hold" and call.reason.startswith("dead man") and events(out) == ["deadman"]
    _, out = session.plan(1.0 + 3 * DEADMAN, 0.02, have_command=True)
    assert events(out) == []  # told once
    session.receive(stick_peer, stick(), 2.0)
    call, out = session.plan(2.0, 0.02, have_command=True)
    assert call.kind == "step" and events(out) == ["resumed"]
    out = session.disconnect(stick_peer, "closed the connection")
    assert events(out) == ["input_disconnected"] and session.hold_reason(2.0) == "no input client"


def test_nothing_moves_before_anyone_knows_where_the_robot_is(session):
    call, _ = session.plan(0.0, 0.02, have_command=False)
    assert call is None
    call, _ = session.plan(0.0, 0.02, have_command=True)  # a command before: a hold keeps it
    assert call.kind == "hold" and call.theta_a is None


def test_the_recorded_call_keeps_its_fields_and_order():
    hold = core.Call("hold", THETA, None, 0.02, 4, reason="no input client")
    assert list(hold.record()) == ["kind", "reason", "theta_a", "theta_sub_a", "dt", "state_seq"]
    step = core.Call("step", THETA, None, 0.02, 4, input=ControlInput(axes=[0.5], mode="velocity"), input_seq=9)
    rec = step.record()
    assert list(rec) == ["kind", "input_seq", "theta_a", "theta_sub_a", "dt", "state_seq", "input"]
    assert list(rec["input"]) == ["axes", "buttons", "mode"] and rec["input"]["mode"] == "velocity"


def test_a_wrong_token_is_refused_counted_and_throttled():
    gate = TokenGate("right")
    session = SessionCore(DEADMAN, gate)
    for i in range(TOKEN_FREE_TRIES + 2):
        p = Peer(f"10.0.0.1:{i}", "10.0.0.1")
        out = hello(session, p, "input", now=100.0, token="guess")
        assert kinds(out) == ["Record", "Error"] and out[1].fatal and out[1].error.field == "token"
        assert out[1].why == "refused: wrong or missing token" and p.hello is None
    assert gate.delay("10.0.0.1", 100.0) == 0.5 * 2**2 and gate.delay("10.0.0.2", 100.0) == 0.0
    out = hello(session, Peer("10.0.0.1:9", "10.0.0.1"), "input", now=100.0)  # missing: refused, not counted
    assert kinds(out) == ["Record", "Error"] and gate.delay("10.0.0.1", 100.0) == 2.0
    for _ in range(40):
        gate.wrong("10.0.0.1", "x", 100.0, missing=False)
    assert gate.delay("10.0.0.1", 100.0) == TOKEN_MAX_DELAY
    assert gate.delay("10.0.0.1", 100.0 + 601.0) == 0.0  # forgotten after a long quiet
    hello(session, Peer("10.0.0.3:1", "10.0.0.3"), "view", now=0.0, token="guess")
    hello(session, Peer("10.0.0.3:1", "10.0.0.3"), "view", now=0.0, token="guess")
    hello(session, Peer("10.0.0.3:1", "10.0.0.3"), "view", now=0.0, token="guess")
    assert gate.delay("10.0.0.3", 0.0) > 0
    assert kinds(hello(session, Peer("10.0.0.3:2", "10.0.0.3"), "view", now=0.0, token="right"))[0] == "Welcome"
    assert gate.delay("10.0.0.3", 0.0) == 0.0  # a right token clears the address


def test_without_a_recording_inputs_and_states_build_no_record_but_still_count():
    """``records=False`` (the server records nothing): an input is only the wake-up, a state only taken."""
    session = SessionCore(DEADMAN, records=False)
    driver, robot = Peer("i:1", "i"), Peer("r:2", "r")
    hello(session, driver, "input")
    hello(session, robot, "view")
    assert kinds(session.receive(driver, stick(0.3), 1.0)) == ["Wake"]
    assert session.input.axes[0] == 0.3 and session.input_time == 1.0
    assert session.receive(robot, state(), 1.0) == [] and session.state.theta_a is THETA
