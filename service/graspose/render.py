"""Pictures of a grasp: the hand's bodies, candidate object poses and the true pose.

The pictures follow the style of the figures in Siegel (1991): the palm and every
finger link are drawn as filled rectangles (palm darker, links lighter, joints as
small circles), candidate object poses as outlined polygons (candidate 0 solid and
strong, the others dashed and lighter, each labelled with its index and score), the
true pose (when known) in a distinct colour, an arrow pair for the palm frame (x to
the right, y out of the palm toward the fingers) and a scale bar in millimetres.

Everything is drawn in the palm frame.  :func:`render_svg` builds the SVG text
directly (no dependencies); :func:`render_png` and :func:`render_grid_png` draw the
same picture with matplotlib's Agg backend (imported lazily, no pyplot state).

A 3-D part's candidate is drawn on its own stable face's slice (the planar part it was
solved on, :func:`~graspose.core.solver.faces.planar_part_of`) and labelled with the face;
:func:`render_part_png` draws the whole part in a candidate's pose, in 3-D, against the
hand's plane and the table.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any
from xml.sax.saxutils import escape, quoteattr

import numpy as np
from numpy.typing import NDArray

from graspose.core.geometry.kinematics import hand_geometry
from graspose.core.geometry.planar import world_from_object
from graspose.core.model import Candidate, Contact, Hand, ObjectModel, Pose
from graspose.core.solver.faces import planar_part_of

if TYPE_CHECKING:
    from graspose.core.solid.mesh import MeshPart

FloatArray = NDArray[np.float64]

#: Points in the palm frame (m): a sequence of ``(x, y)`` pairs or an array (K, 2).
PointsLike = Sequence[tuple[float, float]] | Sequence[Sequence[float]] | FloatArray

__all__ = [
    "RenderPanel",
    "answer_candidates",
    "contact_points",
    "render_answer_png",
    "render_grid_png",
    "render_part_png",
    "render_png",
    "render_svg",
]

# --------------------------------------------------------------------------- style

PALM_FILL = "#4b515c"
LINK_FILL = "#b9c2cf"
BODY_STROKE = "#22262c"
JOINT_FILL = "#ffffff"
CAND0_COLOUR = "#1550b8"
CAND_COLOUR = "#6d93d3"
TRUTH_COLOUR = "#e07000"
CONTACT_COLOUR = "#c0143c"
AXIS_COLOUR = "#111111"
TEXT_COLOUR = "#111111"
TABLE_COLOUR = "#b8ab93"
FONT_FAMILY = "DejaVu Sans, Helvetica, Arial, sans-serif"


@dataclass(frozen=True)
class RenderPanel:
    """One picture of a grasp, for :func:`render_grid_png`.

    Attributes
    ----------
    hand : Hand
        The hand model.
    joint_angles : sequence of sequence of float
        ``joint_angles[f][j]`` (rad).
    candidates : sequence of (ObjectModel, Pose)
        Candidate object poses, best first.
    true_pose : (ObjectModel, Pose) or None
        The true pose, drawn in a distinct colour.
    contacts_points : array-like (K, 2) or None
        Contact points in the palm frame (m), drawn as dots.
    scores : sequence of float or None
        One score per candidate, shown in its label.
    title : str or None
        Caption above the picture.
    faces : sequence of (int or None) or None
        One per candidate: the stable face of a 3-D part's candidate (None for a planar
        part's), shown in its label.
    true_face : int or None
        The true pose's stable face, for a 3-D part.
    ranks : sequence of int or None
        One per candidate: the rank its label shows (default its place in ``candidates``).
    contact_kinds : sequence of str or None
        One per contact point, as for :func:`render_svg`.
    """

    hand: Hand
    joint_angles: Sequence[Sequence[float]]
    candidates: Sequence[tuple[ObjectModel, Pose]] = ()
    true_pose: tuple[ObjectModel, Pose] | None = None
    contacts_points: PointsLike | None = None
    scores: Sequence[float] | None = None
    title: str | None = None
    faces: Sequence[int | None] | None = None
    true_face: int | None = None
    ranks: Sequence[int] | None = None
    contact_kinds: Sequence[str] | None = None


# --------------------------------------------------------------------------- scene


@dataclass
class _Scene:
    """Everything to draw, in millimetres of the palm frame (y up)."""

    bodies: list[FloatArray]
    joints: FloatArray
    candidates: list[FloatArray]
    labels: list[str]
    truth: FloatArray | None
    contacts: FloatArray
    title: str | None
    #: one kind per contact point ("vertex" or "edge"), or empty: all drawn alike
    contact_kinds: list[str] = field(default_factory=list)
    #: where each candidate's rank label sits (mm), placed so that no two collide
    label_pos: list[tuple[float, float]] = field(default_factory=list)
    #: the legend's rows: (swatch style, colour, text); top-left corner of the legend (mm)
    legend: list[tuple[str, str, str]] = field(default_factory=list)
    legend_pos: tuple[float, float] = (0.0, 0.0)
    # view box in palm-frame mm: x0, x1, y0, y1
    view: tuple[float, float, float, float] = (0.0, 1.0, 0.0, 1.0)
    unit: float = 1.0
    axis_len: float = 10.0
    bar_len: float = 10.0
    bar_origin: tuple[float, float] = (0.0, 0.0)
    title_pos: tuple[float, float] = (0.0, 0.0)

    @property
    def width(self) -> float:
        return self.view[1] - self.view[0]

    @property
    def height(self) -> float:
        return self.view[3] - self.view[2]


def _nice_length(target: float) -> float:
    """The largest of 1, 2, 5 x 10^k not above ``target`` (``target`` > 0)."""
    exp = math.floor(math.log10(target))
    base = 10.0**exp
    for m in (5.0, 2.0, 1.0):
        if m * base <= target:
            return m * base
    return base


def _polygon_centroid(p: FloatArray) -> tuple[float, float]:
    """Area centroid of a polygon (V, 2); the vertex mean when the area vanishes."""
    q = np.roll(p, -1, axis=0)
    cross = p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]
    area = 0.5 * float(np.sum(cross))
    if abs(area) < 1e-12:
        m = p.mean(axis=0)
        return float(m[0]), float(m[1])
    cx = float(np.sum((p[:, 0] + q[:, 0]) * cross)) / (6.0 * area)
    cy = float(np.sum((p[:, 1] + q[:, 1]) * cross)) / (6.0 * area)
    return cx, cy


def _as_points(points: PointsLike | None) -> FloatArray:
    if points is None:
        return np.zeros((0, 2))
    arr = np.asarray(points, dtype=float)
    if arr.size == 0:
        return np.zeros((0, 2))
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"contacts_points must have shape (K, 2), got {list(arr.shape)}")
    return arr


def _build_scene(
    hand: Hand,
    joint_angles: Sequence[Sequence[float]],
    candidates: Sequence[tuple[ObjectModel, Pose]],
    true_pose: tuple[ObjectModel, Pose] | None,
    contacts_points: PointsLike | None,
    scores: Sequence[float] | None,
    title: str | None,
    contact_kinds: Sequence[str] | None = None,
    faces: Sequence[int | None] | None = None,
    true_face: int | None = None,
    ranks: Sequence[int] | None = None,
) -> _Scene:
    if scores is not None and len(scores) != len(candidates):
        raise ValueError(f"scores needs one entry per candidate ({len(candidates)})")
    if faces is not None and len(faces) != len(candidates):
        raise ValueError(f"faces needs one entry per candidate ({len(candidates)})")
    if ranks is not None and len(ranks) != len(candidates):
        raise ValueError(f"ranks needs one entry per candidate ({len(candidates)})")
    face_of = list(faces) if faces is not None else [None] * len(candidates)
    rank_of = list(ranks) if ranks is not None else list(range(len(candidates)))
    geo = hand_geometry(hand, [list(map(float, row)) for row in joint_angles])
    mm = 1000.0
    bodies = [np.asarray(c * mm, dtype=float) for c in geo.corners]
    joint_rows = [j[:-1] for j in geo.joints]  # the fingertip is not a joint
    joints = np.concatenate(joint_rows, axis=0) * mm if joint_rows else np.zeros((0, 2))
    polys: list[FloatArray] = []
    labels: list[str] = []
    for i, (obj, pose) in enumerate(candidates):
        polys.append(np.asarray(world_from_object(obj.vertex_array, pose.as_array()) * mm))
        rank = rank_of[i]
        labels.append(f"#{rank}" if face_of[i] is None else f"#{rank} f{face_of[i]}")
    truth = None
    if true_pose is not None:
        obj, pose = true_pose
        truth = np.asarray(world_from_object(obj.vertex_array, pose.as_array()) * mm)
    contacts = _as_points(contacts_points) * mm
    kinds = list(contact_kinds or [])
    if kinds and len(kinds) != contacts.shape[0]:
        raise ValueError(f"contact_kinds needs one entry per contact point ({contacts.shape[0]})")

    everything = [*bodies, *polys, np.zeros((1, 2)), joints, contacts]
    if truth is not None:
        everything.append(truth)
    allp = np.concatenate([p.reshape(-1, 2) for p in everything], axis=0)
    if not np.all(np.isfinite(allp)):
        raise ValueError("geometry to render is not finite")
    x0, y0 = (float(v) for v in allp.min(axis=0))
    x1, y1 = (float(v) for v in allp.max(axis=0))
    span = max(x1 - x0, y1 - y0, 1e-6)
    axis_len = 0.12 * span
    # the axis arrows start at the palm-frame origin
    x1 = max(x1, axis_len * 1.25)
    y1 = max(y1, axis_len * 1.25)
    span = max(x1 - x0, y1 - y0)
    unit = span / 100.0
    pad = 6.0 * unit
    bar_space = 8.0 * unit
    title_space = 8.0 * unit if title else 0.0
    legend = _legend_rows(rank_of, scores, truth is not None, kinds, face_of, true_face)
    legend_width = LEGEND_WIDTH
    if any(f is not None for f in face_of):  # rows name faces: as wide as the longest
        legend_width = max(LEGEND_WIDTH, 7.0 + 1.6 * max(len(text) for _, _, text in legend))
    legend_space = (legend_width + 2.0) * unit if legend else 0.0
    legend_rows_height = (len(legend) + 0.5) * LEGEND_ROW * unit
    y0 = min(y0, y1 - legend_rows_height)  # room for every row beside the picture
    view = (x0 - pad, x1 + pad + legend_space, y0 - pad - bar_space, y1 + pad + title_space)
    bar_len = _nice_length(0.25 * (x1 - x0 + 2 * pad))
    scene = _Scene(
        bodies=bodies,
        joints=joints,
        candidates=polys,
        labels=labels,
        truth=truth,
        contacts=contacts,
        title=title,
        view=view,
        unit=unit,
        axis_len=axis_len,
        bar_len=bar_len,
        bar_origin=(view[0] + pad, view[2] + 0.5 * pad + 0.5 * bar_space),
        title_pos=(0.5 * (view[0] + view[1]), view[3] - 0.5 * pad - 0.3 * title_space),
        contact_kinds=kinds,
        label_pos=_place_labels(polys, _label_gap(labels, face_of) * unit),
        legend=legend,
        legend_pos=(x1 + pad + 1.0 * unit, y1),
    )
    return scene


#: The legend's width and row height, in scene units (1/100 of the picture's span).
LEGEND_WIDTH = 36.0
LEGEND_ROW = 4.2
#: The contact kinds as the legend names them.
CONTACT_KIND_NAMES = {"vertex": "contact, part vertex", "edge": "contact, part edge"}


def _label_gap(labels: Sequence[str], faces: Sequence[int | None]) -> float:
    """How far apart (scene units) the rank labels' centres must be: 3.6, or about the
    longest label's width when some name a stable face (``#0 f2``)."""
    if all(f is None for f in faces):
        return 3.6
    return max(3.6, 1.7 * max(len(t) for t in labels))


