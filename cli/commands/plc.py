"""``dhkit plc`` (the OPC UA bridge to a crane's PLC) and ``dhkit plc-sim`` (a PLC simulator to test it)."""

from __future__ import annotations

import os
from typing import Annotated

import typer

from dhkit.live.options import check_options
from dhkit_cli.commands.serve import HostOpt, PortOpt, TlsCaOpt, TokenOpt, _logging, _run, console
from dhkit_cli.common import errors_to_exit, load

PASSWORD_ENV = "DHKIT_PLC_PASSWORD"
EndpointOpt = Annotated[str, typer.Option(help="The PLC's OPC UA endpoint, opc.tcp://HOST:PORT.")]
SecurityOpt = Annotated[str, typer.Option(
    help="OPC UA security policy: None (refused off this machine unless --insecure) or Basic256Sha256.")]
ModeOpt = Annotated[str, typer.Option(help="With Basic256Sha256: Sign or SignAndEncrypt.")]
CertOpt = Annotated[str | None, typer.Option(help="This side's certificate (PEM or DER) for Basic256Sha256.")]
KeyOpt = Annotated[str | None, typer.Option(help="The certificate's private key (PEM).")]
UserOpt = Annotated[str | None, typer.Option(help="OPC UA user name (with --password).")]
PasswordOpt = Annotated[str | None, typer.Option(
    help=f"OPC UA password (default: the {PASSWORD_ENV} environment variable, so that it stays out of `ps`).")]
InsecureOpt = Annotated[bool, typer.Option("--insecure", help="Accept security policy None off this machine.")]
DurationOpt = Annotated[float | None, typer.Option(help="Stop after this long \\[s].")]


def _security(security, mode, cert, key, peer_cert, user, password, who: str):
    from dhkit.plc.nodes import Security

    password = password if password is not None else (os.environ.get(PASSWORD_ENV) if user else None)
    return Security(security, mode, cert, key, peer_cert, user, password).check(who)


def _say(line: str) -> None:
    console.print(f"[bold]dhkit plc[/]: {line}", highlight=False)


