"""``dhkit import``: a URDF's serial chain as a D-H robot file with the same FK."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from dhkit_cli.common import console, err_console, errors_to_exit, fail, make_parent, print_json


def register(app: typer.Typer) -> None:
    @app.command("import")
    @errors_to_exit
    def import_cmd(
        urdf: Annotated[Path, typer.Argument(help="The URDF file (plain URDF; run xacro first).")],
        base: Annotated[str, typer.Option("--base", help="The link the chain starts from (becomes frame 0's parent).")],
        tip: Annotated[str, typer.Option("--tip", help="The link the chain ends at (becomes the tool point).")],
        output: Annotated[Path, typer.Option("-o", "--output", help="The robot file to write.")],
        convention: Annotated[str, typer.Option(
            "--convention", help="standard (Rz Tz Tx Rx) or modified (Craig: Tx Rx Rz Tz).")] = "standard",
        name: Annotated[str | None, typer.Option("--name", help="Robot name (default: the URDF's).")] = None,
        parallel_tol: Annotated[float, typer.Option(
            "--parallel-tol", help="[rad] consecutive axes this close to parallel are taken as parallel (vendor "
            "files round pi to 3.1416); the FK deviation it costs is printed. 0 to 0.01.")] = 1e-4,
        json_out: Annotated[bool, typer.Option("--json", help="Print the result as JSON (SI units).")] = False,
    ) -> None:
        """Turn the chain BASE -> TIP of a URDF into a D-H robot file; its FK is checked against the URDF first."""
        from dhkit.model.urdf_import import MAX_PARALLEL_TOL, import_urdf

        if convention not in ("standard", "modified"):
            fail(f"--convention must be standard or modified; got '{convention}'", 2)
        if not 0.0 <= parallel_tol <= MAX_PARALLEL_TOL:
            fail(f"--parallel-tol {parallel_tol:g}: valid is 0 to {MAX_PARALLEL_TOL:g} rad")
        if output.is_dir():
            fail(f"-o {output}: is a folder; give a file name")
        result = import_urdf(urdf, base, tip, convention, name=name, parallel_tol=parallel_tol)
        make_parent(output)
        output.write_text(result.xml)
        for warning in result.warnings:
            err_console.print(f"[yellow]warning:[/] {escape(warning)}", highlight=False)
        if json_out:
            print_json({"output": str(output), "name": result.robot.name, "convention": convention,
                        "joints": list(result.joint_names), "position_error": result.position_error,
                        "orientation_error": result.orientation_error, "samples": result.samples,
                        "warnings": list(result.warnings)})
            return
        console.print(f"wrote {escape(str(output))}: {result.robot.name}, {result.robot.n} joints "
                      f"({', '.join(result.joint_names)}), {convention} D-H", highlight=False)
        console.print(f"FK check against the URDF on {result.samples} joint vectors: largest deviation "
                      f"{result.position_error:.2g} m, {result.orientation_error:.2g} rad", highlight=False)