def _legend_rows(
    ranks: Sequence[int],
    scores: Sequence[float] | None,
    truth: bool,
    kinds: Sequence[str],
    faces: Sequence[int | None] = (),
    true_face: int | None = None,
) -> list[tuple[str, str, str]]:
    """(style, colour, text) per legend row: each candidate by rank with its stable face
    (a 3-D part's) and probability, the true pose, each contact kind drawn."""
    rows: list[tuple[str, str, str]] = []
    for i, rank in enumerate(ranks):
        text = f"#{rank}"
        if i < len(faces) and faces[i] is not None:
            text += f"  face {faces[i]}"
        if scores is not None:
            text += f"  p = {float(scores[i]):.2f}"
        rows.append(("best" if i == 0 else "other", CAND0_COLOUR if i == 0 else CAND_COLOUR, text))
    if truth:
        text = "true pose" if true_face is None else f"true pose, face {true_face}"
        rows.append(("truth", TRUTH_COLOUR, text))
    for kind in dict.fromkeys(kinds):
        rows.append((f"contact-{kind}", CONTACT_COLOUR, CONTACT_KIND_NAMES.get(kind, kind)))
    return rows


def _place_labels(polys: list[FloatArray], gap: float) -> list[tuple[float, float]]:
    """A position per polygon's rank label, best first: its centroid, or the first point
    between the centroid and one of its vertices that is ``gap`` from every label placed."""
    placed: list[tuple[float, float]] = []
    for poly in polys:
        cx, cy = _polygon_centroid(poly)
        options = [(cx, cy)]
        for frac in (0.45, 0.7, 0.9):
            options += [(cx + frac * (vx - cx), cy + frac * (vy - cy)) for vx, vy in poly]

        def clearance(p: tuple[float, float]) -> float:
            return min((math.dist(p, q) for q in placed), default=math.inf)

        # the first option far enough, in order; when none is, the one farthest from the rest
        best = next((p for p in options if clearance(p) >= gap), None)
        if best is None:
            best = max(options, key=clearance)
        placed.append((float(best[0]), float(best[1])))
    return placed


def _title_size(scene: _Scene) -> float:
    """Font size (mm) of the title: 3.6 units, smaller when a long title would not fit."""
    n = max(len(scene.title or ""), 1)
    return min(3.6 * scene.unit, 0.92 * scene.width / (0.6 * n))


