"""``dhkit serve``, ``dhkit input``, ``dhkit view``: the control server and its clients."""

from __future__ import annotations

import logging
import time
from typing import Annotated

import typer
from rich.console import Console

from dhkit.live.options import check_input_rate, check_options
from dhkit.sea.mru import CLI_HELP as MRU_HELP
from dhkit.solvers import DEFAULT_SOLVER  # the one default of every command
from dhkit.solvers.spec import weights_params
from dhkit_cli.common import SOLVER_HELP, errors_to_exit, fmt, load, solver_from_spec

# Status lines must not be hard-wrapped when stdout is a pipe or a file (a log, `make demo | tee`).
console = Console(soft_wrap=True)
err_console = Console(stderr=True, soft_wrap=True)

HostOpt = Annotated[str, typer.Option(help="Server address. Anything but 127.0.0.1/localhost needs --token.")]
PortOpt = Annotated[int, typer.Option(help="Server TCP port.")]
TokenOpt = Annotated[str | None, typer.Option(help="Shared secret (default: the DHKIT_TOKEN environment variable).")]
TlsCaOpt = Annotated[
    str | None,
    typer.Option(
        "--tls-ca",
        help="Connect with TLS, trusting this CA or self-signed certificate (PEM; default: DHKIT_TLS_CA).",
    ),
]
TlsCertOpt = Annotated[
    str | None, typer.Option("--tls-cert", help="TLS on the control port: this PEM certificate (with --tls-key).")
]
TlsKeyOpt = Annotated[str | None, typer.Option("--tls-key", help="The TLS certificate's private key (PEM).")]
WatchRateOpt = Annotated[
    float, typer.Option(help="Commands per second to each watching view (every view but the driving one) \\[Hz].")
]
MaxClientsOpt = Annotated[int, typer.Option(help="Connections at once; the next ones are refused with an error.")]


def use_tls_ca(tls_ca: str | None) -> None:
    """``--tls-ca`` for every client this process opens (the Meshcat view's too): DHKIT_TLS_CA."""
    import os

    from dhkit.net.client_connection import TLS_CA_ENV, client_ssl_context

    if tls_ca:
        client_ssl_context(tls_ca)  # a missing or bad file is refused before anything starts
        os.environ[TLS_CA_ENV] = tls_ca


def _logging(verbose: bool) -> None:
    logging.basicConfig(
        level=logging.INFO if verbose else logging.WARNING,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )


def _run(coro):
    """Run until done, Ctrl-C or SIGTERM: a clean shutdown, never a traceback.

    Ctrl-C prints ``stopped`` and returns ``None``; SIGTERM stops as cleanly, then exits with 143.
    """
    import signal

    from dhkit.signals import run_until_signalled

    result, signum = run_until_signalled(coro)
    if signum is not None:
        err_console.print("stopped")
        if signum == signal.SIGTERM:
            raise typer.Exit(128 + signal.SIGTERM)
    return result


WEIGHTS_HELP = ("Task-oriented cost: per-axis weights of the position error w_x,w_y,w_z (positive; e.g. 1,1,4: "
                "the vertical counts 4 times, success means z within the tolerance, x and y within 4 times it). "
                "Default 1,1,1. See docs/solvers.md.")
WeightsOpt = Annotated[str | None, typer.Option("--weights", help=WEIGHTS_HELP, show_default=False)]


