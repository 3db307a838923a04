"""The ``dhkit`` command: one Typer app, each group of commands in its own module under ``commands/``."""

from __future__ import annotations

import sys
from typing import Annotated

import typer
from rich.markup import escape

from dhkit_cli.commands import fmi, ik, importer, live, plc, rao, reports, robots, sea, serve
from dhkit_cli.commands import sway as sway_commands
from dhkit_cli.commands import sweep as sweep_command
from dhkit_cli.common import err_console

app = typer.Typer(
    name="dhkit",
    help="Drive any crane or robot arm described by a D-H table from one universal input device.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        import dhkit

        typer.echo(f"dhkit {dhkit.__version__}")
        raise typer.Exit()


@app.callback()
def _root(version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                                help="Print dhkit's version and exit.")] = False) -> None:
    """Drive any crane or robot arm described by a D-H table from one universal input device."""


for module in (robots, ik, serve, reports, live):
    module.register(app)
robots.register_tour(app)
sea.register(app)  # dhkit sea-report
rao.register(app)  # dhkit rao (Capytaine)
importer.register(app)
sweep_command.register(app)
sway_commands.register(app)  # dhkit sway-report
fmi.register(app)  # dhkit fmu, dhkit cosim
plc.register(app)  # dhkit plc, dhkit plc-sim

# Typer bundles its own click: reach its exception classes through typer's, never by importing click.
_ClickException = next(c for c in typer.BadParameter.__mro__ if c.__name__ == "ClickException")
_Abort = next(c for c in typer.Abort.__mro__ if c.__name__ == "Abort")


def main(argv: list[str] | None = None) -> None:
    """The console entry point: a usage mistake is one red line (exit 2), not a box of text."""
    try:
        code = app(args=argv, prog_name="dhkit", standalone_mode=False)
    except _ClickException as exc:
        ctx = getattr(exc, "ctx", None)
        hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
        message = " ".join(exc.format_message().split())
        err_console.print(f"[bold red]error:[/] {escape(message)}{escape(hint)}", highlight=False)
        sys.exit(exc.exit_code)
    except _Abort:  # Ctrl-C in a batch command (README, "Stopping a command"): 130, as a shell reports it
        err_console.print("[bold red]interrupted[/] (Ctrl-C): nothing more was written")
        sys.exit(130)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