def contact_points(
    hand: Hand,
    joint_angles: Sequence[Sequence[float]],
    obj: ObjectModel,
    pose: Pose,
    contacts: Sequence[Contact],
) -> FloatArray:
    """Palm-frame positions (K, 2) of contacts given in the wire's vocabulary.

    A vertex contact (``vertex_on_link``, ``vertex_on_palm``) sits at the object
    vertex; a point contact (``link_point_on_edge``, ``palm_point_on_edge``) at the
    named corner of the hand body.

    Parameters
    ----------
    hand : Hand
        The hand model.
    joint_angles : sequence of sequence of float
        ``joint_angles[f][j]`` (rad).
    obj : ObjectModel
        The grasped object.
    pose : Pose
        Its pose in the palm frame.
    contacts : sequence of Contact
        The contacts, e.g. ``simulate_grasp(...).contacts`` or a candidate's.

    Returns
    -------
    ndarray, shape (K, 2)
        One point per contact, metres; contacts it cannot place are skipped.
    """
    points, _kinds = contact_marks(hand, joint_angles, obj, pose, contacts)
    return points


def contact_marks(
    hand: Hand,
    joint_angles: Sequence[Sequence[float]],
    obj: ObjectModel,
    pose: Pose,
    contacts: Sequence[Contact],
) -> tuple[FloatArray, list[str]]:
    """:func:`contact_points` with each point's kind for the picture, aligned.

    Returns
    -------
    points : ndarray, shape (K, 2)
        Metres, palm frame; contacts that cannot be placed are skipped.
    kinds : list of str
        ``"vertex"`` for a part vertex on the hand, ``"edge"`` for a hand corner on an edge.
    """
    from graspose.core.geometry.kinematics import CORNER_NAMES, PALM_CORNER_NAMES

    geo = hand_geometry(hand, [list(map(float, row)) for row in joint_angles])
    polygon = world_from_object(obj.vertex_array, pose.as_array())
    points: list[FloatArray] = []
    kinds: list[str] = []
    for c in contacts:
        if c.vertex is not None and 0 <= c.vertex < polygon.shape[0]:
            points.append(polygon[c.vertex])
            kinds.append("vertex")
            continue
        if c.end is None:
            continue
        if c.finger is None:
            if c.end in PALM_CORNER_NAMES:
                points.append(geo.corners[0, PALM_CORNER_NAMES.index(c.end)])
                kinds.append("edge")
            continue
        if c.link is None or not 0 <= c.finger < len(geo.finger_bodies):
            continue
        bodies = geo.finger_bodies[c.finger]
        if not 0 <= c.link < len(bodies) or c.end not in CORNER_NAMES:
            continue
        points.append(geo.corners[int(bodies[c.link]), CORNER_NAMES.index(c.end)])
        kinds.append("edge")
    if not points:
        return np.zeros((0, 2)), []
    return np.asarray(np.stack(points), dtype=float), kinds


def describe_answer(
    object_ids: Sequence[str], determinate: bool, faces: Sequence[int | None] | None = None
) -> str:
    """A picture's title for an answer whose candidates are of ``object_ids`` (best first):
    the parts, how many candidates (and on how many stable faces, with ``faces``, one per
    candidate: a 3-D part's face or None), and whether the grasp fixes the pose."""
    if not object_ids:
        return "no pose explains this grasp"
    title = f"{', '.join(dict.fromkeys(object_ids))}: {len(object_ids)} candidate(s)"
    on_faces = {(o, f) for o, f in zip(object_ids, faces or (), strict=False) if f is not None}
    if on_faces:
        title += f" on {len(on_faces)} stable face(s)"
    if not determinate:
        title += ", the grasp does not fix the pose"
    elif len(object_ids) > 1:
        title += ", ambiguous"
    return title


def answer_candidates(
    answer: Mapping[str, Any], objects: Sequence[ObjectModel], limit: int | None = None
) -> list[tuple[ObjectModel, Candidate]]:
    """An answer's candidates (the wire form, best first; at most ``limit``), each with the
    planar part it was solved on: its object, or a 3-D part's candidate's stable-face slice.

    Raises
    ------
    ValueError
        When a candidate names no planar part of ``objects`` (the answer is not to this
        request).
    """
    from graspose.wire_json import contact_from_dict

    out: list[tuple[ObjectModel, Candidate]] = []
    for i, c in enumerate(list(answer.get("candidates", []))[:limit]):
        p = c["pose"]
        face = c.get("face")
        candidate = Candidate(
            object_id=str(c["object_id"]),
            pose=Pose(float(p["x"]), float(p["y"]), float(p["theta"])),
            score=float(c.get("score", 0.0)),
            contacts=tuple(contact_from_dict(x) for x in c.get("contacts", [])),
            face=None if face is None else int(face),
            face_probability=c.get("face_probability"),
        )
        obj = planar_part_of(candidate, objects)
        if obj is None:
            where = "" if face is None else f" face {face}"
            raise ValueError(
                f"candidate {i} is of {candidate.object_id!r}{where}, not a part of the request"
            )
        out.append((obj, candidate))
    return out


def face_label(index: int, candidate: Candidate) -> str:
    """A candidate's caption: ``#0 face 2 p=0.31`` (a planar part's without the face)."""
    face = "" if candidate.face is None else f" face {candidate.face}"
    return f"#{index}{face} p={candidate.score:.2f}"


def best_contacts(
    hand: Hand,
    joint_angles: Sequence[Sequence[float]],
    candidates: Sequence[tuple[ObjectModel, Pose]],
    answer: Mapping[str, Any],
) -> tuple[FloatArray, list[str]]:
    """The first candidate's contacts (the answer's wire contacts) as points and kinds."""
    listed = answer.get("candidates", [])
    if not candidates or not listed:
        return np.zeros((0, 2)), []
    from graspose.wire_json import contact_from_dict

    contacts = [contact_from_dict(c) for c in listed[0].get("contacts", [])]
    obj, pose = candidates[0]
    return contact_marks(hand, joint_angles, obj, pose, contacts)


# --------------------------------------------------------------------------- SVG


def _f(v: float) -> str:
    """A compact SVG number."""
    s = f"{v:.4f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def _svg_points(p: FloatArray) -> str:
    """``points`` attribute of a polygon; SVG y runs down, so y is negated."""
    return " ".join(f"{_f(float(x))},{_f(-float(y))}" for x, y in p)


def _svg_text(
    x: float, y: float, text: str, size: float, fill: str = TEXT_COLOUR, **attrs: str
) -> str:
    """A ``<text>`` element at palm-frame mm ``(x, y)``; ``attrs`` names use ``_`` for ``-``."""
    extra = "".join(f" {k.replace('_', '-')}={quoteattr(v)}" for k, v in attrs.items())
    return (
        f'<text x="{_f(x)}" y="{_f(-y)}" font-size="{_f(size)}" '
        f"font-family={quoteattr(FONT_FAMILY)} fill={quoteattr(fill)}{extra}>"
        f"{escape(text)}</text>"
    )


