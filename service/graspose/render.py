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
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape, quoteattr

import numpy as np
from numpy.typing import NDArray

from graspose.core.geometry.kinematics import hand_geometry
from graspose.core.geometry.planar import world_from_object
from graspose.core.model import Contact, Hand, ObjectModel, Pose

FloatArray = NDArray[np.float64]

#: Points in the palm frame (m): a sequence of ``(x, y)`` pairs or an array (K, 2).
PointsLike = Sequence[tuple[float, float]] | Sequence[Sequence[float]] | FloatArray

__all__ = [
    "RenderPanel",
    "contact_points",
    "render_grid_png",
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
    """

    hand: Hand
    joint_angles: Sequence[Sequence[float]]
    candidates: Sequence[tuple[ObjectModel, Pose]] = ()
    true_pose: tuple[ObjectModel, Pose] | None = None
    contacts_points: PointsLike | None = None
    scores: Sequence[float] | None = None
    title: str | None = None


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
) -> _Scene:
    if scores is not None and len(scores) != len(candidates):
        raise ValueError(f"scores needs one entry per candidate ({len(candidates)})")
    geo = hand_geometry(hand, [list(map(float, row)) for row in joint_angles])
    mm = 1000.0
    bodies = [np.asarray(c * mm, dtype=float) for c in geo.corners]
    joint_rows = [j[:-1] for j in geo.joints]  # the fingertip is not a joint
    joints = np.concatenate(joint_rows, axis=0) * mm if joint_rows else np.zeros((0, 2))
    polys: list[FloatArray] = []
    labels: list[str] = []
    for i, (obj, pose) in enumerate(candidates):
        polys.append(np.asarray(world_from_object(obj.vertex_array, pose.as_array()) * mm))
        labels.append(f"#{i}")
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
    legend = _legend_rows(len(polys), scores, truth is not None, kinds)
    legend_space = (LEGEND_WIDTH + 2.0) * unit if legend else 0.0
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
        label_pos=_place_labels(polys, 3.6 * unit),
        legend=legend,
        legend_pos=(x1 + pad + 1.0 * unit, y1),
    )
    return scene


#: The legend's width and row height, in scene units (1/100 of the picture's span).
LEGEND_WIDTH = 36.0
LEGEND_ROW = 4.2
#: The contact kinds as the legend names them.
CONTACT_KIND_NAMES = {"vertex": "contact, part vertex", "edge": "contact, part edge"}


def _legend_rows(
    n_candidates: int, scores: Sequence[float] | None, truth: bool, kinds: Sequence[str]
) -> list[tuple[str, str, str]]:
    """(style, colour, text) per legend row: each candidate by rank with its probability,
    the true pose, each contact kind drawn."""
    rows: list[tuple[str, str, str]] = []
    for i in range(n_candidates):
        text = f"#{i}" if scores is None else f"#{i}  p = {float(scores[i]):.2f}"
        rows.append(("best" if i == 0 else "other", CAND0_COLOUR if i == 0 else CAND_COLOUR, text))
    if truth:
        rows.append(("truth", TRUTH_COLOUR, "true pose"))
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


def describe_answer(object_ids: Sequence[str], determinate: bool) -> str:
    """A picture's title for an answer whose candidates are of ``object_ids`` (best first):
    the parts, how many candidates, and whether the grasp fixes the pose."""
    if not object_ids:
        return "no pose explains this grasp"
    title = f"{', '.join(dict.fromkeys(object_ids))}: {len(object_ids)} candidate(s)"
    if not determinate:
        title += ", the grasp does not fix the pose"
    elif len(object_ids) > 1:
        title += ", ambiguous"
    return title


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
        hand, joint_angles, candidates, true_pose, contacts_points, scores, title, contact_kinds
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
) -> Path:
    """Draw the picture of :func:`render_svg` to a PNG file with matplotlib (Agg).

    Parameters
    ----------
    hand, joint_angles, candidates, true_pose, contacts_points, contact_kinds, scores, title
        As for :func:`render_svg`; ``size_px`` too.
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
        hand, joint_angles, candidates, true_pose, contacts_points, scores, title, contact_kinds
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
    fig = Figure(figsize=(cols * panel_px / dpi, rows * panel_px / dpi), dpi=dpi)
    for k, panel in enumerate(panels):
        scene = _build_scene(
            panel.hand,
            panel.joint_angles,
            panel.candidates,
            panel.true_pose,
            panel.contacts_points,
            panel.scores,
            panel.title,
        )
        r, c = divmod(k, cols)
        ax = fig.add_axes((c / cols, 1.0 - (r + 1) / rows, 1.0 / cols, 1.0 / rows))
        # equal aspect inside a square cell: the longer side fills it
        px_per_mm = panel_px / max(scene.width, scene.height)
        _draw_axes(ax, scene, px_per_mm, dpi)
    _save_figure(fig, path, dpi)
    return Path(path)
