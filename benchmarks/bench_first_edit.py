"""A session's first drag and first pin: time to the first new frame and to settled.

The editor session (no browser) on the demo tube (20x30, its tab glued by 15 pins; it
has pins, so the first pin's kernels exist and only the drag is new) and on a plain
20x30 sheet (no pins, no drags): the scene is solved until settled, then either at
once (``--wait 0``: no time to compile ahead) or after the session had ``--wait``
seconds of idle time (it compiles a first drag's and pin's kernels ahead), a first
drag is sent and timed: from the message to the first frame of the dragged scene, and
to settled. A fresh process per case (kernels compiled by one case would serve the
next); compile counts of the drag itself are printed beside.

    python benchmarks/bench_first_edit.py [--wait 8]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

CASE = r"""
import json, sys, time, threading
import numpy as np
import shelljax as sj
from shelljax.assembly import compile_count
from shelljax.demos import tube
from shelljax.editor import Session
which, wait = sys.argv[1], float(sys.argv[2])
scene = tube(20, 30)[0] if which == "tube" else sj.Scene.rectangle(nx=20, ny=30)
scene = scene.without_self_contact()  # the editor's contact box off (as recorded)
s = Session(scene, iterations=20)
stop = threading.Event()
th = threading.Thread(target=s.run, args=(stop,), daemon=True)
th.start()
t0 = time.time()
while not s.settled and time.time() - t0 < 300:
    time.sleep(0.05)
time.sleep(wait)
node = s.scene.sheet.n_nodes - 1
c0 = compile_count()
f = s.frame_id
t = time.perf_counter()
s.handle({"type": "drag", "node": node, "target": (s.x[node] + [0, 0, 0.2]).tolist()})
while s.frame_id == f and time.perf_counter() - t < 120:
    time.sleep(0.002)
first = time.perf_counter() - t
while not s.settled and time.perf_counter() - t < 120:
    time.sleep(0.005)
settled = time.perf_counter() - t
print(json.dumps({"first": first, "settled": settled, "compiled": compile_count() - c0}))
stop.set()
th.join()
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--wait", type=float, default=8.0, help="idle seconds before the drag")
    args = ap.parse_args()
    print(f"load {os.getloadavg()[0]:.1f}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}\n")
    print("| scene | idle before the drag (s) | first frame (s) | settled (s) | kernels traced |")
    print("|---|---|---|---|---|")
    for which in ("tube", "sheet"):
        for wait in (0.0, args.wait):
            out = subprocess.run(
                [sys.executable, "-c", CASE, which, str(wait)],
                capture_output=True,
                text=True,
                check=True,
            ).stdout
            r = json.loads(out.strip().splitlines()[-1])
            print(
                f"| {which} | {wait:g} | {r['first']:.2f} | {r['settled']:.2f} | {r['compiled']} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
