"""``dhkit rao``: a vessel's RAO table from Capytaine's BEM, written as the RAO CSV dhkit reads."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer

from dhkit_cli.common import console, errors_to_exit, fail, print_json


def _numbers(text: str, option: str) -> list[float]:
    """``"3:25:0.5"`` (start:stop:step, stop included) or ``"4,6,9"`` as numbers."""
    try:
        if ":" in text:
            start, stop, step = (float(p) for p in text.split(":"))
            if not step > 0 or stop < start:
                raise ValueError
            return [round(start + i * step, 9) for i in range(int(math.floor((stop - start) / step + 1e-9)) + 1)]
        return [float(p) for p in text.split(",") if p.strip()]
    except ValueError:
        fail(f"{option} '{text}' is not START:STOP:STEP or a comma-separated list of numbers")


def register(app: typer.Typer) -> None:
    @app.command("rao")
    @errors_to_exit
    def rao_cmd(
        out: Annotated[Path, typer.Option("--out", "-o", help="The RAO CSV to write (sea-report --rao reads it).")],
        hull: Annotated[str, typer.Option("--hull", help="box: a box hull of --length x --beam x --draft.")] = "box",
        mesh: Annotated[
            Path | None, typer.Option("--mesh", help="A hull mesh instead (STL, OBJ, GDF...; z up, waterline z=0).")
        ] = None,
        length: Annotated[float, typer.Option("--length", help="Box length \\[m].")] = 90.0,
        beam: Annotated[float, typer.Option("--beam", help="Box beam \\[m].")] = 20.0,
        draft: Annotated[float, typer.Option("--draft", help="Box draft \\[m].")] = 6.5,
        gm: Annotated[float, typer.Option("--gm", help="Transverse metacentric height GM \\[m].")] = 2.0,
        kxx: Annotated[float | None, typer.Option("--kxx", help="Roll radius of gyration \\[m]; 0.35 B.")] = None,
        kyy: Annotated[float | None, typer.Option("--kyy", help="Pitch radius of gyration \\[m]; 0.25 L.")] = None,
        kzz: Annotated[float | None, typer.Option("--kzz", help="Yaw radius of gyration \\[m]; 0.25 L.")] = None,
        roll_damping: Annotated[
            float, typer.Option("--roll-damping", help="Linear roll damping added, fraction of critical.")
        ] = 0.05,
        panel_size: Annotated[float, typer.Option("--panel-size", help="Box panel size \\[m].")] = 2.5,
        lid: Annotated[bool, typer.Option("--lid/--no-lid", help="Lid against irregular frequencies.")] = True,
        periods: Annotated[str, typer.Option("--periods", help="Wave periods \\[s]: START:STOP:STEP or a list.")] = (
            "3:25:0.5"
        ),
        headings: Annotated[
            str, typer.Option("--headings", help="Headings \\[deg] within 0..180 (180: head seas).")
        ] = "0:180:15",
        json_out: Annotated[bool, typer.Option("--json", help="Print the run's figures as JSON.")] = False,
    ) -> None:
        """Compute a vessel's RAOs with Capytaine (linear potential-flow BEM; pip install 'dhkit[rao]').

        The CSV's first line names the solver and every setting; the format is dhkit/sea/vessel.py's.
        """
        from dhkit.sea.rao import HullSpec, compute_rao
        from dhkit.sea.vessel import rao_to_csv

        if hull != "box":
            fail(f"--hull '{hull}' is not one of: box (or give --mesh FILE)")
        spec = HullSpec(length=length, beam=beam, draft=draft, gm=gm, kxx=kxx, kyy=kyy, kzz=kzz,
                        roll_damping=roll_damping, mesh=None if mesh is None else str(mesh), panel_size=panel_size,
                        lid=lid)
        period_list, heading_list = _numbers(periods, "--periods"), _numbers(headings, "--headings")
        if not json_out:
            console.print(f"Capytaine: {len(period_list)} periods x {len(heading_list)} headings ...")
        try:
            import capytaine

            capytaine.set_logging(level="ERROR")  # quiet: the CSV's header says the mesh and its settings
        except ImportError:
            pass  # compute_rao names the extra to install

        def progress(done: int, total: int) -> None:
            if not json_out and (done == total or done % max(1, total // 5) == 0):
                console.print(f"  {done}/{total} periods solved")

        result = compute_rao(spec, periods=period_list, headings_deg=heading_list, progress=progress)
        out.write_text(rao_to_csv(result.table), encoding="utf-8")
        figures = {"out": str(out), "panels": result.panels, "seconds": result.seconds,
                   "heave_period": result.heave_period, "heave_estimate": result.heave_estimate,
                   "roll_period": result.roll_period, "source": result.table.source}
        if json_out:
            print_json(figures)
            return
        console.print(f"wrote {out}: {result.panels} panels in {result.seconds:.0f} s; natural periods: heave "
                      f"{result.heave_period:.2f} s (hydrostatic estimate {result.heave_estimate:.2f} s), roll "
                      f"{result.roll_period:.2f} s")