def server_closed(reason: str | None = None) -> None:
    """The server went away under a client (it stopped, was killed, or dropped this one): say why, exit 1."""
    err_console.print(f"[bold red]error:[/] {reason or 'server closed the connection'}", highlight=False)
    raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    @app.command("serve")
    @errors_to_exit
    def serve_cmd(
        robot: Annotated[str, typer.Option("--robot", help="Shipped robot name or robot XML file.")],
        solver: Annotated[str, typer.Option(help=SOLVER_HELP)] = DEFAULT_SOLVER,
        rate: Annotated[float, typer.Option(help="Control loop rate \\[Hz].")] = 50.0,
        host: HostOpt = "127.0.0.1",
        port: PortOpt = 8765,
        token: TokenOpt = None,
        mode: Annotated[
            str, typer.Option(help="Starting mode: position or velocity (a button toggles it).")
        ] = "position",
        deadman: Annotated[float, typer.Option(help="Hold the robot after this long without input \\[s].")] = 0.25,
        time_budget: Annotated[
            float | None, typer.Option(help="Solver time per tick \\[s] (default: half a tick).")
        ] = None,
        record: Annotated[
            str | None, typer.Option(help="Write every input, command and feedback to FILE (JSON lines).")
        ] = None,
        tls_cert: TlsCertOpt = None,
        tls_key: TlsKeyOpt = None,
        watch_rate: WatchRateOpt = 10.0,
        max_clients: MaxClientsOpt = 256,
        verbose: Annotated[bool, typer.Option("--verbose", "-v", help="Log connections and refusals.")] = False,
        anti_sway: Annotated[
            str, typer.Option("--anti-sway", help="Hook anti-sway: off, zv, zvd or ei (input shaping of the tip), or "
                              "feedback (from the 'swing' messages of dhkit view --plant mujoco or a swing sensor).")
        ] = "off",
        weights: WeightsOpt = None,
        compensation: Annotated[
            str, typer.Option("--compensation", help="At sea (a robot with <mount>): off, tip or tip+winch, from "
                              "the 'vessel' messages of the plant's view or an MRU client.")
        ] = "tip+winch",
        frame: Annotated[
            str, typer.Option("--frame", help="At sea: the operator commands in the earth or the vessel frame.")
        ] = "earth",
    ) -> None:
        """Run the control server for one robot (newline-delimited JSON over TCP; see docs/protocol.md)."""
        from dhkit.control.shaping import anti_sway_for
        from dhkit.live.at_sea import compensator_for
        from dhkit.live.session import make_server
        from dhkit.net.config import ServerConfig, token_from_env

        _logging(verbose)
        check_options(rate=rate, port=port, port_zero=True)
        weight_params = weights_params(weights)
        config = ServerConfig(
            host=host,
            port=port,
            rate=rate,
            deadman=deadman,
            token=token_from_env(token),
            record=record,
            time_budget=time_budget,
            tls_cert=tls_cert,
            tls_key=tls_key,
            watch_rate=watch_rate,
            max_clients=max_clients,
        )
        config.ssl_context()  # a bad certificate is refused before the robot loads
        r = load(robot)
        the_solver = solver_from_spec(solver, r, **weight_params)  # NAME[:KEY=VALUE,...], as ik and bench take it
        sway = anti_sway_for(r, anti_sway)  # feedback: from the views' 'swing' messages
        compensator = compensator_for(r, compensation, frame)

        async def main():
            server = make_server(r, solver=the_solver, mode=mode, config=config, compensator=compensator,
                                 anti_sway=sway)
            await server.start()
            h, p = server.address
            m = server.controller.mapping
            console.print(
                f"[bold]dhkit serve[/]: {r.name} ({r.n} joints) with {server.controller.solver.name} "
                f"at {rate:g} Hz on {h}:{p}"
                + (" (TLS)" if config.tls_cert else "")
                + (" (token required)" if config.token else "")
            )
            console.print(
                f"  mapping: x_w {fmt(m.x_w, 3)} \\[m], k_p {fmt(m.k_p, 3)} \\[m], "
                f"k_v {fmt(m.k_v, 3)} \\[m/s]; mode {server.controller.mode}"
            )
            if weight_params:
                console.print(f"  weights w_x,w_y,w_z {fmt(the_solver.weights, 3)} (task-oriented cost)",
                              highlight=False)
            if sway is not None:
                console.print(f"  {sway.describe()} (retuned from the winch each tick)", highlight=False)
                if sway.method == "feedback":
                    console.print("  feedback damps the swing reported by 'swing' messages (dhkit view --plant "
                                  "mujoco sends them); none for 250 ms: no damping", highlight=False)
            if compensator is not None:
                console.print(f"  at sea: compensation {compensation} in the {frame} frame, from the 'vessel' "
                              "messages of the plant's view or an MRU client", highlight=False)
            if record:
                console.print(f"  recording to {record}")
            try:
                await server.serve_forever()
            finally:
                await server.stop()

        _run(main())

    @app.command("input")
    @errors_to_exit
    def input_cmd(
        recording: Annotated[str | None, typer.Argument(help="The recording to play with --device replay.")] = None,
        device: Annotated[str, typer.Option(help="script, replay, joystick or keyboard.")] = "script",
        path: Annotated[str, typer.Option(help="Scripted path: circle, line, figure8, or a CSV file.")] = "circle",
        mode: Annotated[str, typer.Option(help="position or velocity (sent with every input).")] = "position",
        radius: Annotated[float, typer.Option(help="Path size in input units (0..1].")] = 0.25,
        period: Annotated[
            float | None,
            typer.Option(
                help="Path period \\[s] (default: slow enough for the robot to follow, at least 8 s; as `dhkit run`)."
            ),
        ] = None,
        duration: Annotated[
            float | None,
            typer.Option(help="Stop after this long \\[s] (default: forever; a CSV or replay ends by itself)."),
        ] = None,
        rate: Annotated[
            float, typer.Option(help="Inputs per second \\[Hz], at most 1000 (a replay keeps the recording's times).")
        ] = 50.0,
        host: HostOpt = "127.0.0.1",
        port: PortOpt = 8765,
        token: TokenOpt = None,
        takeover: Annotated[
            bool, typer.Option("--takeover", help="Take over from an input client already driving.")
        ] = False,
        tls_ca: TlsCaOpt = None,
        list_devices: Annotated[bool, typer.Option("--list", help="List joysticks and their axes, then exit.")] = False,
        joystick: Annotated[int, typer.Option(help="Joystick index (--device joystick).")] = 0,
        profile: Annotated[str | None, typer.Option(help="Joystick profile name (--device joystick).")] = None,
        quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Print only errors.")] = False,
    ) -> None:
        """Stream input vectors to a server: a scripted path, a recording, a joystick or the keyboard.

        A scripted path's default period is the robot's comfortable one (the tool's peak speed half of
        the server's k_v), at least 8 s: the same rule as `dhkit run`.
        """
        check_options(rate=rate, port=port, duration=duration, period=period)
        check_input_rate(rate)
        use_tls_ca(tls_ca)
        if list_devices:
            from dhkit_cli.commands.live import list_input_devices

            list_input_devices()
            return
        from dhkit.devices.replay import ReplaySource
        from dhkit.live.clients import play_input
        from dhkit.net.config import token_from_env

        async def main(make_source):
            def connected(welcome, src) -> None:
                if not quiet:
                    console.print(
                        f"[bold]dhkit input[/]: driving {welcome['robot']['name']} on {host}:{port} with "
                        f"{getattr(src, 'description', device)}"
                    )

            last = [0.0]

            def on_tick(t, s):
                if not quiet and t - last[0] >= 1.0:
                    last[0] = t
                    console.print(f"  t {t:6.1f} s  axes {fmt(s.axes, 2)}", highlight=False)

            run = await play_input(host, port, make_source, token=token_from_env(token), takeover=takeover,
                                   rate=rate, duration=duration, on_message=None if quiet else _print_status,
                                   on_connect=connected, on_tick=on_tick)
            if quiet:  # otherwise _print_status showed each as it came
                for err in run.errors:
                    err_console.print(
                        f"[red]server error[/]: {err.get('field') or ''} {err.get('message')}", highlight=False
                    )
            if not quiet:
                console.print(f"sent {run.count} inputs")
            return run.closed_reason

        def finish(closed):
            if closed:
                server_closed(closed)

        if device == "replay":
            if recording is None:
                raise typer.BadParameter("--device replay needs the recording FILE as argument")
            replay = ReplaySource.from_file(recording)
            finish(_run(main(lambda welcome: replay)))
        elif device == "script":
            from dhkit.devices.script import make_path
            from dhkit.devices.sources import scripted_source

            make_path(
                path, mode=mode, radius=radius, period=period if period is not None else 8.0
            )  # a bad path fails before connecting

            def scripted(welcome):  # sized from the server's mapping; the hook does not swing (--device script)
                return scripted_source(welcome, path=path, mode=mode, radius=radius, period=period, duration=duration,
                                       swing_hook=False)

            finish(_run(main(scripted)))
        elif device in ("joystick", "keyboard"):
            from dhkit_cli.commands.live import open_device

            with open_device(device, joystick_index=joystick, profile=profile, option="--device") as src:
                finish(_run(main(lambda welcome: src.for_robot(welcome["robot"]))))  # fits the sub-chain inputs
        else:
            raise typer.BadParameter(f"device '{device}' is not one of script, replay, joystick, keyboard")

    @app.command("view")
    @errors_to_exit
    def view_cmd(
        robot: Annotated[
            str | None, typer.Option("--robot", help="Robot model (default: the one the server names).")
        ] = None,
        headless: Annotated[
            bool,
            typer.Option("--headless", help="No 3D view: simulate the joints and print the tool position."),
        ] = False,
        host: HostOpt = "127.0.0.1",
        port: PortOpt = 8765,
        token: TokenOpt = None,
        lag: Annotated[float | None, typer.Option(help="First-order lag of the simulated joints \\[s].")] = None,
        duration: Annotated[float | None, typer.Option(help="Stop after this long \\[s].")] = None,
        every: Annotated[float, typer.Option(help="Print the tool position this often \\[s] (headless).")] = 0.5,
        watch: Annotated[bool, typer.Option("--watch", help="Only watch: do not report joint states back.")] = False,
        tls_ca: TlsCaOpt = None,
        meshcat_host: Annotated[str, typer.Option(help="Address the Meshcat page binds to.")] = "127.0.0.1",
        meshcat_port: Annotated[
            int | None, typer.Option(help="Meshcat page port (default: 7000 or the next free one).")
        ] = None,
        plant: Annotated[
            str, typer.Option("--plant", help="The joints: kinematic (simulated) or mujoco (physics; needs --robot).")
        ] = "kinematic",
        sea: Annotated[
            str | None,
            typer.Option("--sea", help="At sea (implies --plant mujoco): hs=2.5,tp=9[,gamma=3.3][,heading=150]"
                         "[,spread=4][,seed=1] or fmu=FILE.fmu[,map=...]; the plant's MRU pose goes to the server as "
                         "'vessel' messages."),
        ] = None,
        mru: Annotated[str | None, typer.Option("--mru", help=MRU_HELP)] = None,
    ) -> None:
        """A view client: simulated joints reporting theta_a to the server (Meshcat unless --headless).

        A --robot other than the server's (name, D-H table, joint names or limits) is refused.
        """
        from dhkit.net.config import token_from_env

        check_options(port=port, duration=duration, lag=lag, meshcat_port=meshcat_port, every=every)
        use_tls_ca(tls_ca)

        from dhkit.live.clients import plant_publishes, view_plant

        r = load(robot) if robot else None
        the_plant = view_plant(r, plant, sea, mru)
        publish, publish_swing = plant_publishes(the_plant)  # 'vessel' at sea, 'swing' for a hanging hook
        if not headless:
            from dhkit.viz.view_client import run_view

            result = run_view(
                plant=the_plant,
                publish_vessel=publish,
                publish_swing=publish_swing,
                robot=r,
                host=host,
                port=port,
                token=token_from_env(token),
                lag=lag,
                duration=duration,
                feedback=not watch,
                on_status=_print_status,
                meshcat_host=meshcat_host,
                meshcat_port=meshcat_port,
                on_ready=lambda url: console.print(f"[bold]dhkit view[/]: open {url}", highlight=False),
            )
            if result is not None:
                console.print(f"received {result.commands} commands")
                if result.closed_by_server:
                    server_closed()
            return
        from dhkit.live.clients import run_headless_view

        last = [-float("inf")]

        def on_state(theta, cmd, view):
            now = time.monotonic()
            if now - last[0] >= every:
                last[0] = now
                hook = view.actuators.hook_position()
                extra = f"  hook {fmt(hook, 3)}" if hook is not None else ""
                flag = f"  [yellow]hold: {cmd.reason}[/]" if cmd.hold and cmd.reason else ""
                console.print(
                    f"#{cmd.seq:<6d} {cmd.mode:8s} tool {fmt(view.tool_position(), 3)} \\[m]{extra}{flag}",
                    highlight=False,
                )

        def welcomed(welcome) -> None:
            console.print(
                f"[bold]dhkit view --headless[/]: {welcome['robot']['name']} from {host}:{port} "
                f"({welcome['solver']}, {welcome['rate']:g} Hz)"
            )

        async def main():
            run = await run_headless_view(r, host, port, plant=the_plant, token=token_from_env(token), lag=lag,
                                          duration=duration, feedback=not watch, on_state=on_state,
                                          on_status=_print_status, on_welcome=welcomed)
            console.print(f"received {run.count} commands")
            return run.closed_reason

        closed = _run(main())
        if closed:
            server_closed(closed)


WARNING_EVENTS = ("out_of_reach", "falling_behind")  # the operator's warnings: on stderr, in yellow


def _print_status(msg: dict) -> None:
    if msg.get("type") == "status" and msg.get("event") in WARNING_EVENTS:
        err_console.print(f"[yellow]server[/]: {msg.get('message')}", highlight=False)
    elif msg.get("type") == "status":
        console.print(f"[cyan]server[/]: {msg.get('message')}", highlight=False)
    elif msg.get("type") == "error":
        field = msg.get("field")
        err_console.print(f"[red]server error[/]: {field + ': ' if field else ''}{msg.get('message')}", highlight=False)