def _svg_arrow(x0: float, y0: float, dx: float, dy: float, u: float, cls: str) -> list[str]:
    """A line with a triangular head (as a path, so polygons stay bodies and objects)."""
    n = math.hypot(dx, dy)
    ux, uy = dx / n, dy / n
    hx, hy = x0 + dx, y0 + dy
    head = 2.4 * u
    bx, by = hx - head * ux, hy - head * uy
    px, py = -uy * head * 0.45, ux * head * 0.45
    return [
        f'<line class="{cls}" x1="{_f(x0)}" y1="{_f(-y0)}" x2="{_f(bx)}" y2="{_f(-by)}" '
        f'stroke="{AXIS_COLOUR}" stroke-width="{_f(0.45 * u)}"/>',
        f'<path class="{cls}" d="M {_f(hx)} {_f(-hy)} L {_f(bx + px)} {_f(-(by + py))} '
        f'L {_f(bx - px)} {_f(-(by - py))} Z" fill="{AXIS_COLOUR}"/>',
    ]


def _svg_contact(x: float, y: float, kind: str, u: float) -> str:
    """A contact dot: filled for a part vertex on the hand, a ring for a hand corner on an edge."""
    if kind == "edge":
        return (
            f'<circle class="contact contact-edge" cx="{_f(x)}" cy="{_f(-y)}" r="{_f(0.9 * u)}" '
            f'fill="#ffffff" stroke="{CONTACT_COLOUR}" stroke-width="{_f(0.45 * u)}"/>'
        )
    return (
        f'<circle class="contact contact-vertex" cx="{_f(x)}" cy="{_f(-y)}" r="{_f(0.9 * u)}" '
        f'fill="{CONTACT_COLOUR}"/>'
    )


def _svg_legend(scene: _Scene) -> list[str]:
    """The legend: a swatch and a line of text per row, beside the picture."""
    if not scene.legend:
        return []
    u = scene.unit
    lx, ly = scene.legend_pos
    out = ['<g class="legend">']
    for r, (style, colour, text) in enumerate(scene.legend):
        y = ly - (r + 0.5) * LEGEND_ROW * u
        sx0, sx1 = lx, lx + 5.0 * u
        if style.startswith("contact-"):
            out.append(_svg_contact(lx + 2.5 * u, y, style.removeprefix("contact-"), u))
        else:
            dash = f' stroke-dasharray="{_f(1.6 * u)},{_f(1.0 * u)}"' if style == "other" else ""
            width = {"best": 0.6, "truth": 1.1}.get(style, 0.35) * u
            out.append(
                f'<line class="legend-swatch" x1="{_f(sx0)}" y1="{_f(-y)}" x2="{_f(sx1)}" '
                f'y2="{_f(-y)}" stroke="{colour}" stroke-width="{_f(width)}"{dash}/>'
            )
        out.append(
            _svg_text(
                sx1 + 1.5 * u, y, text, 2.6 * u, dominant_baseline="middle", **{"class": "legend"}
            )
        )
    out.append("</g>")
    return out


def _svg_from_scene(scene: _Scene, size_px: int) -> str:
    u = scene.unit
    x0, _, _, y1 = scene.view
    w, h = scene.width, scene.height
    scale = size_px / max(w, h)
    out: list[str] = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{round(w * scale)}" '
        f'height="{round(h * scale)}" viewBox="{_f(x0)} {_f(-y1)} {_f(w)} {_f(h)}">',
        "<!-- graspose: palm frame in mm; SVG y = -palm y -->",
        f'<rect class="background" x="{_f(x0)}" y="{_f(-y1)}" width="{_f(w)}" '
        f'height="{_f(h)}" fill="#ffffff"/>',
    ]
    if scene.title:
        tx, ty = scene.title_pos
        out.append(
            _svg_text(
                tx, ty, scene.title, _title_size(scene), text_anchor="middle", **{"class": "title"}
            )
        )
    out.append('<g class="hand">')
    for b, poly in enumerate(scene.bodies):
        kind = "palm" if b == 0 else "link"
        fill = PALM_FILL if b == 0 else LINK_FILL
        out.append(
            f'<polygon class="body {kind}" data-body="{b}" points="{_svg_points(poly)}" '
            f'fill="{fill}" stroke="{BODY_STROKE}" stroke-width="{_f(0.3 * u)}" '
            f'stroke-linejoin="round"/>'
        )
    for x, y in scene.joints:
        out.append(
            f'<circle class="joint" cx="{_f(float(x))}" cy="{_f(-float(y))}" r="{_f(1.0 * u)}" '
            f'fill="{JOINT_FILL}" stroke="{BODY_STROKE}" stroke-width="{_f(0.3 * u)}"/>'
        )
    out.append("</g>")
    if scene.truth is not None:
        out.append(
            f'<polygon class="truth" points="{_svg_points(scene.truth)}" fill="{TRUTH_COLOUR}" '
            f'fill-opacity="0.15" stroke="{TRUTH_COLOUR}" stroke-width="{_f(1.1 * u)}" '
            f'stroke-linejoin="round"/>'
        )
    out.append('<g class="candidates">')
    for i in reversed(range(len(scene.candidates))):  # candidate 0 on top
        poly = scene.candidates[i]
        if i == 0:
            style = (
                f'fill="{CAND0_COLOUR}" fill-opacity="0.12" stroke="{CAND0_COLOUR}" '
                f'stroke-width="{_f(0.6 * u)}"'
            )
        else:
            style = (
                f'fill="none" stroke="{CAND_COLOUR}" stroke-opacity="0.8" '
                f'stroke-width="{_f(0.35 * u)}" stroke-dasharray="{_f(1.6 * u)},{_f(1.0 * u)}"'
            )
        out.append(
            f'<polygon class="candidate" data-index="{i}" points="{_svg_points(poly)}" '
            f'{style} stroke-linejoin="round"/>'
        )
    for i, ((cx, cy), label) in enumerate(zip(scene.label_pos, scene.labels, strict=True)):
        colour = CAND0_COLOUR if i == 0 else CAND_COLOUR
        out.append(
            _svg_text(
                cx,
                cy,
                label,
                2.8 * u,
                text_anchor="middle",
                dominant_baseline="middle",
                fill=colour,
                **{"class": "label"},
            )
        )
    out.append("</g>")
    for k, (x, y) in enumerate(scene.contacts):
        kind = scene.contact_kinds[k] if scene.contact_kinds else "vertex"
        out.append(_svg_contact(float(x), float(y), kind, u))
    out.extend(_svg_legend(scene))
    # palm-frame axes at the origin
    L = scene.axis_len
    out.extend(_svg_arrow(0.0, 0.0, L, 0.0, u, "axis axis-x"))
    out.extend(_svg_arrow(0.0, 0.0, 0.0, L, u, "axis axis-y"))
    out.append(_svg_text(L + 1.0 * u, -1.0 * u, "x", 3.0 * u, **{"class": "axis-label"}))
    out.append(_svg_text(1.0 * u, L + 0.5 * u, "y", 3.0 * u, **{"class": "axis-label"}))
    # scale bar
    bx, by = scene.bar_origin
    bl = scene.bar_len
    tick = 1.2 * u
    out.append(
        f'<path class="scale-bar" d="M {_f(bx)} {_f(-(by + tick))} L {_f(bx)} {_f(-by)} '
        f'L {_f(bx + bl)} {_f(-by)} L {_f(bx + bl)} {_f(-(by + tick))}" fill="none" '
        f'stroke="{AXIS_COLOUR}" stroke-width="{_f(0.45 * u)}"/>'
    )
    out.append(
        _svg_text(
            bx + bl + 1.5 * u,
            by,
            f"{_f(bl)} mm",
            2.8 * u,
            dominant_baseline="middle",
            **{"class": "scale-label"},
        )
    )
    out.append("</svg>")
    return "\n".join(out) + "\n"


