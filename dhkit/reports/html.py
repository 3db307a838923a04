"""Self-contained HTML reports: the PNGs embedded as base64, inline CSS, no script, no network."""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path
from typing import Any

from dhkit.jsonable import jsonable

_CSS = """
body { font-family: system-ui, -apple-system, Segoe UI, Roboto, sans-serif; margin: 2em auto; max-width: 1250px;
       color: #222; padding: 0 1em; }
h1 { font-size: 1.5em; margin-bottom: 0.2em; } h2 { font-size: 1.15em; margin-top: 1.6em; }
.sub { color: #555; margin-top: 0; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.92em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th { background: #f1f3f6; } td.l, th.l { text-align: left; }
img { max-width: 100%; border: 1px solid #ddd; margin: 0.4em 0; }
pre { background: #f7f7f7; padding: 0.8em; overflow-x: auto; font-size: 0.82em; }
.note { color: #555; font-size: 0.9em; }
"""


def image_tag(path: str | Path, alt: str = "") -> str:
    """An ``<img>`` with the PNG inline (data URI), so the page needs no other file."""
    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def table(rows: list[dict[str, Any]], columns: list[tuple[str, str]] | None = None) -> str:
    """An HTML table; ``columns`` are ``(key, header)``, text columns left-aligned."""
    if not rows:
        return "<p class='note'>(no rows)</p>"
    columns = columns or [(k, k) for k in rows[0]]
    head = "".join(
        f"<th class='{'l' if isinstance(rows[0].get(k), str) else ''}'>{html.escape(h)}</th>" for k, h in columns
    )
    body = []
    for row in rows:
        cells = []
        for key, _ in columns:
            value = row.get(key)
            cls = "l" if isinstance(value, str) else ""
            cells.append(f"<td class='{cls}'>{html.escape(_fmt(value))}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _fmt(value) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def page(title: str, subtitle: str, body: list[str]) -> str:
    return (
        f"<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        f"<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>"
        f"<h1>{html.escape(title)}</h1><p class='sub'>{html.escape(subtitle)}</p>"
        + "\n".join(body)
        + "</body></html>\n"
    )


def _write(path: str | Path, text: str) -> Path:
    path = Path(path)
    path.write_text(text, encoding="utf-8")
    return path


def _mm(value) -> str:
    """A length [m] in mm or m as fits (0 below a µm: round-off, not a measurement)."""
    from dhkit.reports.units import length_text

    return "–" if value is None else length_text(value, 4)


def _ms(value) -> str:
    from dhkit.reports.units import duration_text

    return "–" if value is None else duration_text(value)


def grid_report(result, summary: dict[str, Any], images: list[Path], path: str | Path) -> Path:
    """``report.html`` of one grid run: the key numbers, the plots, the full summary."""
    s = summary
    key = [
        {"quantity": "targets (n³, corners included)", "value": f"{s['targets']} ({s['n']}³)"},
        {"quantity": "reachable (best achievable < 0.1 mm)", "value": str(s["reachable"])},
        {"quantity": "within 1 mm of the best achievable", "value": f"{s['within_1mm_of_best']} / {s['targets']}"},
        {
            "quantity": "success (error ≤ tolerance), all / reachable",
            "value": f"{s['success']} / {s['success_reachable']}",
        },
        {"quantity": "joint-limit violations", "value": str(s["limit_violations"])},
        {"quantity": "time-limit hits", "value": str(s["time_limit_hits"])},
        {
            "quantity": "error median / p95 / max",
            "value": " / ".join(_mm(s["error_m"][k]) for k in ("median", "p95", "max")),
        },
        {
            "quantity": "error on reachable targets median / p95 / max",
            "value": " / ".join(_mm(s["error_reachable_m"][k]) for k in ("median", "p95", "max")),
        },
        {
            "quantity": "excess error median / p95 / max",
            "value": " / ".join(_mm(s["excess_m"][k]) for k in ("median", "p95", "max")),
        },
        {
            "quantity": "solve time median / p95 / max",
            "value": " / ".join(_ms(s["time_s"][k]) for k in ("median", "p95", "max")),
        },
        {"quantity": "stop reasons", "value": ", ".join(f"{k}: {v}" for k, v in s["reasons"].items())},
    ]
    body = [
        f"<h2>Summary</h2>{table(key, [('quantity', 'quantity'), ('value', 'value')])}",
        "<p class='note'>Excess error = solver error − best achievable error (dense FK sampling plus "
        "multi-start bounded Levenberg-Marquardt, cached): the fair measure at the unreachable box corners. "
        "Files next to this page: targets.csv (one row per target), summary.json.</p>",
        "<h2>Plots</h2>",
    ]
    body += [image_tag(p, p.stem) for p in images]
    body.append(f"<h2>summary.json</h2><pre>{html.escape(json.dumps(jsonable(s), indent=2))}</pre>")
    title = f"Grid report: {result.robot} · {result.solver}"
    return _write(path, page(title, result.settings_text(), body))


COMPARISON_COLUMNS = [
    ("robot", "robot"),
    ("spec", "solver"),
    ("targets", "targets"),
    ("reachable", "reachable"),
    ("within_1mm_of_best", "≤ 1 mm of best"),
    ("success", "success"),
    ("limit_violations", "limit viol."),
    ("time_limit_hits", "time-limit hits"),
    ("excess_p95_mm", "excess p95 [mm]"),
    ("excess_max_mm", "excess max [mm]"),
    ("time_median_ms", "time median [ms]"),
    ("time_p95_ms", "time p95 [ms]"),
    ("settings", "settings"),
]


def comparison_rows_display(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Comparison rows with lengths in mm and times in ms, for people."""
    out = []
    for row in rows:
        r = dict(row)
        for key in ("excess_p95", "excess_max"):
            r[f"{key}_mm"] = None if row[f"{key}_m"] is None else row[f"{key}_m"] * 1e3
        for key in ("time_median", "time_p95"):
            r[f"{key}_ms"] = None if row[f"{key}_s"] is None else row[f"{key}_s"] * 1e3
        out.append(r)
    return out


def comparison_report(results, rows: list[dict[str, Any]], plot: Path, path: str | Path) -> Path:
    """One page comparing grid runs across robots and solvers, with each run's error cloud."""
    body = [
        "<h2>Comparison</h2>",
        table(comparison_rows_display(rows), COMPARISON_COLUMNS),
        image_tag(plot, "comparison"),
        "<p class='note'>Each run has its own folder here with targets.csv, summary.json, the plots and "
        "its own report.html.</p>",
    ]
    for r in results:
        folder = Path(path).parent / run_folder(r)
        scatter = folder / "error_scatter.png"
        if scatter.is_file():
            body.append(f"<h2>{html.escape(r.label)}</h2>" + image_tag(scatter, r.label))
    return _write(path, page("Grid report: comparison", f"{len(results)} runs", body))


def run_folder(result) -> str:
    """The sub-folder name of one run in a comparison: ``<robot>-<solver>[-KEY=VALUE...][-warm]``."""
    return folder_name(result.robot, result.solver, result.settings.get("params", {}), result.warm)


def folder_name(robot: str, solver: str, params: dict[str, Any] | None = None, warm: bool = False) -> str:
    """``youbot-ga``, ``youbot-ga-max_generations=30``, ``youbot-dls-warm``: one folder per run."""
    extra = "".join(f"-{k}={v}" for k, v in sorted((params or {}).items()) if k not in ("tolerance", "time_limit"))
    return f"{robot}-{solver}{extra}" + ("-warm" if warm else "")


def tracking_report(result, summary: dict[str, Any], images: list[Path], path: str | Path) -> Path:
    """``report.html`` of one tracking run."""
    s = summary
    key = [
        {"quantity": "path / mode / rate", "value": f"{s['path']} / {s['mode']} / {s['rate_hz']:g} Hz"},
        {"quantity": "duration / steps", "value": f"{s['duration_s']:.3g} s / {s['steps']}"},
        {"quantity": "RMSE (desired vs actual tool position)", "value": _mm(s["rmse_m"])},
        {"quantity": "max error", "value": _mm(s["max_error_m"])},
        {"quantity": "share of the path that is reachable", "value": f"{s['reachable_fraction'] * 100:.1f} %"},
        {
            "quantity": "RMSE / max against the closest reachable path",
            "value": f"{_mm(s['rmse_vs_reachable_m'])} / {_mm(s['max_vs_reachable_m'])}",
        },
        {"quantity": "lag behind the reachable path (best alignment)", "value": _ms(s["lag_s"])},
        {"quantity": "RMSE after removing the lag", "value": _mm(s["rmse_lag_compensated_m"])},
        {
            "quantity": "solve time median / p95 / max",
            "value": " / ".join(_ms(s["solve_time_s"][k]) for k in ("median", "p95", "max")),
        },
        {
            "quantity": "limit violations (joint position, tool step, command step) / joint velocity",
            "value": f"{s['limit_violations']} / {s['velocity_violations']}",
        },
    ]
    body = [
        f"<h2>Summary</h2>{table(key, [('quantity', 'quantity'), ('value', 'value')])}",
        "<p class='note'>The same control loop as live teleoperation (input mapping, solver, joint "
        "position and velocity limits, simulated actuators), fed by a scripted path. Files next to this page: "
        "tracking.csv, summary.json.</p>",
        "<h2>Plots</h2>",
    ]
    body += [image_tag(p, p.stem) for p in images]
    body.append(f"<h2>summary.json</h2><pre>{html.escape(json.dumps(jsonable(s), indent=2))}</pre>")
    title = f"Tracking report: {result.robot} · {result.path} · {result.mode} mode"
    return _write(path, page(title, result.settings_text(), body))
