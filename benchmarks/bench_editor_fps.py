"""Editor update rate while dragging: 3D-view position updates per second in the page.

Starts the editor server on an A4 sheet with 20x30 cells (1,200 triangles; ``--nx 60``:
60x90, 10,800 triangles), opens the
page in Debian's Chromium (Playwright), holds a node with the mouse and moves it in a
circle for ``--seconds``; counts the position frames the page applied to its WebGL
view (``shelljaxEditor.frames``) and the Newton time per frame on the server.
Without Playwright/Chromium it drives the same HTTP API from Python and counts the
frames on the Server-Sent Events stream instead (said in the table).

    python benchmarks/bench_editor_fps.py [--seconds 10] [--iterations 1] [--nx 60] [--lag 4]

Prints a table and saves it to ``benchmarks/results/editor_fps_{browser,python}_NXxNY.md``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np

import shelljax as sj
from shelljax.editor import EditorServer, Session

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run",
        "--use-gl=swiftshader", "--enable-unsafe-swiftshader"]  # fmt: skip


def post(srv, msg):
    h = {"Content-Type": "application/json", "X-Shelljax-Token": srv.token}
    req = urllib.request.Request(srv.base_url + "api/op", json.dumps(msg).encode(), h)
    return json.loads(urllib.request.urlopen(req).read())


def warm_up(srv, node):
    """Compile the drag kernels before timing (first JAX traces take seconds)."""
    s = srv.session
    p = s.x[node]
    for k in range(3):
        post(srv, {"type": "drag", "node": node, "target": (p + [0, 0, 0.1 * k]).tolist()})
        f = s.frame_id
        t0 = time.time()
        while s.frame_id == f and time.time() - t0 < 120:
            time.sleep(0.05)
    post(srv, {"type": "release", "node": node})


made = [float("nan")]  # frames/s the simulation produced (browser run)
renders = [float("nan")]  # 3D view renders a second (browser run)
renderer = [""]  # the page's WebGL renderer


def quiet(srv, timeout=120.0):
    """Wait until the session has settled and its checks (an eigenvalue solve) are done."""
    s, t0 = srv.session, time.time()
    while (not s.settled or s.checking) and time.time() - t0 < timeout:
        time.sleep(0.05)


CIRCLE = """([cx, cy]) => { window.__moves = 0; window.__mover = setInterval(() => {
    const a = 2 * Math.PI * window.__moves++ / 120;
    window.dispatchEvent(new MouseEvent("mousemove", { bubbles: true,
      clientX: cx + 60 * Math.sin(a), clientY: cy - 60 + 60 * Math.cos(a) }));
  }, 1000 / 60); }"""


def in_browser(srv, node, seconds):
    from playwright.sync_api import sync_playwright

    ms = []
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        page = b.new_page(viewport={"width": 1300, "height": 820})
        page.goto(srv.url)
        page.wait_for_function("window.shelljaxEditor && window.shelljaxEditor.x !== null")
        cx, cy = page.evaluate(f"window.shelljaxEditor.nodeScreen({node})")
        # a first drag from the page (the node it picks, its model built), released and
        # settled with its checks done: the timed drag is a designer's next one
        page.mouse.move(cx, cy)
        page.mouse.down()
        page.evaluate(CIRCLE, [cx, cy])
        page.wait_for_timeout(3000)
        page.evaluate("clearInterval(window.__mover)")
        page.mouse.up()
        quiet(srv)
        page.wait_for_timeout(500)  # the settled frame drawn
        cx, cy = page.evaluate(f"window.shelljaxEditor.nodeScreen({node})")
        page.mouse.move(cx, cy)
        page.mouse.down()
        f0 = page.evaluate("window.shelljaxEditor.frames")
        r0 = page.evaluate("window.shelljaxEditor.renders || 0")
        s0 = srv.session.frame_id
        t0 = time.perf_counter()
        # mouse moves at 60 Hz from inside the page, as a browser delivers them to a hand
        # on the mouse (Playwright's own moves arrive at a few per second on a loaded machine)
        page.evaluate(CIRCLE, [cx, cy])
        while time.perf_counter() - t0 < seconds:
            page.wait_for_timeout(100)
            ms.append(srv.session.stats.get("ms", float("nan")))
        frames = page.evaluate("window.shelljaxEditor.frames") - f0
        dt = time.perf_counter() - t0
        made[0] = (srv.session.frame_id - s0) / dt
        renders[0] = (page.evaluate("window.shelljaxEditor.renders") - r0) / dt
        renderer[0] = page.evaluate("window.shelljaxEditor.glRenderer || ''")
        k = page.evaluate("clearInterval(window.__mover) || window.__moves")
        page.mouse.up()
        page.screenshot(path=str(Path(__file__).parent / "results" / "editor_fps.png"))
        b.close()
    return frames / dt, k / dt, ms, "Chromium page (frames applied to the WebGL view)"


def from_python(srv, node, seconds):
    frames = [0]
    stop = threading.Event()

    def listen():  # count frames with new positions (a state event re-sends the last one)
        last, is_frame = None, False
        with urllib.request.urlopen(f"{srv.base_url}api/events?token={srv.token}") as r:
            for line in r:
                if line.startswith(b"event:"):
                    is_frame = line.startswith(b"event: frame")
                elif is_frame and line.startswith(b"data:"):
                    fid = json.loads(line[5:])["frame"]
                    frames[0] += fid != last
                    last = fid
                if stop.is_set():
                    return

    threading.Thread(target=listen, daemon=True).start()
    time.sleep(1.0)
    p = srv.session.x[node].copy()
    f0, t0, k, ms = frames[0], time.perf_counter(), 0, []
    while time.perf_counter() - t0 < seconds:
        a = 2 * math.pi * k / 120
        post(srv, {"type": "drag", "node": node,
                   "target": (p + 0.4 * np.array([math.sin(a), 0, 1 - math.cos(a)])).tolist()})  # fmt: skip
        time.sleep(0.016)
        ms.append(srv.session.stats.get("ms", float("nan")))
        k += 1
    dt = time.perf_counter() - t0
    stop.set()
    post(srv, {"type": "release", "node": node})
    return (frames[0] - f0) / dt, k / dt, ms, "Python SSE client (frames on the stream)"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--iterations", type=int, default=20, help="most Newton iterations per solve")
    ap.add_argument("--client", choices=("auto", "browser", "python"), default="auto")
    ap.add_argument("--nx", type=int, default=20, help="cells across (ny = 1.5 nx): 20 or 60")
    ap.add_argument("--lag", type=int, default=None, help="Session lag (default: the editor's)")
    args = ap.parse_args()
    nx, ny = args.nx, (3 * args.nx) // 2
    scene = sj.Scene.rectangle(nx=nx, ny=ny).without_self_contact()
    kw = {} if args.lag is None else {"lag": args.lag}
    session = Session(scene, iterations=args.iterations, **kw)
    srv = EditorServer(session, port=0).start()
    # near a corner, as on the 20 x 30 sheet (a ray exactly at a corner may miss the sheet)
    node = (ny - 2) * (nx + 1) + nx - 2
    (Path(__file__).parent / "results").mkdir(exist_ok=True)
    warm_up(srv, node)
    quiet(srv)
    load0 = os.getloadavg()[0]
    try:
        import playwright  # noqa: F401

        have_browser = os.path.exists(CHROMIUM)
    except ImportError:
        have_browser = False
    if args.client != "auto":
        have_browser = args.client == "browser"
    fps, moves, ms, how = (in_browser if have_browser else from_python)(srv, node, args.seconds)
    load1 = os.getloadavg()[0]
    srv.stop()
    ms = np.array([m for m in ms if m == m])
    rows = [
        ("sheet", f"{scene.sheet.n_triangles} triangles, {scene.sheet.n_nodes} nodes"),
        ("measured by", how),
        ("Newton iterations per frame", f"1 (up to {args.iterations} per warm-started solve)"),
        ("lagged factorisation (frames per factorisation, at most)", f"{session.lag + 1}"),
        ("3D view updates while dragging", f"{fps:.1f} frames/s"),
        ("frames produced by the simulation", f"{made[0]:.1f} /s"),
        ("mouse moves sent", f"{moves:.0f} /s"),
        ("3D view renders (positions and overlays)", f"{renders[0]:.1f} /s"),
        ("WebGL renderer", renderer[0] or "-"),
        ("server time per frame (one Newton iteration), median", f"{np.median(ms):.0f} ms"),
        ("load average (1 min) before / after", f"{load0:.1f} / {load1:.1f} on {os.cpu_count()} cores"),
        ("machine", f"{platform.machine()}, {platform.python_version()}, jax {__import__('jax').__version__}"),
        ("date", datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")),
    ]  # fmt: skip
    table = "| quantity | value |\n|---|---|\n" + "\n".join(f"| {a} | {b} |" for a, b in rows)
    print(table)
    out = (
        Path(__file__).parent
        / "results"
        / f"editor_fps_{'browser' if have_browser else 'python'}_{nx}x{ny}.md"
    )
    out.write_text(table + "\n")


if __name__ == "__main__":
    main()