def register(app: typer.Typer) -> None:
    @app.command("plc")
    @errors_to_exit
    def plc_cmd(
        robot: Annotated[str, typer.Option("--robot", help="The robot the PLC drives (shipped name or file).")],
        endpoint: EndpointOpt,
        map_file: Annotated[str, typer.Option("--map", help="The node mapping file (plc.toml, docs/plc.md).")],
        host: HostOpt = "127.0.0.1",
        port: PortOpt = 8765,
        token: TokenOpt = None,
        tls_ca: TlsCaOpt = None,
        rate: Annotated[float, typer.Option(help="Supervision rate: heartbeat out, health in \\[Hz]; "
                                            "commands are written as they come.")] = 20.0,
        security: SecurityOpt = "None",
        mode: ModeOpt = "SignAndEncrypt",
        cert: CertOpt = None,
        key: KeyOpt = None,
        peer_cert: Annotated[str | None, typer.Option(
            help="The PLC's certificate to trust (default: the one its endpoint offers).")] = None,
        user: UserOpt = None,
        password: PasswordOpt = None,
        insecure: InsecureOpt = False,
        duration: DurationOpt = None,
        verbose: Annotated[bool, typer.Option("--verbose", "-v", help="Log what the bridge does.")] = False,
    ) -> None:
        """The OPC UA bridge: the crane's PLC as the server's driving view (setpoints out, actual joints back).

        Every node of --map is checked on the PLC before anything is written; a PLC fault or silence stops
        the writes (the server holds), a server that goes away leaves the crane holding where it is.
        """
        from dhkit.net.config import token_from_env
        from dhkit.plc.bridge import PlcBridge
        from dhkit.plc.mapping import load_map
        from dhkit.plc.nodes import check_endpoint, check_insecure

        _logging(verbose)
        check_options(rate=rate, port=port, duration=duration)
        check_endpoint(endpoint)
        sec = _security(security, mode, cert, key, peer_cert, user, password, "the bridge")
        warning = check_insecure(endpoint, sec, insecure)
        r = load(robot)
        plc_map = load_map(map_file, r)
        if warning:
            console.print(f"[bold red]{warning}[/]", highlight=False)
        bridge = PlcBridge(r, plc_map, endpoint, security=sec, host=host, port=port, token=token_from_env(token),
                           tls_ca=tls_ca, rate=rate, say=_say)
        _run(bridge.run(duration))
        s = bridge.stats
        _say(f"stopped: {s['written']} of {s['commands']} commands written ({s['superseded']} more superseded by "
             f"newer ones before they could be), {s['faults']} PLC faults, {s['server_lost']} server losses")

    @app.command("plc-sim")
    @errors_to_exit
    def plc_sim_cmd(
        robot: Annotated[str, typer.Option("--robot", help="The robot behind the simulated PLC.")],
        endpoint: EndpointOpt = "opc.tcp://127.0.0.1:4840",
        plant: Annotated[str, typer.Option(help="kinematic (simulated joints) or mujoco (the physics plant).")]
        = "kinematic",
        sea: Annotated[str | None, typer.Option(
            help="At sea (implies --plant mujoco): hs=2.5,tp=9[,gamma=3.3][,heading=150][,seed=1].")] = None,
        map_out: Annotated[str, typer.Option("--map-out", help="Write the node map for `dhkit plc --map` here.")]
        = "plc.toml",
        rate: Annotated[float, typer.Option(help="The PLC cycle \\[Hz].")] = 100.0,
        watchdog: Annotated[float, typer.Option(
            help="Hold when the bridge's heartbeat stands still this long \\[s].")] = 0.5,
        security: SecurityOpt = "None",
        cert: CertOpt = None,
        key: KeyOpt = None,
        trust: Annotated[list[str] | None, typer.Option(
            help="Accept only clients with this certificate (repeat for more).")] = None,
        user: UserOpt = None,
        password: PasswordOpt = None,
        insecure: InsecureOpt = False,
        log: Annotated[str | None, typer.Option(help="Record every write the PLC receives (JSON lines).")] = None,
        duration: DurationOpt = None,
    ) -> None:
        """A PLC simulator: the plant behind an OPC UA server with a crane PLC's nodes (docs/plc.md).

        Setpoint, actual, heartbeat, enable and fault nodes; the node map for `dhkit plc` goes to --map-out.
        SIGUSR1 turns the actual-position nodes Bad, SIGUSR2 raises the fault flag (each again: undone).
        """
        from pathlib import Path

        from dhkit.control.actuators import SimulatedActuators
        from dhkit.live.at_sea import at_sea_setup
        from dhkit.plc.nodes import check_endpoint, check_insecure
        from dhkit.plc.sim import PlcSimulator

        check_options(rate=rate, duration=duration)
        check_endpoint(endpoint)
        if not 0.01 <= watchdog <= 60:
            from dhkit.errors import InvalidParameterError

            raise InvalidParameterError(f"--watchdog must be in [0.01, 60] s, got {watchdog}")
        sec = _security(security, "SignAndEncrypt", cert, key, None, user, password, "the simulator")
        warning = check_insecure(endpoint, sec, insecure)
        r = load(robot)
        at_sea = at_sea_setup(r, plant, sea, "off", "earth")
        the_plant = at_sea.plant if at_sea else SimulatedActuators(r)
        sim = PlcSimulator(r, the_plant, endpoint, security=sec, allow_none=sec.policy == "None", trust=trust,
                           rate=rate, watchdog=watchdog, log_path=log)
        if warning:
            console.print(f"[bold red]{warning}[/]", highlight=False)

        async def main():
            await sim.start()
            Path(map_out).write_text(sim.map_text(), encoding="utf-8")
            console.print(f"[bold]dhkit plc-sim[/]: {r.name} ({'MuJoCo plant' if at_sea else 'simulated joints'}) "
                          f"at {endpoint}, security {sec.policy}; node map written to {map_out}", highlight=False)
            await sim.run(duration)

        _run(main())