def render_svg(
    hand: Hand,
    joint_angles: Sequence[Sequence[float]],
    candidates: Sequence[tuple[ObjectModel, Pose]],
    *,
    true_pose: tuple[ObjectModel, Pose] | None = None,
    contacts_points: PointsLike | None = None,
    contact_kinds: Sequence[str] | None = None,
    scores: Sequence[float] | None = None,
    title: str | None = None,
    size_px: int = 480,
    faces: Sequence[int | None] | None = None,
    true_face: int | None = None,
) -> str:
    """Draw a grasp as an SVG document.

    Parameters
    ----------
    hand : Hand
        The hand model.
    joint_angles : sequence of sequence of float
        ``joint_angles[f][j]`` (rad).
    candidates : sequence of (ObjectModel, Pose)
        Candidate object poses, best first; candidate 0 is drawn solid and strong,
        the others dashed and lighter.
    true_pose : (ObjectModel, Pose), optional
        The true pose, drawn in a distinct colour (orange) under the candidates.
    contacts_points : array-like (K, 2), optional
        Contact points in the palm frame (m), drawn as dots
        (see :func:`contact_marks`).
    contact_kinds : sequence of str, optional
        One per contact point: ``"vertex"`` (a part vertex on the hand: a filled dot) or
        ``"edge"`` (a hand corner on a part edge: a ring); named in the legend.
    scores : sequence of float, optional
        One probability per candidate, shown in the legend with its rank and colour.
    title : str, optional
        Caption above the picture (escaped).
    size_px : int
        Size in pixels of the picture's longer side.
    faces : sequence of (int or None), optional
        One per candidate: a 3-D part's candidate's stable face (its polygon is then that
        face's slice), shown in its label (``#0 f2``) and legend row (``#0  face 2``).
    true_face : int, optional
        The true pose's stable face (a 3-D part's), named in the legend.

    Returns
    -------
    str
        The SVG text.  User units are millimetres of the palm frame with y
        negated (SVG's y runs down); the view box holds every drawn point with a
        margin.  Bodies are ``<polygon class="body palm|link">``, candidates
        ``<polygon class="candidate" data-index="i">``, the true pose
        ``<polygon class="truth">``.

    Raises
    ------
    ValueError
        When ``scores`` does not match ``candidates`` or the geometry is not finite.
    """
    if size_px < 16:
        raise ValueError("size_px must be at least 16")
    scene = _build_scene(
        hand,
        joint_angles,
        candidates,
        true_pose,
        contacts_points,
        scores,
        title,
        contact_kinds,
        faces,
        true_face,
    )
    return _svg_from_scene(scene, size_px)


# --------------------------------------------------------------------------- PNG


def _draw_axes(ax: Any, scene: _Scene, px_per_mm: float, dpi: float) -> None:
    """Draw ``scene`` on a matplotlib Axes (the same picture as the SVG)."""
    from matplotlib.patches import Circle, FancyArrow
    from matplotlib.patches import Polygon as MplPolygon

    u = scene.unit

    def pt(mm_len: float) -> float:
        """A length in scene mm to typographic points."""
        return mm_len * px_per_mm * 72.0 / dpi

    x0, x1, y0, y1 = scene.view
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_axis_off()
    for b, poly in enumerate(scene.bodies):
        ax.add_patch(
            MplPolygon(
                poly,
                closed=True,
                facecolor=PALM_FILL if b == 0 else LINK_FILL,
                edgecolor=BODY_STROKE,
                linewidth=pt(0.3 * u),
                joinstyle="round",
                zorder=1,
            )
        )
    for x, y in scene.joints:
        ax.add_patch(
            Circle(
                (float(x), float(y)),
                1.0 * u,
                facecolor=JOINT_FILL,
                edgecolor=BODY_STROKE,
                linewidth=pt(0.3 * u),
                zorder=2,
            )
        )
    if scene.truth is not None:
        ax.add_patch(
            MplPolygon(
                scene.truth,
                closed=True,
                edgecolor=TRUTH_COLOUR,
                linewidth=pt(1.1 * u),
                fill=False,
                zorder=3,
            )
        )
        ax.add_patch(
            MplPolygon(scene.truth, closed=True, facecolor=TRUTH_COLOUR, alpha=0.15, zorder=3)
        )
    for i in reversed(range(len(scene.candidates))):
        poly = scene.candidates[i]
        if i == 0:
            ax.add_patch(
                MplPolygon(poly, closed=True, facecolor=CAND0_COLOUR, alpha=0.12, zorder=4)
            )
            ax.add_patch(
                MplPolygon(
                    poly,
                    closed=True,
                    fill=False,
                    edgecolor=CAND0_COLOUR,
                    linewidth=pt(0.6 * u),
                    zorder=5,
                )
            )
        else:
            ax.add_patch(
                MplPolygon(
                    poly,
                    closed=True,
                    fill=False,
                    edgecolor=CAND_COLOUR,
                    alpha=0.8,
                    linewidth=pt(0.35 * u),
                    linestyle=(0, (4.5, 2.8)),
                    zorder=4,
                )
            )
    for i, ((cx, cy), label) in enumerate(zip(scene.label_pos, scene.labels, strict=True)):
        ax.text(
            cx,
            cy,
            label,
            ha="center",
            va="center",
            fontsize=pt(2.8 * u),
            color=CAND0_COLOUR if i == 0 else CAND_COLOUR,
            zorder=6,
        )
    for k, (x, y) in enumerate(scene.contacts):
        kind = scene.contact_kinds[k] if scene.contact_kinds else "vertex"
        _mpl_contact(ax, float(x), float(y), kind, u, pt)
    lx, ly = scene.legend_pos
    for r, (style, colour, text) in enumerate(scene.legend):
        y = ly - (r + 0.5) * LEGEND_ROW * u
        if style.startswith("contact-"):
            _mpl_contact(ax, lx + 2.5 * u, y, style.removeprefix("contact-"), u, pt)
        else:
            width = {"best": 0.6, "truth": 1.1}.get(style, 0.35) * u
            ax.plot(
                [lx, lx + 5.0 * u],
                [y, y],
                color=colour,
                linewidth=pt(width),
                linestyle=(0, (4.5, 2.8)) if style == "other" else "-",
                zorder=8,
            )
        ax.text(lx + 6.5 * u, y, text, va="center", fontsize=pt(2.6 * u), zorder=8)
    L = scene.axis_len
    for dx, dy in ((L, 0.0), (0.0, L)):
        ax.add_patch(
            FancyArrow(
                0.0,
                0.0,
                dx,
                dy,
                width=0.45 * u,
                head_width=2.2 * u,
                head_length=2.4 * u,
                length_includes_head=True,
                color=AXIS_COLOUR,
                zorder=8,
            )
        )
    ax.text(L + 1.0 * u, -1.0 * u, "x", fontsize=pt(3.0 * u), va="top", zorder=8)
    ax.text(1.0 * u, L + 0.5 * u, "y", fontsize=pt(3.0 * u), va="baseline", zorder=8)
    bx, by = scene.bar_origin
    bl = scene.bar_len
    tick = 1.2 * u
    ax.plot(
        [bx, bx, bx + bl, bx + bl],
        [by + tick, by, by, by + tick],
        color=AXIS_COLOUR,
        linewidth=pt(0.45 * u),
        solid_capstyle="butt",
        zorder=8,
    )
    ax.text(bx + bl + 1.5 * u, by, f"{_f(bl)} mm", va="center", fontsize=pt(2.8 * u), zorder=8)
    if scene.title:
        tx, ty = scene.title_pos
        ax.text(
            tx,
            ty,
            scene.title,
            ha="center",
            va="baseline",
            fontsize=pt(_title_size(scene)),
            zorder=8,
        )


