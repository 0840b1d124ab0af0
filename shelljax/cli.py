"""Command line: ``shelljax demo NAME --out DIR``."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

__all__ = ["main"]


def _simulate(scene, options: dict, out: Path, name: str) -> int:
    from . import export
    from .newton import solve

    out.mkdir(parents=True, exist_ok=True)
    print(
        f"[shelljax] {name}: {scene.sheet.n_nodes} nodes, {scene.sheet.n_triangles} triangles, "
        f"{len(scene.sheet.hinges)} hinges, {len(scene.pins)} pins",
        flush=True,
    )
    t0 = time.perf_counter()

    def progress(it, x, rec):
        if it == 1 or it % 10 == 0:
            print(
                f"  iter {it:4d}  energy {rec['energy']:.6g}  |g| {rec['grad_norm']:.2e}",
                flush=True,
            )

    res = solve(scene, callback=progress, **options)
    files = [
        export.write_state(scene, res.x, out / f"{name}.obj"),
        export.write_state(scene, res.x, out / f"{name}.vtu"),
        scene.sheet.write(out / f"{name}_template.obj"),
        export.side_by_side(scene, res.x, out / f"{name}.png", title=name),
    ]
    for f in files:
        print(f"  wrote {f}")
    dt = time.perf_counter() - t0
    print(
        f"[shelljax] {name}: {'converged' if res.converged else 'NOT CONVERGED'} ({res.status}), "
        f"{res.iterations} iterations, energy {res.energy:.6g}, |g| {res.grad_norm:.2e}, "
        f"{dt:.1f} s -> {out.resolve()}"
    )
    return 0 if res.converged else 1


def main(argv: list[str] | None = None) -> int:
    from .demos import DEMOS

    ap = argparse.ArgumentParser(prog="shelljax", description=__doc__)
    sub = ap.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("demo", help="simulate a built-in design and write its files")
    d.add_argument("name", choices=sorted(DEMOS))
    d.add_argument("--out", default="out", type=Path)
    args = ap.parse_args(argv)
    if args.cmd == "demo":
        scene, opts = DEMOS[args.name]()
        return _simulate(scene, opts, args.out, args.name)
    return 2


if __name__ == "__main__":
    sys.exit(main())
