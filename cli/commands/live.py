"""``dhkit run``: server, Meshcat view and input on one machine; and the input devices' CLI side.

``dhkit input`` (in serve.py) calls :func:`open_device` for ``--device joystick|keyboard`` (the keyboard's keys
shown) and :func:`list_input_devices` for ``--list``, so the terminal handling of devices lives here.
"""

from __future__ import annotations

import time
from typing import Annotated

import typer
from rich.live import Live
from rich.table import Table

from dhkit.devices.sources import DEVICES, choose_device, scripted_source
from dhkit.live.options import check_input_rate, check_options
from dhkit.sea.mru import CLI_HELP as MRU_HELP
from dhkit.solvers import DEFAULT_SOLVER  # the one default of every command
from dhkit.solvers.spec import weights_params
from dhkit_cli.commands.serve import WeightsOpt, _run, console, err_console
from dhkit_cli.common import SOLVER_HELP, errors_to_exit, print_json, solver_from_spec

# ---- input devices -----------------------------------------------------------------------------------------


def _device_table(devices, raw=None) -> Table:
    table = Table(title="Input devices (SDL joysticks)", title_justify="left")
    for col in ("#", "name", "axes", "buttons", "hats", "profile"):
        table.add_column(col)
    for d in devices:
        state = raw.get(d.index) if raw else None
        axes = str(d.axes) if state is None else " ".join(f"{v:+.2f}" for v in state.axes)
        buttons = str(d.buttons) if state is None else "".join("●" if b else "·" for b in state.buttons)
        hats = str(d.hats) if state is None else " ".join(f"{h[0]:+d},{h[1]:+d}" for h in state.hats)
        table.add_row(str(d.index), d.name, axes, buttons, hats, d.profile)
    return table


def list_input_devices(
    *,
    live: bool | None = None,
    duration: float | None = None,
    as_json: bool = False,
    profiles_file: str | None = None,
) -> None:
    """Print the joysticks SDL sees; on a terminal (or with ``live``) their axes live until Ctrl-C."""
    from dhkit.devices.joystick import Joystick, list_devices
    from dhkit.devices.keyboard import terminal_available
    from dhkit.devices.profiles import load_profiles

    devices = list_devices(load_profiles(profiles_file))
    if as_json:
        print_json({"devices": [d.to_json() for d in devices], "keyboard": terminal_available()})
        return
    if not devices:
        console.print("No joystick found (SDL sees none).")
        console.print(
            "Keyboard: "
            + ("available (this terminal)" if terminal_available() else "not available (stdin is not a terminal)")
        )
        return
    live = console.is_terminal if live is None else live
    sticks = {d.index: Joystick(d.index) for d in devices}
    raw = {i: js.read() for i, js in sticks.items()}
    if not live:
        console.print(_device_table(devices, raw))
        for js in sticks.values():
            js.close()
        return
    console.print("Move the sticks; Ctrl-C to stop.")
    deadline = None if duration is None else time.monotonic() + duration
    try:
        with Live(_device_table(devices, raw), console=console, refresh_per_second=15) as view:
            while deadline is None or time.monotonic() < deadline:
                raw = {i: js.read() for i, js in sticks.items()}
                view.update(_device_table(devices, raw))
                time.sleep(1 / 30)
    except KeyboardInterrupt:
        pass
    finally:
        for js in sticks.values():
            js.close()


def keyboard_help() -> Table:
    from dhkit.devices.keyboard import KEY_HELP

    table = Table(title="Keyboard", title_justify="left", show_header=False)
    for key, what in KEY_HELP:
        table.add_row(key, what)
    return table


def open_device(device: str, **options):
    """:func:`dhkit.devices.sources.open_device`, the keyboard's keys shown once it is open."""
    from dhkit.devices.sources import open_device as open_source

    return open_source(device, on_keyboard=lambda: console.print(keyboard_help()), **options)