def _mpl_contact(ax: Any, x: float, y: float, kind: str, u: float, pt: Any) -> None:
    """The PNG's contact dot (as :func:`_svg_contact`)."""
    from matplotlib.patches import Circle

    if kind == "edge":
        ax.add_patch(
            Circle(
                (x, y),
                0.9 * u,
                facecolor="#ffffff",
                edgecolor=CONTACT_COLOUR,
                linewidth=pt(0.45 * u),
                zorder=7,
            )
        )
    else:
        ax.add_patch(Circle((x, y), 0.9 * u, facecolor=CONTACT_COLOUR, zorder=7))


def _save_figure(fig: Any, path: str | Path, dpi: float) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(str(out), dpi=dpi, format="png", facecolor="white")


def render_png(
    hand: Hand,
    joint_angles: Sequence[Sequence[float]],
    candidates: Sequence[tuple[ObjectModel, Pose]],
    path: str | Path,
    *,
    true_pose: tuple[ObjectModel, Pose] | None = None,
    contacts_points: PointsLike | None = None,
    contact_kinds: Sequence[str] | None = None,
    scores: Sequence[float] | None = None,
    title: str | None = None,
    size_px: int = 480,
    faces: Sequence[int | None] | None = None,
    true_face: int | None = None,
) -> Path:
    """Draw the picture of :func:`render_svg` to a PNG file with matplotlib (Agg).

    Parameters
    ----------
    hand, joint_angles, candidates, true_pose, contacts_points, contact_kinds, scores, title
        As for :func:`render_svg`; ``size_px``, ``faces`` and ``true_face`` too.
    path : str or Path
        Where to write the PNG (parent folders are created).

    Returns
    -------
    Path
        The file written.
    """
    from matplotlib.figure import Figure

    if size_px < 16:
        raise ValueError("size_px must be at least 16")
    scene = _build_scene(
        hand,
        joint_angles,
        candidates,
        true_pose,
        contacts_points,
        scores,
        title,
        contact_kinds,
        faces,
        true_face,
    )
    dpi = 100.0
    px_per_mm = size_px / max(scene.width, scene.height)
    fig = Figure(figsize=(scene.width * px_per_mm / dpi, scene.height * px_per_mm / dpi), dpi=dpi)
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    _draw_axes(ax, scene, px_per_mm, dpi)
    _save_figure(fig, path, dpi)
    return Path(path)


def render_grid_png(
    panels: Sequence[RenderPanel],
    path: str | Path,
    cols: int = 3,
    *,
    panel_px: int = 360,
    title: str | None = None,
    fit_cells: bool = False,
) -> Path:
    """Draw several grasps side by side in one PNG (benchmark and documentation figures).

    Parameters
    ----------
    panels : sequence of RenderPanel
        The pictures, in reading order (left to right, then down).
    path : str or Path
        Where to write the PNG (parent folders are created).
    cols : int
        Number of columns.
    panel_px : int
        Size in pixels of each panel's cell (square).
    title : str, optional
        A caption above the whole grid.
    fit_cells : bool
        Cells ``panel_px`` wide and only as tall as the tallest panel needs (at most square),
        instead of square.

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    ValueError
        When there are no panels or ``cols`` < 1.
    """
    from matplotlib.figure import Figure

    if not panels:
        raise ValueError("render_grid_png needs at least one panel")
    if cols < 1:
        raise ValueError("cols must be at least 1")
    cols = min(cols, len(panels))
    rows = math.ceil(len(panels) / cols)
    dpi = 100.0
    scenes = [
        _build_scene(
            panel.hand,
            panel.joint_angles,
            panel.candidates,
            panel.true_pose,
            panel.contacts_points,
            panel.scores,
            panel.title,
            panel.contact_kinds,
            faces=panel.faces,
            true_face=panel.true_face,
            ranks=panel.ranks,
        )
        for panel in panels
    ]
    cell_px = float(panel_px)
    if fit_cells:  # as tall as the tallest panel needs
        cell_px *= min(1.0, max(sc.height / sc.width for sc in scenes))
    band = 0.09 * panel_px if title else 0.0  # the caption's strip above the panels (px)
    height = rows * cell_px + band
    fig = Figure(figsize=(cols * panel_px / dpi, height / dpi), dpi=dpi)
    if title:
        fig.text(0.5, 1.0 - 0.5 * band / height, title, ha="center", va="center", fontsize=12)
    for k, scene in enumerate(scenes):
        r, c = divmod(k, cols)
        cell = cell_px / height
        ax = fig.add_axes((c / cols, 1.0 - band / height - (r + 1) * cell, 1.0 / cols, cell))
        # equal aspect inside the cell: the longer side fills it
        px_per_mm = min(panel_px / scene.width, cell_px / scene.height)
        _draw_axes(ax, scene, px_per_mm, dpi)
    _save_figure(fig, path, dpi)
    return Path(path)


