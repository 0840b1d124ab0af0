"""Command line: ``shelljax demo NAME --out DIR``, ``shelljax run SCENE.json --out DIR``."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

__all__ = ["main", "DEMO_NAMES"]

# The names of shelljax.demos.DEMOS, spelled out so that building the parser (and
# ``shelljax --help``) imports neither the demos nor JAX; tests/test_startup.py checks
# that the two agree.
DEMO_NAMES = ("animal", "boat", "boat_gravity", "crown", "tube")


def _simulate(scene, options: dict, out: Path, name: str, report=None) -> int:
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
                f"  iter {it:4d}  energy {rec['energy']:.6g}  |g| {rec['grad_norm']:.2e}"
                + (f"  (closing stage {rec['stage'] + 1})" if "stage" in rec else "")
                + ("  (contact-free)" if rec.get("phase") == 0 else "")
                + ("  (with contact)" if rec.get("phase") == 1 else ""),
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
    if report is not None:  # a demo's own measurements of its result
        print(report(scene, res.x), flush=True)
    dt = time.perf_counter() - t0
    print(
        f"[shelljax] {name}: {'converged' if res.converged else 'NOT CONVERGED'} ({res.status}), "
        f"{res.iterations} iterations, energy {res.energy:.6g}, |g| {res.grad_norm:.2e}, "
        + (
            ""
            if res.stable is None
            else f"{'intersection-free' if res.intersection_free else 'SELF-INTERSECTING'}"
            f"{' (along glued seams only)' if res.seams_cross else ''}, "
            f"{'stable' if res.stable else 'UNSTABLE (saddle)'}, "
        )
        + f"{dt:.1f} s -> {out.resolve()}"
    )
    return 0 if res.converged else 1


def _export_template(args) -> int:
    from .io import SceneFileError, load_with_options
    from .newton import solve
    from .template import PAPER_SIZES, export_template

    try:
        scene, opts = load_with_options(args.scene)
    except SceneFileError as e:
        print(f"shelljax export-template: {e}", file=sys.stderr)
        return 2
    paper = args.paper
    if paper not in PAPER_SIZES:  # "WxH" in millimetres
        try:
            paper = tuple(float(v) for v in paper.lower().split("x"))
        except ValueError:
            pass  # export_template names the valid papers
    x = None
    if args.fold_hints:  # the folds are where the equilibrium bends
        res = solve(scene, **opts)
        print(f"  {res.summary()}")
        x = res.x
    try:
        files = export_template(
            scene,
            args.out,
            unit_mm=args.unit_mm,
            paper=paper,
            fold_hints=True if args.fold_hints else None,  # None: the creases' folds
            x=x,
            glue_tabs=args.glue_tabs,
            landscape=args.landscape or None,  # None: the orientation that fits best
            fit=args.fit,
        )
    except ValueError as e:
        print(f"shelljax export-template: {e}", file=sys.stderr)
        return 2
    for f in files:
        print(f"  wrote {f}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="shelljax", description=__doc__)
    sub = ap.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("demo", help="simulate a built-in design and write its files")
    # names checked after parsing, against the demos themselves (help needs no JAX)
    d.add_argument("name", help="one of: " + ", ".join(DEMO_NAMES))
    d.add_argument("--out", default="out", type=Path)
    d.add_argument(
        "--gravity",
        action="store_true",
        help="add the weight of 80 g/m² paper, starting from the weightless equilibrium",
    )
    d.add_argument(
        "--no-contact",
        action="store_true",
        help="without self-contact (the thesis' model: layers may pass through each other); "
        "by default a scene has it: closed contact-free, then settled with the barrier on "
        "(glued layers rest one barrier distance apart)",
    )
    d.add_argument(
        "--contact",
        action="store_true",
        help="self-contact on (the default since 2026-12-24; kept for older scripts)",
    )
    t = sub.add_parser(
        "export-template", help="write a printable true-scale template (PDF or SVG) of a scene"
    )
    t.add_argument("scene", type=Path, help="scene file (JSON)")
    t.add_argument("--out", required=True, type=Path, help="FILE.pdf or FILE.svg")
    t.add_argument("--unit-mm", type=float, default=100.0, help="millimetres per sheet unit")
    t.add_argument("--paper", default="A4", help="A3, A4, A5, letter, legal or WxH in mm")
    t.add_argument("--landscape", action="store_true", help="turn the paper (default: best fit)")
    t.add_argument(
        "--fit",
        choices=("auto", "tile", "shrink"),
        default="auto",
        help="auto: true scale, else shrink by <= 15%%, else tile; tile: always true scale",
    )
    t.add_argument("--fold-hints", action="store_true", help="solve the scene and mark its folds")
    t.add_argument("--glue-tabs", action="store_true", help="add glue tabs next to pins")
    r = sub.add_parser("run", help="simulate a scene file (see shelljax.save) and write its files")
    r.add_argument("scene", type=Path, help="scene file (JSON)")
    r.add_argument("--out", default="out", type=Path)
    r.add_argument("--max-step", type=float, default=None, help="cap on a Newton step")
    e = sub.add_parser("edit", help="open the interactive editor (local web page)")
    e.add_argument("scene", nargs="?", type=Path, help="scene file to edit (created on save)")
    e.add_argument("--port", type=int, default=8765, help="port on 127.0.0.1 (0: any free)")
    e.add_argument("--no-browser", action="store_true", help="do not open a browser")
    args = ap.parse_args(argv)
    if args.cmd == "export-template":
        return _export_template(args)
    if args.cmd == "edit":
        from .editor.server import serve
        from .io import SceneFileError

        try:
            return serve(path=args.scene, port=args.port, open_browser=not args.no_browser)
        except (SceneFileError, OSError) as err:
            print(f"shelljax edit: {err}", file=sys.stderr)
            return 2
    if args.cmd == "demo":
        from .demos import DEMOS, REPORTS, with_gravity
        from .io import SOLVE_OPTIONS, save

        if args.name not in DEMOS:
            print(
                f"shelljax demo: unknown demo {args.name!r}; choose from {', '.join(sorted(DEMOS))}",
                file=sys.stderr,
            )
            return 2
        name = "boat" if args.name == "boat_gravity" else args.name
        if args.gravity or args.name == "boat_gravity":
            print(f"[shelljax] {name}: solving without gravity first", flush=True)
            try:
                scene, opts, before = with_gravity(name)
            except ValueError as err:
                print(f"shelljax demo: {err}", file=sys.stderr)
                return 2
            print(f"  {before}", flush=True)
        else:
            scene, opts = DEMOS[args.name]()
        # the scene simulated, as a file users can start from (`shelljax run NAME.json`);
        # only plain solver options are stored (not e.g. a demo's x0)
        stored = {k: v for k, v in opts.items() if k in SOLVE_OPTIONS}
        label = f"{name}_gravity" if scene.gravity and not name.endswith("_gravity") else name
        if args.no_contact:
            scene, label = scene.without_self_contact(), f"{label}_contact_free"
        print(f"  wrote {save(scene, args.out / f'{label}.json', solve=stored)}")
        return _simulate(scene, opts, args.out, label, REPORTS.get(name))
    if args.cmd == "run":
        from .io import SceneFileError, load_with_options

        try:
            scene, opts = load_with_options(args.scene)
        except SceneFileError as err:
            print(f"shelljax run: {err}", file=sys.stderr)
            return 2
        if args.max_step is not None:
            opts["max_step"] = args.max_step
        return _simulate(scene, opts, args.out, args.scene.stem)
    return 2


if __name__ == "__main__":
    sys.exit(main())
