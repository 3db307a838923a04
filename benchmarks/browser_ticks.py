"""`dhkit run` with a browser on the Meshcat page: how many of the loop's ticks stay on time.

Runs ``dhkit run --robot knuckle --no-keyboard --sea hs=2.5,tp=9 --json --duration S`` (what ``make demo``
runs, bounded) in its own process, once with no browser and once with headless Chromium (Debian's
``/usr/bin/chromium`` through playwright; never ``playwright install``) showing the page the run prints,
and prints the server's tick statistics side by side: ticks, stale (the solver overran the tick), late
(slots in which no tick ran at all), and the fraction kept. Optional ``--busy N``
adds N busy processes. Run: ``.venv/bin/python benchmarks/browser_ticks.py [--seconds 30] [--busy 0]``.

On a machine shared with other sessions, Linux's autogroup scheduler gives each session an equal share
of the CPU whatever ``nice`` says; ``setsid sh -c 'echo -10 > /proc/self/autogroup; exec python
benchmarks/browser_ticks.py'`` (as root) gives this benchmark's session, browser included, the share an
otherwise idle machine would.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import subprocess
import sys
import threading
from pathlib import Path

from rich.console import Console
from rich.table import Table

ROOT = Path(__file__).resolve().parent.parent
DHKIT = ROOT / ".venv" / "bin" / "dhkit"
CHROMIUM = os.environ.get("DHKIT_CHROMIUM", "/usr/bin/chromium")
ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--no-first-run",
        "--disable-background-networking", "--disable-extensions", "--mute-audio"]


BUSY: list = []  # the --busy processes (not the browser's CPU)


def _descendants_cpu(root: int, skip: set) -> float:
    """CPU time [s] used so far by the live descendants of process ``root`` (not the subtrees in ``skip``)."""
    parents, cpu = {}, {}
    tick = os.sysconf("SC_CLK_TCK")
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parents[int(entry)] = int(fields[1])
        cpu[int(entry)] = (int(fields[11]) + int(fields[12])) / tick
    total = 0.0
    for pid in cpu:
        p = pid
        while p in parents and p != root and p not in skip and p > 1:
            p = parents[p]
        if p == root and pid != root:
            total += cpu[pid]
    return total


def one_run(seconds: float, browser: bool, extra: list[str], base: str | None = None) -> dict:
    """One bounded ``dhkit run``; with ``browser``, Chromium shows its page for the whole run. ``base``: a
    source tree (another commit, extracted) to run instead of this one (``PYTHONPATH``, ``python -m``)."""
    env = dict(os.environ)
    prefix = [str(DHKIT)]
    if base is not None:
        env["PYTHONPATH"] = base
        prefix = [sys.executable, "-m", "dhkit_cli.main"]
    cmd = [*prefix, "run", "--robot", "knuckle", "--no-keyboard", "--sea", "hs=2.5,tp=9", "--json",
           "--port", "0", "--duration", str(seconds), *extra]
    # python -m puts the working directory first on sys.path: run the other tree from its own folder
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    load = os.getloadavg()[0]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            cwd=base or None)
    url: list[str] = []
    lines: list[str] = []
    found = threading.Event()

    def read_err() -> None:
        for line in proc.stderr:
            lines.append(line.rstrip())
            m = re.search(r"Meshcat view: (\S+)", line)
            if m:
                url.append(m.group(1))
                found.set()

    threading.Thread(target=read_err, daemon=True).start()
    pw = page = chromium = None
    try:
        if browser:
            if not found.wait(120):
                raise RuntimeError("dhkit run printed no Meshcat URL:\n" + "\n".join(lines[-20:]))
            from playwright.sync_api import sync_playwright

            pw = sync_playwright().start()
            chromium = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
            page = chromium.new_page(viewport={"width": 1280, "height": 800})
            page.goto(url[0])
        out = proc.stdout.read()  # the JSON summary, at the end (stderr: the reader thread above)
        # the browser's CPU, before it closes
        browser_cpu = _descendants_cpu(os.getpid(), {proc.pid, *(b.pid for b in BUSY)}) if browser else 0.0
        proc.wait(timeout=seconds + 300)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)  # the run and its bridge, not yet the browser
    finally:
        if chromium is not None:
            chromium.close()
        if pw is not None:
            pw.stop()
        if proc.poll() is None:
            proc.kill()
    summary = json.loads(out)
    stats = summary.get("stats", {})
    notices = [line for line in lines if "falling behind" in line]
    every = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime  # the run and its Meshcat bridge
    return {"stats": stats, "notices": len(notices), "cpu_run": summary.get("cpu_s"), "cpu_all": every,
            "cpu_browser": browser_cpu, "inputs": int(summary.get("inputs", 0)), "load": load}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--busy", type=int, default=0, help="busy processes alongside (python -c 'while 1: pass')")
    parser.add_argument("--no-plain", action="store_true", help="only the run with the browser")
    parser.add_argument("--base", help="also run this source tree (e.g. main extracted with git archive, with "
                        "symlinks dhkit_cli -> cli and dhkit/robots -> ../robots) for a before/after table")
    parser.add_argument("extra", nargs="*", help="more `dhkit run` options (after --)")
    args = parser.parse_args()
    busy = [subprocess.Popen([sys.executable, "-c", "while 1: pass"]) for _ in range(args.busy)]
    BUSY.extend(busy)
    rows = []
    trees = ([("before", args.base)] if args.base else []) + [("this tree", None)]
    try:
        for browser in ([True] if args.no_plain else [False, True]):
            for label, tree in trees:  # before and after alternate: the machine's load changes slowly
                result = one_run(args.seconds, browser, args.extra, tree)
                rows.append((label, browser, result))
    finally:
        for p in busy:
            p.kill()
    table = Table(title=f"dhkit run --sea hs=2.5,tp=9 (knuckle, 50 Hz) for {args.seconds:g} s, {args.busy} busy "
                  "processes; shared 2-core machine (load average at each start in the last column)",
                  title_justify="left")
    for col in ("code", "browser", "slots", "ticks", "stale", "late", "kept", "falling_behind lines",
                "CPU run+Meshcat", "CPU browser", "load"):
        table.add_column(col, justify="right")
    for label, browser, result in rows:
        st = result["stats"]
        ticks, stale = st.get("ticks", 0), st.get("stale", 0)
        # the input client sends one input per slot for the whole run: the slots the loop should have filled
        # (the same count for either tree; the older one has no 'late' of its own)
        slots = max(result["inputs"], ticks + stale)
        late = slots - ticks - stale
        per_s = 1.0 / args.seconds
        table.add_row(label, "yes" if browser else "no", str(slots), str(ticks), str(stale), str(late),
                      f"{100 * ticks / max(slots, 1):.1f} %", str(result["notices"]),
                      f"{result['cpu_all'] * per_s:.2f} s/s", f"{result['cpu_browser'] * per_s:.2f} s/s" if browser
                      else "-", f"{result['load']:.1f}")
    Console(width=200).print(table)


if __name__ == "__main__":
    main()