def render_answer_png(
    hand: Hand,
    joint_angles: Sequence[Sequence[float]],
    candidates: Sequence[tuple[ObjectModel, Pose]],
    path: str | Path,
    *,
    true_pose: tuple[ObjectModel, Pose] | None = None,
    contacts_points: PointsLike | None = None,
    contact_kinds: Sequence[str] | None = None,
    scores: Sequence[float] | None = None,
    title: str | None = None,
    faces: Sequence[int | None] | None = None,
    true_face: int | None = None,
    size_px: int = 480,
    panel_px: int = 420,
) -> Path:
    """An answer's PNG: :func:`render_png`, or, when its candidates lie on several stable
    faces of 3-D parts, one panel per face's slice (:func:`render_grid_png`).

    The slices of different faces are different polygons, and candidates on a few faces
    in one picture hide each other; a panel per face shows each face's candidates (their
    ranks in the answer kept, the face's best drawn solid), the best candidate's contacts
    with it, and the true pose on its own face's panel (a panel of its own when no
    candidate is on that face).
    Arguments are those of :func:`render_png`; ``panel_px`` is the size of a panel.
    """
    face_of = list(faces) if faces is not None else [None] * len(candidates)
    groups: dict[str, list[int]] = {}
    for i, (obj, _pose) in enumerate(candidates):
        groups.setdefault(obj.id, []).append(i)
    if all(f is None for f in face_of) or len(groups) < 2:
        return render_png(
            hand,
            joint_angles,
            candidates,
            path,
            true_pose=true_pose,
            contacts_points=contacts_points,
            contact_kinds=contact_kinds,
            scores=scores,
            title=title,
            size_px=size_px,
            faces=faces,
            true_face=true_face,
        )
    if true_pose is not None and true_pose[0].id not in groups:
        groups[true_pose[0].id] = []
    panels = []
    for oid, members in groups.items():
        truth_here = true_pose if true_pose is not None and true_pose[0].id == oid else None
        obj = ([candidates[i][0] for i in members] + [p[0] for p in [truth_here] if p])[0]
        name = oid if obj.section is None else f"{obj.section.part_id} face {obj.section.face}"
        if members:
            total = sum(float(scores[i]) for i in members) if scores is not None else None
            caption = f"{name}: {len(members)} candidate(s)"
            caption += "" if total is None else f", p = {total:.2f}"
        else:
            caption = f"{name}: the true pose, no candidate"
        best_here = 0 in members
        panels.append(
            RenderPanel(
                hand=hand,
                joint_angles=joint_angles,
                candidates=[candidates[i] for i in members],
                true_pose=truth_here,
                contacts_points=contacts_points if best_here else None,
                contact_kinds=contact_kinds if best_here else None,
                scores=None if scores is None else [scores[i] for i in members],
                title=caption,
                faces=[face_of[i] for i in members],
                true_face=true_face if truth_here is not None else None,
                ranks=members,
            )
        )
    cols = len(panels) if len(panels) <= 3 else math.ceil(math.sqrt(len(panels)))
    return render_grid_png(panels, path, cols, panel_px=panel_px, title=title, fit_cells=True)


# --------------------------------------------------------------------------- 3-D


#: Feature edges of a mesh: triangle edges whose two faces turn by more than this (rad).
_FEATURE_ANGLE = math.radians(1.0)
#: Where the light comes from in the 3-D picture (palm frame, towards the light).
_LIGHT = np.array([-0.35, -0.55, 1.0]) / np.linalg.norm([-0.35, -0.55, 1.0])


def _placed_mesh(part: MeshPart, placement: FloatArray) -> FloatArray:
    """The part's vertices (N, 3) moved by a 4 x 4 ``palm_from_mesh``, in millimetres."""
    m = np.asarray(placement, dtype=float)
    out: FloatArray = (np.asarray(part.vertices, dtype=float) @ m[:3, :3].T + m[:3, 3]) * 1000.0
    return out


def _triangle_normals(verts: FloatArray, tris: NDArray[np.int64]) -> FloatArray:
    a, b, c = verts[tris[:, 0]], verts[tris[:, 1]], verts[tris[:, 2]]
    n = np.cross(b - a, c - a)
    out: FloatArray = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    return out


def _feature_edges(verts: FloatArray, tris: NDArray[np.int64]) -> FloatArray:
    """The mesh's outline: the edges (E, 2, 3) where it folds (not the flat faces'
    triangulation diagonals), and any edge without exactly two triangles."""
    tris = np.asarray(tris, dtype=np.int64)
    normals = _triangle_normals(verts, tris)
    edges = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    owner = np.tile(np.arange(len(tris)), 3)
    keys, inverse, counts = np.unique(
        np.sort(edges, axis=1), axis=0, return_inverse=True, return_counts=True
    )
    inverse = inverse.reshape(-1)
    order = np.argsort(inverse, kind="stable")
    start = np.cumsum(counts) - counts
    first = owner[order[start]]
    second = owner[order[np.minimum(start + 1, len(order) - 1)]]
    turn = np.einsum("ij,ij->i", normals[first], normals[second])
    keep = (counts != 2) | (turn < math.cos(_FEATURE_ANGLE))
    out: FloatArray = verts[keys[keep]]
    return out


def _shaded(colour: str, normals: FloatArray, alpha: float) -> FloatArray:
    """RGBA per triangle: ``colour`` lit from :data:`_LIGHT` (Lambert, with an ambient part)."""
    from matplotlib.colors import to_rgb

    base = np.asarray(to_rgb(colour), dtype=float)
    light = np.clip(normals @ _LIGHT, 0.0, 1.0)[:, None]
    rgb = np.clip(base * (0.55 + 0.45 * light) + 0.35 * (1.0 - base) * light, 0.0, 1.0)
    out: FloatArray = np.concatenate([rgb, np.full((len(normals), 1), alpha)], axis=1)
    return out