def run_live(robot, *, device: str, why: str, solver, mode: str, rate: float, host: str, port: int, token: str | None,
             duration: float | None, lag: float | None, meshcat_host: str, meshcat_port: int | None, path: str,
             radius: float, period: float | None, joystick_index: int, profile: str | None, profiles_file: str | None,
             headless: bool, quiet: bool, out=None, at_sea=None, tls_cert: str | None = None,
             tls_key: str | None = None, anti_sway=None) -> dict | None:
    """``dhkit run``'s session (:func:`dhkit.live.session.run_session`) with its banners; returns the summary
    (None after Ctrl-C). ``out`` is the console for the banners (stderr when stdout carries JSON)."""
    from dhkit.live.session import SWITCH_INTERVAL, MeshcatOptions, run_session
    from dhkit.net.config import ServerConfig

    out = out or console
    summary: dict = {"robot": robot.name, "input": device, "why": why}
    if at_sea is not None:
        summary["at_sea"] = at_sea.description
    if anti_sway is not None:
        summary["anti_sway"] = anti_sway.method
        if at_sea is None and not quiet:  # with a plant, the server's 'anti_sway' status events print the tuning
            out.print(f"[cyan]{anti_sway.describe()}[/] (retuned from the winch each tick)", highlight=False)

    def status(msg: dict) -> None:
        if not quiet and msg.get("type") == "status" and msg.get("event") != "stopping":
            out.print(f"[cyan]server[/]: {msg.get('message')}", highlight=False)

    def listening(server) -> None:
        h, p = server.address
        summary["server"] = f"{h}:{p}"
        out.print(
            f"[bold]dhkit run[/]: {robot.name} ({robot.n} joints) with {server.controller.solver.name} "
            f"at {rate:g} Hz; server on {h}:{p}" + (" (token required)" if token else "")
        )

    def ready(url: str) -> None:
        out.print(f"[bold green]Meshcat view: {url}[/]", highlight=False)

    def started(source) -> None:
        out.print(f"input: {source.description}, {why}. Ctrl-C stops.", highlight=False)

    def session(make_source):
        config = ServerConfig(host=host, port=port, rate=rate, token=token, tls_cert=tls_cert, tls_key=tls_key)
        return run_session(
            robot, make_source, solver=solver, mode=mode, config=config, duration=duration, lag=lag, at_sea=at_sea,
            anti_sway=anti_sway, meshcat=None if headless else MeshcatOptions(meshcat_host, meshcat_port),
            input_name=f"dhkit run ({device})", switch_interval=SWITCH_INTERVAL, on_server=listening,
            on_ready=ready, on_input=started, on_status=status)

    if device in ("joystick", "keyboard"):  # opened first: a missing device fails before anything starts
        with open_device(device, robot=robot, joystick_index=joystick_index, profile=profile,
                         profiles_file=profiles_file) as opened:
            run = _run(session(lambda welcome: opened.for_robot(welcome["robot"])))
    else:
        run = _run(session(lambda welcome: scripted_source(welcome, path=path, mode=mode, radius=radius,
                                                           period=period, duration=duration)))
    if run is None:  # Ctrl-C: _run said "stopped"
        return None
    for err in run.errors:
        err_console.print(f"[red]server error[/]: {err.get('field') or ''} {err.get('message')}", highlight=False)
    if run.url is not None:
        summary["url"] = run.url
    summary["inputs"] = run.inputs
    if run.commands is not None:
        summary["commands"] = run.commands
    summary.update(stats=run.stats, cpu_s=run.cpu_s)
    return summary


