"""The ``dhkit`` command: one Typer app, each group of commands in its own module under ``commands/``."""

from __future__ import annotations

import typer

from dhkit_cli.commands import ik, live, reports, robots, serve

app = typer.Typer(
    name="dhkit",
    help="Drive any crane or robot arm described by a D-H table from one universal input device.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

for module in (robots, ik, serve, reports, live):
    module.register(app)
robots.register_tour(app)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