def render_part_png(
    hand: Hand,
    joint_angles: Sequence[Sequence[float]],
    part: MeshPart,
    obj: ObjectModel,
    pose: Pose,
    path: str | Path,
    *,
    true_pose: tuple[ObjectModel, Pose] | None = None,
    label: str | None = None,
    title: str | None = None,
    size_px: int = 720,
    elev: float = 38.0,
    azim: float = -62.0,
) -> Path:
    """Draw a 3-D part in a candidate's pose against the hand's plane, to a PNG (matplotlib).

    Everything is in the palm frame, in millimetres: the grasp plane is z = 0 and holds the
    hand's bodies (flat outlines, as :func:`render_svg` draws them) and the candidate's slice
    (an outline on the part); the table the part rests on is the plane z = -h (``h`` the
    slice's height above it), drawn lightly.  The part is its shaded triangles moved by
    :func:`~graspose.core.geometry.frames.palm_from_mesh` of ``pose`` on ``obj``'s face; the
    true pose, when given, is a second mesh drawn as its outline only.

    Parameters
    ----------
    hand : Hand
        The hand model.
    joint_angles : sequence of sequence of float
        ``joint_angles[f][j]`` (rad).
    part : MeshPart
        The part (its triangles, metres).
    obj : ObjectModel
        The slice of the face the candidate rests on (its ``section`` is set).
    pose : Pose
        The candidate's planar pose of that slice.
    path : str or Path
        Where to write the PNG (parent folders are created).
    true_pose : (ObjectModel, Pose), optional
        The true face's slice and planar pose.
    label : str, optional
        The candidate's legend entry (default: the part's id and face).
    title : str, optional
        Caption above the picture.
    size_px : int
        Width of the picture in pixels (its height is 4/5 of it).
    elev, azim : float
        The camera's elevation and azimuth (degrees).

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    ValueError
        When ``obj`` (or the truth's) is not a slice of ``part``.
    """
    import mpl_toolkits.mplot3d  # type: ignore[import-untyped]  # noqa: F401  (the projection)
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    from matplotlib.ticker import MaxNLocator
    from mpl_toolkits.mplot3d.art3d import (  # type: ignore[import-untyped]
        Line3DCollection,
        Poly3DCollection,
    )

    from graspose.core.geometry.frames import palm_from_mesh

    if size_px < 64:
        raise ValueError("size_px must be at least 64")
    for what, o in (("obj", obj), ("true_pose", None if true_pose is None else true_pose[0])):
        if o is not None and (o.section is None or o.section.mesh_hash != part.mesh_hash):
            raise ValueError(f"{what} must be a slice of part {part.id!r} (a stable face's)")
    assert obj.section is not None
    tris = np.asarray(part.triangles, dtype=np.int64)
    verts = _placed_mesh(part, palm_from_mesh(pose, obj.section))
    table_z = -obj.section.height * 1000.0
    outline = np.asarray(world_from_object(obj.vertex_array, pose.as_array())) * 1000.0
    truth_verts = None
    truth_table_z = None
    if true_pose is not None:
        t_obj, t_pose = true_pose
        assert t_obj.section is not None
        truth_verts = _placed_mesh(part, palm_from_mesh(t_pose, t_obj.section))
        if abs(t_obj.section.height - obj.section.height) > 1e-9:
            truth_table_z = -t_obj.section.height * 1000.0
    geo = hand_geometry(hand, [list(map(float, row)) for row in joint_angles])
    bodies = np.asarray(geo.corners, dtype=float) * 1000.0

    # the box: everything drawn, and the table a margin beyond it
    xy = np.concatenate(
        [bodies.reshape(-1, 2), verts[:, :2]]
        + ([] if truth_verts is None else [truth_verts[:, :2]])
    )
    if not np.all(np.isfinite(xy)) or not np.all(np.isfinite(verts)):
        raise ValueError("geometry to render is not finite")
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    margin = 0.08 * float(np.max(hi - lo))
    lo, hi = lo - margin, hi + margin
    zs = [0.0, table_z, float(verts[:, 2].max())]
    if truth_verts is not None:
        zs.append(float(truth_verts[:, 2].max()))
    if truth_table_z is not None:
        zs.append(truth_table_z)
    z_lo, z_hi = min(zs), max(zs)

    dpi = 100.0
    fig = Figure(figsize=(size_px / dpi, 0.8 * size_px / dpi), dpi=dpi)
    ax: Any = fig.add_subplot(projection="3d", computed_zorder=False)
    ax.set_position((0.0, 0.08, 1.0, 0.84))

    def table(z: float) -> list[list[tuple[float, float, float]]]:
        x0, y0 = (float(v) for v in lo)
        x1, y1 = (float(v) for v in hi)
        return [[(x0, y0, z), (x1, y0, z), (x1, y1, z), (x0, y1, z)]]

    ax.add_collection3d(
        Poly3DCollection(
            table(table_z), facecolor=TABLE_COLOUR, alpha=0.22, edgecolor=TABLE_COLOUR, zorder=1
        )
    )
    if truth_table_z is not None:
        ax.add_collection3d(
            Poly3DCollection(
                table(truth_table_z),
                facecolor="none",
                edgecolor=TRUTH_COLOUR,
                linestyle=(0, (4, 3)),
                linewidth=0.8,
                zorder=1,
            )
        )
    # the part's shadow on the table: where it rests
    shadow = verts[tris].copy()
    shadow[..., 2] = table_z
    ax.add_collection3d(
        Poly3DCollection(list(shadow), facecolor="#7a7060", alpha=0.06, edgecolor="none", zorder=2)
    )
    hand_faces = [[(float(x), float(y), 0.0) for x, y in body] for body in bodies]
    ax.add_collection3d(
        Poly3DCollection(
            hand_faces,
            facecolor=[PALM_FILL] + [LINK_FILL] * (len(bodies) - 1),
            edgecolor=BODY_STROKE,
            linewidth=0.7,
            alpha=0.55,
            zorder=3,
        )
    )
    ax.add_collection3d(
        Poly3DCollection(
            list(verts[tris]),
            facecolor=list(_shaded(CAND_COLOUR, _triangle_normals(verts, tris), 0.8)),
            edgecolor="none",
            zorder=4,
        )
    )
    ax.add_collection3d(
        Line3DCollection(
            list(_feature_edges(verts, tris)), colors=CAND0_COLOUR, linewidths=1.0, zorder=5
        )
    )
    ring = np.vstack([outline, outline[:1]])
    ax.plot(
        ring[:, 0], ring[:, 1], np.zeros(len(ring)), color=CONTACT_COLOUR, linewidth=1.1, zorder=6
    )
    if truth_verts is not None:
        ax.add_collection3d(
            Line3DCollection(
                list(_feature_edges(truth_verts, tris)),
                colors=TRUTH_COLOUR,
                linewidths=1.6,
                linestyles="solid",
                zorder=7,
            )
        )

    ax.set_xlim(float(lo[0]), float(hi[0]))
    ax.set_ylim(float(lo[1]), float(hi[1]))
    ax.set_zlim(z_lo, z_hi)
    ax.set_box_aspect(
        (float(hi[0] - lo[0]), float(hi[1] - lo[1]), max(z_hi - z_lo, 1e-6)), zoom=1.2
    )
    ax.view_init(elev=elev, azim=azim)
    ax.set_xlabel("x (mm)", fontsize=8, labelpad=-2)
    ax.set_ylabel("y (mm)", fontsize=8, labelpad=-2)
    ax.set_zlabel("z (mm)", fontsize=8, labelpad=-4)
    ax.tick_params(labelsize=7, pad=-1)
    ax.zaxis.set_major_locator(MaxNLocator(3))
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_pane_color((1.0, 1.0, 1.0, 0.0))
        axis._axinfo["grid"]["color"] = (0.85, 0.85, 0.85, 1.0)
    assert obj.section is not None
    handles: list[Any] = [
        Patch(
            facecolor=CAND0_COLOUR,
            alpha=0.6,
            edgecolor=CAND0_COLOUR,
            label=label or f"{part.id}, face {obj.section.face}",
        ),
        Line2D([], [], color=CONTACT_COLOUR, linewidth=1.1, label="slice at the grasp plane"),
    ]
    if true_pose is not None:
        assert true_pose[0].section is not None
        handles.append(
            Line2D(
                [],
                [],
                color=TRUTH_COLOUR,
                linewidth=1.6,
                label=f"true pose, face {true_pose[0].section.face}"
                + ("" if truth_table_z is None else f" (its table dashed, {truth_table_z:.1f} mm)"),
            )
        )
    handles += [
        Patch(facecolor=LINK_FILL, edgecolor=BODY_STROKE, label="hand, z = 0"),
        Patch(
            facecolor=TABLE_COLOUR,
            alpha=0.4,
            label=f"table, z = {table_z:.1f} mm",
        ),
    ]
    fig.legend(
        handles=handles, loc="lower center", ncol=min(len(handles), 3), frameon=False, fontsize=8
    )
    if title:
        fig.text(0.5, 0.965, title, ha="center", va="top", fontsize=10)
    _save_figure(fig, path, dpi)
    return Path(path)
