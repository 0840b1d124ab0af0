"""FOLD export: the origami community's JSON format (FOLD spec 1.1).

The crease pattern is the template (frame 0, 2D); with a state ``x`` a second frame
in ``file_frames`` holds the folded form (3D coordinates, same topology). Edge
assignments: ``"B"`` boundary (outline and cuts), ``"M"`` / ``"V"`` mountain / valley
where the edge bends by more than ``threshold`` (or, without ``x``, where a crease
has a rest angle), ``"U"`` declared creases with no direction, ``"F"`` otherwise.
Directions are seen from the printed side (+z of the template, where the
counter-clockwise faces' normals point); FOLD's sign: ``edges_foldAngle`` > 0 is a
valley. Pins are kept as the custom property ``"shelljax:pins"``.

Spec: https://github.com/edemaine/fold/blob/main/doc/spec.md
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .fileio import atomic_write

__all__ = ["FOLD_THRESHOLD", "edge_fold_angles", "edge_assignments", "to_fold", "write_fold"]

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
    ``edges_foldAngle`` (E,, degrees), ``shelljax:pins``, and with x ``file_frames``:
    one ``foldedForm`` frame inheriting the topology with 3D ``vertices_coords``.
    """
    from . import __version__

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
