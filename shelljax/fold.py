"""FOLD export and import: the origami community's JSON format (FOLD spec 1.1).

The crease pattern is the template (frame 0, 2D); with a state ``x`` a second frame
in ``file_frames`` holds the folded form (3D coordinates, same topology). Edge
assignments: ``"B"`` boundary (outline and cuts), ``"M"`` / ``"V"`` mountain / valley
where the edge bends by more than ``threshold`` (or, without ``x``, where a crease
has a rest angle), ``"U"`` declared creases with no direction, ``"F"`` otherwise.
Directions are seen from the printed side (+z of the template, where the
counter-clockwise faces' normals point); FOLD's sign: ``edges_foldAngle`` > 0 is a
valley. Pins are kept as the custom property ``"shelljax:pins"``, per-edge bending
stiffness factors as ``"shelljax:edges_stiffness"``.

:func:`read_fold` reads a crease pattern back (M/V edges become creases whose rest
angle is the hinge-signed fold angle, ``rest_angle = -radians(edges_foldAngle)``),
either on its own faces or meshed anew with :mod:`shelljax.outline`;
:func:`fold_params` and :func:`with_fold_fraction` fold it part way.

Spec: https://github.com/edemaine/fold/blob/main/doc/spec.md
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .fileio import atomic_write
from .freecut import apply_cut_edges
from .restshape import check_printable

__all__ = [
    "FOLD_THRESHOLD",
    "FoldError",
    "FoldImport",
    "edge_fold_angles",
    "edge_assignments",
    "fold_params",
    "read_fold",
    "scene_from_pattern",
    "to_fold",
    "with_fold_fraction",
    "write_fold",
]

FOLD_THRESHOLD = float(np.deg2rad(30.0))
"""Default |bend angle| (radians) above which an edge counts as a fold."""


def edge_fold_angles(scene, x: np.ndarray) -> np.ndarray:
    """(E,) FOLD fold angle in radians per edge of ``scene.sheet`` at state x (n, 3).

    Positive is a valley seen from the printed side (+z), i.e. the two faces turn
    towards the side their normals point to; 0 on boundary edges.
    """
    import jax

    from .elements import hinge
    from .export import check_state

    sheet = scene.sheet
    x = check_state(scene, x)
    out = np.zeros(len(sheet.edges))
    if len(sheet.hinges):
        th = np.asarray(jax.jit(jax.vmap(hinge.dihedral_angle))(x[sheet.hinges]))
        # the hinge angle is negative when both wings turn towards +n (checked in tests)
        out[sheet.hinge_edges] = -th
    return out


def _crease_rest_angles(scene) -> tuple[np.ndarray, np.ndarray]:
    """(E,) FOLD-signed rest angle of declared creases, (E,) bool: edge is a declared crease."""
    sheet = scene.sheet
    n = sheet.n_nodes
    key = sheet.edges[:, 0] * n + sheet.edges[:, 1]
    rest = np.zeros(len(key))
    declared = np.zeros(len(key), dtype=bool)
    for c in scene.creases:
        a, b = c.edge
        i = int(np.searchsorted(key, a * n + b))
        if i < len(key) and key[i] == a * n + b:
            rest[i] = -c.rest_angle  # same sign flip as edge_fold_angles
            declared[i] = True
    return rest, declared


def _crease_stiffness(scene) -> np.ndarray:
    """(E,) bending stiffness factor per edge (1 where no crease says otherwise)."""
    sheet = scene.sheet
    n = sheet.n_nodes
    key = sheet.edges[:, 0] * n + sheet.edges[:, 1]
    out = np.ones(len(key))
    for c in scene.creases:
        i = int(np.searchsorted(key, c.edge[0] * n + c.edge[1]))
        if i < len(key) and key[i] == c.edge[0] * n + c.edge[1]:
            out[i] = c.stiffness
    return out


def _edges_faces(sheet) -> list[list[int | None]]:
    """Per edge [face on its left, face on its right] (FOLD's manifold convention), None if none.

    Left of edge (a, b) is the counter-clockwise face that traverses it from a to b.
    """
    t = sheet.triangles
    u = t.ravel()
    v = np.roll(t, -1, axis=1).ravel()
    tri = np.repeat(np.arange(len(t)), 3)
    n = sheet.n_nodes
    keys = sheet.edges[:, 0] * n + sheet.edges[:, 1]
    e = np.searchsorted(keys, np.minimum(u, v) * n + np.maximum(u, v))
    out: list[list[int | None]] = [[None, None] for _ in range(len(keys))]
    for ei, ti, fwd in zip(e.tolist(), tri.tolist(), (u < v).tolist(), strict=True):
        out[ei][0 if fwd else 1] = ti
    return out


def edge_assignments(
    scene, x: np.ndarray | None = None, threshold: float = FOLD_THRESHOLD
) -> tuple[np.ndarray, np.ndarray]:
    """FOLD assignment and fold angle of every edge of ``scene.sheet``.

    An interior edge is a mountain or valley where ``|angle(x)| > threshold``, or where
    a crease has a non-zero rest angle (then the rest angle's sign decides unless x
    bends it beyond the threshold).

    Returns:
        (assignment (E,) of ``"B" "M" "V" "F" "U"``, angle (E,) radians, FOLD sign,
        0 for B/F/U edges).
    """
    if not (np.isfinite(threshold) and threshold >= 0):
        raise ValueError(f"threshold must be finite and >= 0, got {threshold}")
    sheet = scene.sheet
    boundary = sheet.edge_triangles[:, 1] < 0
    rest, declared = _crease_rest_angles(scene)
    ang = np.zeros(len(sheet.edges)) if x is None else edge_fold_angles(scene, x)
    use = np.where(np.abs(ang) > threshold, ang, np.where(rest != 0.0, rest, 0.0))
    folded = (np.abs(ang) > threshold) | (rest != 0.0)
    asg = np.full(len(use), "F", dtype="<U1")
    asg[declared] = "U"
    asg[folded & (use > 0)] = "V"
    asg[folded & (use < 0)] = "M"
    asg[boundary] = "B"
    angle = np.where(np.isin(asg, ["M", "V"]), use, 0.0)
    return asg, angle


def to_fold(
    scene, x: np.ndarray | None = None, threshold: float = FOLD_THRESHOLD, title: str = ""
) -> dict:
    """The scene's template (and folded state x (n, 3), if given) as a FOLD dict.

    Keys: ``file_spec``, ``file_creator``, ``file_classes``, ``frame_title``,
    ``frame_classes`` (``creasePattern``), ``frame_attributes``, ``frame_unit``,
    ``vertices_coords`` (n, 2), ``faces_vertices`` (m, 3, counter-clockwise),
    ``edges_vertices`` (E, 2), ``edges_faces`` (E, 2: left and right face or None), ``edges_assignment`` (E,),
    ``edges_foldAngle`` (E,, degrees), ``shelljax:pins``, ``shelljax:edges_stiffness``
    (E,), and with x ``file_frames``:
    one ``foldedForm`` frame inheriting the topology with 3D ``vertices_coords``.
    """
    from . import __version__

    check_printable(scene, "crease pattern")
    sheet = scene.sheet
    asg, angle = edge_assignments(scene, x, threshold)
    has_open = bool(len(sheet.boundary_half_edges))
    fold = {
        "file_spec": 1.1,
        "file_creator": f"shelljax {__version__}",
        "file_classes": ["singleModel"],
        "frame_title": title or "shelljax template",
        "frame_classes": ["creasePattern"],
        "frame_attributes": ["2D", "manifold"],
        "frame_unit": "unit",
        "vertices_coords": sheet.vertices.tolist(),
        "faces_vertices": sheet.triangles.tolist(),
        "edges_vertices": sheet.edges.tolist(),
        "edges_faces": _edges_faces(sheet),
        "edges_assignment": asg.tolist(),
        "edges_foldAngle": np.round(np.rad2deg(angle), 9).tolist(),
        "shelljax:edges_stiffness": _crease_stiffness(scene).tolist(),
        "shelljax:pins": [
            {
                side: {
                    "center": list(h.center),
                    "angle": h.angle,
                    "size": h.size,
                    "flip": h.flip,
                }
                for side, h in (("a", p.a), ("b", p.b))
            }
            for p in scene.pins
        ],
    }
    if has_open:
        fold["frame_attributes"].append("boundary")
    if x is not None:
        x = np.asarray(x, dtype=float)  # checked by edge_assignments
        fold["file_frames"] = [
            {
                "frame_classes": ["foldedForm"],
                "frame_attributes": ["3D"],
                "frame_parent": 0,
                "frame_inherit": True,
                "frame_title": "simulated folded state",
                "vertices_coords": x.tolist(),
            }
        ]
    return fold


def write_fold(scene, path, x: np.ndarray | None = None, threshold: float = FOLD_THRESHOLD) -> Path:
    """Write :func:`to_fold` as JSON to ``path`` (``.fold``), atomically; returns the path."""
    data = to_fold(scene, x, threshold)
    return atomic_write(path, json.dumps(data, indent=1))


# ---------------------------------------------------------------------- import
CREASE_KINDS = ("M", "V", "U")
"""Edge assignments that become creases (rest angle from ``edges_foldAngle``)."""

ASSIGNMENTS = ("B", "M", "V", "F", "U", "C", "J")


class FoldError(ValueError):
    """A FOLD file cannot be read as a crease pattern; the message names the problem."""


@dataclass(frozen=True, eq=False)
class FoldImport:
    """What :func:`read_fold` made: the scene and, if the file has a folded form, a start state.

    x0: (n, 3) the folded-form frame's coordinates carried to the scene's nodes, or None.
    """

    scene: object
    x0: np.ndarray | None


def fold_params(scene, fraction) -> dict:
    """Design parameters with every crease's rest angle scaled by ``fraction`` (0..1).

    ``fraction`` may be a JAX tracer: ``sj.equilibrium(scene, fold_params(scene, f))``
    is differentiable in f (the rest angles are the ``rest_angle`` design parameter).
    """
    return {"rest_angle": fraction * scene.default_params()["rest_angle"]}


def with_fold_fraction(scene, fraction: float):
    """New scene whose creases' rest angles are ``fraction`` times the given ones."""
    from .scene import SceneError

    if not np.isfinite(fraction):
        raise SceneError(f"fold fraction must be finite, got {fraction!r}")
    return scene._with(
        creases=tuple(replace(c, rest_angle=float(fraction) * c.rest_angle) for c in scene.creases)
    )


def _load_json(source) -> dict:
    if isinstance(source, dict):
        return source
    try:
        data = json.loads(Path(source).read_text())
    except json.JSONDecodeError as e:
        raise FoldError(f"{source}: not JSON ({e})") from None
    if not isinstance(data, dict):
        raise FoldError(f"{source}: a FOLD file is a JSON object")
    return data


def _triangulate_face(face: list[int], p: np.ndarray) -> list[tuple[int, int, int]]:
    """Ear-clipping triangles (counter-clockwise) of one simple polygon face."""
    f = list(face)
    q = p[f]
    area = np.sum(q[:, 0] * np.roll(q[:, 1], -1) - np.roll(q[:, 0], -1) * q[:, 1])
    if area < 0:
        f = f[::-1]
    out = []
    while len(f) > 3:
        k = len(f)
        for i in range(k):
            a, b, c = f[i - 1], f[i], f[(i + 1) % k]
            u, w = p[b] - p[a], p[c] - p[a]
            if u[0] * w[1] - u[1] * w[0] <= 0:
                continue  # reflex or collinear corner
            others = [v for v in f if v not in (a, b, c)]
            if others and _in_triangle(p[others], p[a], p[b], p[c]).any():
                continue
            out.append((a, b, c))
            del f[i]
            break
        else:
            raise FoldError(f"face {face} is not a simple polygon (no ear to clip)")
    out.append(tuple(f))
    return out


def _in_triangle(q, a, b, c) -> np.ndarray:
    """(k,) bool: q (k, 2) inside or on counter-clockwise triangle abc."""

    def side(p0, p1):
        d = p1 - p0
        return d[0] * (q[:, 1] - p0[1]) - d[1] * (q[:, 0] - p0[0])

    return (side(a, b) >= 0) & (side(b, c) >= 0) & (side(c, a) >= 0)


def _loops_of(edges: np.ndarray) -> list[list[int]]:
    """Closed loops (node ids) of an edge set in which every node has degree 2."""
    nb: dict[int, list[int]] = {}
    for a, b in edges.tolist():
        nb.setdefault(a, []).append(b)
        nb.setdefault(b, []).append(a)
    bad = [v for v, n in nb.items() if len(n) != 2]
    if bad:
        raise FoldError(f"the boundary edges do not form closed loops at vertices {bad[:10]}")
    loops, seen = [], set()
    for s in sorted(nb):
        if s in seen:
            continue
        loop, prev, v = [s], None, s
        seen.add(s)
        while True:
            a, b = nb[v]
            nxt = b if a == prev else a
            if nxt == s:
                break
            loop.append(nxt)
            seen.add(nxt)
            prev, v = v, nxt
        loops.append(loop)
    return loops


def scene_from_pattern(
    loops,
    lines,
    kinds,
    angles,
    edge_length: float | None = None,
    min_angle: float = 25.0,
    crease_stiffness: float = 1.0,
    free_stiffness: float = 0.1,
    fold_fraction: float = 1.0,
):
    """A meshed scene from a crease pattern drawn as loops and lines.

    Args:
        loops: the outline and holes, closed polylines (k, 2).
        lines: (L,) segments or polylines (k, 2).
        kinds: (L,) FOLD assignment per line: ``"M" "V"`` (driven creases), ``"U"``
            (a free hinge, rest angle 0, stiffness ``free_stiffness``), ``"C"`` (cut),
            ``"F" "J"`` (facet lines: ignored, the mesher makes its own facets), ``"B"``
            (ignored: the outline is ``loops``).
        angles: (L,) FOLD fold angle in radians (valley > 0), used for M and V.
        edge_length, min_angle: see :func:`shelljax.outline.mesh_outline`.
        crease_stiffness: stiffness factor of M and V creases.
        fold_fraction: scales the rest angles (see :func:`with_fold_fraction`).
    Returns:
        a :class:`~shelljax.scene.Scene` with one :class:`~shelljax.scene.Crease` per
        mesh edge on an M, V or U line, cut along the C lines.
    """
    from .mesh import Sheet
    from .outline import mesh_outline
    from .scene import Crease, Scene

    kinds = list(kinds)
    angles = np.asarray(angles, float).reshape(len(kinds))
    bad = sorted({k for k in kinds if k not in ASSIGNMENTS})
    if bad:
        raise FoldError(f"unknown line kinds {bad}; use one of {ASSIGNMENTS}")
    use = [i for i, k in enumerate(kinds) if k in ("M", "V", "U", "C")]
    m = mesh_outline(loops, [lines[i] for i in use], edge_length, min_angle)
    sheet = Sheet(m.vertices, m.triangles)
    creases, cuts = [], []
    interior = sheet.edge_triangles[:, 1] >= 0
    n = sheet.n_nodes
    ekey = sheet.edges[:, 0] * n + sheet.edges[:, 1]
    for e, s in zip(m.edges.tolist(), m.sources.tolist(), strict=True):
        if s < len(loops):
            continue
        i = use[s - len(loops)]
        j = int(np.searchsorted(ekey, e[0] * n + e[1]))
        if not interior[j]:
            continue  # a line along the outline is outline
        if kinds[i] == "C":
            cuts.append(e)
        elif kinds[i] == "U":
            creases.append(Crease(tuple(e), 0.0, float(free_stiffness)))
        else:
            rest = -float(angles[i]) * float(fold_fraction)  # hinge sign: see edge_fold_angles
            creases.append(Crease(tuple(e), rest, float(crease_stiffness)))
    scene = Scene(sheet, creases=tuple(creases))
    return apply_cut_edges(scene, np.array(cuts, dtype=np.int64).reshape(-1, 2))


def _fold_angles(data: dict, kinds: list[str]) -> np.ndarray:
    """(E,) FOLD fold angles in radians; M/V without an angle fold fully (∓180°)."""
    E = len(kinds)
    raw = data.get("edges_foldAngle")
    ang = np.full(E, np.nan)
    if raw is not None:
        if len(raw) != E:
            raise FoldError(f"edges_foldAngle has {len(raw)} entries for {E} edges")
        ang = np.array([np.nan if a is None else float(a) for a in raw])
    default = np.array([{"M": -180.0, "V": 180.0}.get(k, 0.0) for k in kinds])
    ang = np.where(np.isnan(ang), default, ang)
    if np.any(np.abs(ang) > 180.0):
        raise FoldError("edges_foldAngle must lie in [-180, 180] degrees")
    for want, k in ((1, "V"), (-1, "M")):
        wrong = [i for i in range(E) if kinds[i] == k and np.sign(ang[i]) == -want]
        if wrong:
            raise FoldError(f"{k} edges {wrong[:10]} have fold angles of the wrong sign")
    return np.deg2rad(ang)


def read_fold(
    source,
    edge_length: float | None = None,
    min_angle: float = 25.0,
    crease_stiffness: float = 1.0,
    free_stiffness: float = 0.1,
    fold_fraction: float = 1.0,
) -> FoldImport:
    """Read a FOLD crease pattern (path or dict) as a scene.

    Frame 0 must be a flat crease pattern: ``vertices_coords`` (n, 2) (or 3D with
    z = 0), ``edges_vertices`` and ``edges_assignment`` (default ``"U"``), optional
    ``edges_foldAngle`` (degrees, valley > 0; M/V without one fold fully) and
    ``faces_vertices``. With ``edge_length=None`` the faces are the mesh (polygons
    triangulated by ear clipping: the exact inverse of :func:`to_fold`); with an
    ``edge_length`` the outline and the M, V, U, C lines are meshed anew by
    :func:`shelljax.outline.mesh_outline` (faces optional then). M/V edges become
    creases with ``rest_angle = -radians(foldAngle)`` (the hinge's sign, see
    :func:`edge_fold_angles`), U edges free hinges (rest 0, ``free_stiffness``), C
    edges are cut, B/F/J edges are none of these. ``shelljax:pins`` and
    ``shelljax:edges_stiffness`` (written by :func:`to_fold`) are read back. A
    ``foldedForm`` frame in ``file_frames`` with 3D coordinates becomes ``x0``
    (interpolated linearly over the faces onto a new mesh).

    Raises:
        FoldError: missing or inconsistent fields (named in the message).
    """
    from . import pins as _pins
    from .mesh import MeshError, Sheet
    from .scene import Crease, Scene

    data = _load_json(source)
    if "foldedForm" in data.get("frame_classes", []):
        raise FoldError("frame 0 is a folded form; shelljax reads crease patterns (flat)")
    if "vertices_coords" not in data:
        raise FoldError("vertices_coords: missing")
    V = np.array(data["vertices_coords"], dtype=float)
    if V.ndim != 2 or V.shape[1] not in (2, 3) or not np.all(np.isfinite(V)):
        raise FoldError(f"vertices_coords: expected finite (n, 2) coordinates, got {V.shape}")
    size = float(np.ptp(V[:, :2], axis=0).max())
    if V.shape[1] == 3:
        if np.any(np.abs(V[:, 2]) > 1e-9 * size):
            raise FoldError("vertices_coords: the crease pattern must be flat (z = 0)")
        V = V[:, :2]
    n = len(V)
    Ev = np.array(data.get("edges_vertices", []), dtype=np.int64).reshape(-1, 2)
    if np.any((Ev < 0) | (Ev >= n)):
        raise FoldError("edges_vertices: unknown vertex ids")
    kinds = [str(a).upper() for a in data.get("edges_assignment", ["U"] * len(Ev))]
    if len(kinds) != len(Ev):
        raise FoldError(f"edges_assignment has {len(kinds)} entries for {len(Ev)} edges")
    unknown = sorted(set(kinds) - set(ASSIGNMENTS))
    if unknown:
        raise FoldError(f"edges_assignment: unknown assignments {unknown}")
    ang = _fold_angles(data, kinds)
    faces = data.get("faces_vertices")
    tris = None
    if faces:
        try:
            tris = np.array(
                [t for f in faces for t in _triangulate_face([int(v) for v in f], V)], np.int64
            )
        except (IndexError, ValueError) as e:
            raise FoldError(f"faces_vertices: {e}") from None
    stiff_raw = data.get("shelljax:edges_stiffness")
    if stiff_raw is not None and len(stiff_raw) != len(Ev):
        raise FoldError(
            f"shelljax:edges_stiffness has {len(stiff_raw)} entries for {len(Ev)} edges"
        )
    try:
        if edge_length is None:
            if tris is None:
                raise FoldError("faces_vertices: missing (give an edge_length to mesh the pattern)")
            used = np.unique(tris)
            new = -np.ones(n, dtype=np.int64)
            new[used] = np.arange(len(used))
            sheet = Sheet(V[used], new[tris])
            ekey = sheet.edges[:, 0] * len(used) + sheet.edges[:, 1]
            interior = sheet.edge_triangles[:, 1] >= 0
            creases, cuts = [], []
            for k, (a, b) in enumerate(Ev.tolist()):
                a, b = sorted((int(new[a]), int(new[b])))
                j = int(np.searchsorted(ekey, a * len(used) + b)) if a >= 0 else len(ekey)
                if j >= len(ekey) or ekey[j] != a * len(used) + b:
                    if kinds[k] in CREASE_KINDS + ("C",):
                        raise FoldError(f"edge {k} ({kinds[k]}) is on no face")
                    continue
                if not interior[j] or kinds[k] not in CREASE_KINDS + ("C",):
                    continue
                if kinds[k] == "C":
                    cuts.append((a, b))
                    continue
                st = crease_stiffness if kinds[k] != "U" else free_stiffness
                if stiff_raw is not None:
                    st = float(stiff_raw[k])
                rest = -float(ang[k]) * float(fold_fraction) if kinds[k] != "U" else 0.0
                creases.append(Crease((a, b), rest, float(st)))
            scene = apply_cut_edges(
                Scene(sheet, creases=tuple(creases)), np.array(cuts, np.int64).reshape(-1, 2)
            )
            coarse = sheet
        else:
            if tris is not None:
                coarse = Sheet(*_compact(V, tris))
                loops = [coarse.vertices[lp] for lp in coarse.boundary_loops]
            else:
                coarse = None
                loops = [V[lp] for lp in _loops_of(Ev[np.array(kinds) == "B"])]
            lines = [V[e] for e in Ev]
            scene = scene_from_pattern(
                loops,
                lines,
                kinds,
                ang,
                edge_length,
                min_angle,
                crease_stiffness,
                free_stiffness,
                fold_fraction,
            )
    except MeshError as e:
        raise FoldError(f"the crease pattern cannot be meshed: {e}") from None
    pins = []
    for i, p in enumerate(data.get("shelljax:pins", [])):
        try:
            a, b = (
                _pins.Handle(tuple(p[s]["center"]), p[s]["angle"], p[s]["size"], p[s]["flip"])
                for s in ("a", "b")
            )
        except (KeyError, TypeError, MeshError) as e:
            raise FoldError(f"shelljax:pins[{i}]: {e}") from None
        pins.append((a, b))
    for a, b in pins:
        scene = scene.add_pin(a, b)
    x0 = None
    X = _folded_frame(data, n)
    if X is not None and tris is not None:
        X = X[np.unique(tris)]
        if edge_length is None:
            from .cut import transfer_state

            x0 = transfer_state(coarse, scene.sheet, X)
        else:
            x0 = _interpolate(coarse, X, scene.sheet)
    return FoldImport(scene, x0)


def _compact(V: np.ndarray, tris: np.ndarray):
    used = np.unique(tris)
    new = -np.ones(len(V), dtype=np.int64)
    new[used] = np.arange(len(used))
    return V[used], new[tris]


def _folded_frame(data: dict, n: int) -> np.ndarray | None:
    """(n, 3) coordinates of the first ``foldedForm`` frame with 3D coordinates, or None."""
    for fr in data.get("file_frames", []):
        if "foldedForm" not in fr.get("frame_classes", []) or "vertices_coords" not in fr:
            continue
        X = np.array(fr["vertices_coords"], dtype=float)
        if X.shape != (n, 3) or not np.all(np.isfinite(X)):
            raise FoldError(
                f"folded frame: expected finite ({n}, 3) vertices_coords, got {X.shape}"
            )
        return X
    return None


def _interpolate(coarse, X: np.ndarray, sheet) -> np.ndarray:
    """(n, 3) a state X on ``coarse`` carried to the nodes of ``sheet``, linear per face.

    Each triangle of ``sheet`` is located by its centroid, so nodes on a cut take the
    position of their own side.
    """
    cent = sheet.vertices[sheet.triangles].mean(1)
    x = np.zeros((sheet.n_nodes, 3))
    for t, sp in enumerate(coarse.locate(cent)):
        corners = coarse.triangles[sp.triangle]
        for v in sheet.triangles[t]:
            w = coarse._barycentric(sp.triangle, sheet.vertices[v])
            x[v] = w @ X[corners]
    return x