def register(app: typer.Typer) -> None:
    """Add this module's commands to ``app``."""

    @app.command("run")
    @errors_to_exit
    def run_cmd(
        robot: Annotated[str, typer.Option("--robot", help="Shipped robot name or robot XML file.")],
        input_: Annotated[
            str,
            typer.Option(
                "--input",
                help="auto (joystick, else keyboard on a terminal, else a "
                "scripted demo), joystick, keyboard or script.",
            ),
        ] = "auto",
        solver: Annotated[str, typer.Option(help=SOLVER_HELP)] = DEFAULT_SOLVER,
        mode: Annotated[
            str, typer.Option(help="Starting mode: position or velocity (a button toggles it).")
        ] = "position",
        rate: Annotated[float, typer.Option(help="Control loop and input rate \\[Hz].")] = 50.0,
        host: Annotated[
            str,
            typer.Option(
                help="Server address; anything but loopback needs --token, and lets "
                "views and inputs on other machines join."
            ),
        ] = "127.0.0.1",
        port: Annotated[int, typer.Option(help="Server TCP port (0: any free one).")] = 8765,
        token: Annotated[
            str | None, typer.Option(help="Shared secret (default: the DHKIT_TOKEN environment variable).")
        ] = None,
        duration: Annotated[
            float | None, typer.Option(help="Stop after this long \\[s] (default: until Ctrl-C).")
        ] = None,
        path: Annotated[
            str, typer.Option(help="Scripted input path: circle, line, figure8, or a CSV file.")
        ] = "figure8",
        radius: Annotated[float, typer.Option(help="Scripted path size in input units (0..1].")] = 0.15,
        period: Annotated[
            float | None,
            typer.Option(
                help="Scripted path period \\[s] (default: the robot's comfortable period, at least 8 s; "
                "the same rule as `dhkit input`)."
            ),
        ] = None,
        lag: Annotated[float | None, typer.Option(help="First-order lag of the simulated joints \\[s].")] = None,
        meshcat_host: Annotated[str, typer.Option(help="Address the Meshcat page binds to.")] = "127.0.0.1",
        meshcat_port: Annotated[
            int | None, typer.Option(help="Meshcat page port (default: 7000 or the next free one).")
        ] = None,
        joystick: Annotated[int, typer.Option(help="Joystick index (--input joystick).")] = 0,
        profile: Annotated[str | None, typer.Option(help="Joystick profile (default: by device name).")] = None,
        profiles: Annotated[str | None, typer.Option(help="A TOML file of extra joystick profiles.")] = None,
        keyboard: Annotated[
            bool,
            typer.Option(
                "--keyboard/--no-keyboard",
                help="Whether --input auto may pick the keyboard on a terminal (`make demo`: no, the scripted demo).",
            ),
        ] = True,
        headless: Annotated[bool, typer.Option("--headless", help="No Meshcat: the headless view only.")] = False,
        quiet: Annotated[
            bool, typer.Option("--quiet", "-q", help="Do not print the server's status messages.")
        ] = False,
        as_json: Annotated[bool, typer.Option("--json", help="Print a summary as JSON at the end.")] = False,
        plant: Annotated[
            str, typer.Option("--plant", help="The view's joints: kinematic (simulated) or mujoco (physics).")
        ] = "kinematic",
        sea: Annotated[
            str | None,
            typer.Option(
                "--sea", help="At sea (implies --plant mujoco): hs=2.5,tp=9[,gamma=3.3][,heading=150][,spread=4]"
                "[,seed=1], or a vessel FMU: fmu=FILE.fmu[,map=DOF:NAME;...]."
            ),
        ] = None,
        compensation: Annotated[
            str, typer.Option("--compensation", help="At sea: off, tip or tip+winch.")
        ] = "tip+winch",
        mru: Annotated[str | None, typer.Option("--mru", help=MRU_HELP)] = None,
        frame: Annotated[
            str, typer.Option("--frame", help="At sea: the operator commands in the earth or the vessel frame.")
        ] = "earth",
        tls_cert: Annotated[
            str | None, typer.Option("--tls-cert", help="TLS on the control port: this PEM certificate (self-signed).")
        ] = None,
        tls_key: Annotated[str | None, typer.Option("--tls-key", help="The TLS certificate's private key.")] = None,
        anti_sway: Annotated[
            str, typer.Option("--anti-sway", help="Hook anti-sway: off, zv, zvd, ei (shaping) or feedback (plant).")
        ] = "off",
        weights: WeightsOpt = None,
    ) -> None:
        """Live teleoperation on one machine: control server, Meshcat view and input together."""
        from dhkit.control.mapping import MODES
        from dhkit.control.shaping import anti_sway_for
        from dhkit.devices.script import make_path
        from dhkit.errors import InvalidParameterError
        from dhkit.live.at_sea import at_sea_setup
        from dhkit.net.config import token_from_env
        from dhkit_cli.common import load

        # Every option is checked before anything starts (no server, no view, no banner first).
        if input_ not in DEVICES:
            raise InvalidParameterError(f"--input '{input_}' is not one of {', '.join(DEVICES)}")
        if mode not in MODES:
            raise InvalidParameterError(f"--mode '{mode}' is not one of {', '.join(MODES)}")
        check_options(
            rate=rate,
            port=port,
            port_zero=True,
            duration=duration,
            lag=lag,
            meshcat_port=meshcat_port,
            period=period,
        )
        check_input_rate(rate)  # the input client sends at --rate too
        weight_params = weights_params(weights)
        r = load(robot)
        the_solver = solver_from_spec(solver, r, **weight_params)  # NAME[:KEY=VALUE,...], as ik and bench take it
        at_sea = at_sea_setup(r, plant, sea, compensation, frame, mru)
        if anti_sway == "feedback" and at_sea is None:
            at_sea = at_sea_setup(r, "mujoco", sea, compensation, frame, mru)  # feedback measures the plant's hook
        sway = anti_sway_for(r, anti_sway)
        device, why = choose_device(input_, keyboard=keyboard)
        if device == "script":  # a bad path, radius or period fails here, not after the server started
            make_path(path, mode=mode, radius=radius, period=period if period is not None else 8.0)
        out = err_console if as_json else console  # with --json, stdout carries only the JSON
        summary = run_live(
            r, device=device, why=why, solver=the_solver, mode=mode, rate=rate, host=host, port=port,
            token=token_from_env(token), duration=duration, lag=lag, meshcat_host=meshcat_host,
            meshcat_port=meshcat_port, path=path, radius=radius, period=period, joystick_index=joystick,
            profile=profile, profiles_file=profiles, headless=headless, quiet=quiet, out=out, at_sea=at_sea,
            tls_cert=tls_cert, tls_key=tls_key, anti_sway=sway,
        )
        if summary is None:  # Ctrl-C: _run said "stopped"
            return
        if as_json:
            print_json(summary)
        else:
            console.print(f"stopped: {summary.get('inputs', 0)} inputs sent")

