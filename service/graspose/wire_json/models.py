"""The domain types in the JSON contract's shape, both ways.

Hands, object models, readings, solver options, priors, poses and contacts.  Each parser
checks the structure (members, lists) and applies the domain's rules and limits, which
:mod:`graspose.core.model` defines (``MAX_FINGERS``, ``OPTION_BOUNDS``, ``check_*``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from graspose.core.errors import InvalidInputError
from graspose.core.model import (
    LIMIT_SIGMAS,
    MAX_FINGERS,
    MAX_LINKS_PER_FINGER,
    MAX_NAME_LENGTH,
    MAX_OBJECT_VERTICES,
    MIN_DIMENSION,
    OPTION_BOUNDS,
    OPTION_CHOICES,
    OPTION_NAMES,
    BoxPrior,
    Contact,
    Finger,
    GaussianPrior,
    GraspReading,
    Hand,
    Link,
    ObjectModel,
    Palm,
    Pose,
    Prior,
    SolveOptions,
    SolveStats,
    TorqueFlag,
    check_closing,
    check_covariance3,
    check_dimension,
    check_finite,
    check_point,
    check_resource_id,
    check_simple_ccw_polygon,
    effective_noise,
)
from graspose.wire_json.fields import (
    check_fields,
    check_list,
    reject_unknown,
    required,
)

#: The fields of each part of a hand and of an object model, as the wire spells them.
HAND_FIELDS = ("palm", "fingers", "closing", "grasp_height")


PALM_FIELDS = ("start", "end", "width")


FINGER_FIELDS = ("name", "base", "base_angle", "flex", "links", "joint_limits")


LINK_FIELDS = ("length", "width")


OBJECT_FIELDS = ("id", "vertices")


def palm_from_dict(data: Mapping[str, Any], field_name: str = "hand.palm") -> Palm:
    data = check_fields(data, PALM_FIELDS, field_name)
    start = check_point(required(data, "start", field_name), f"{field_name}.start")
    end = check_point(required(data, "end", field_name), f"{field_name}.end")
    if math.dist(start, end) < MIN_DIMENSION:
        raise InvalidInputError(
            f"{field_name}.end", f"palm face is shorter than {MIN_DIMENSION:g} m", end
        )
    width = check_dimension(required(data, "width", field_name), f"{field_name}.width")
    return Palm(start=start, end=end, width=width)


def finger_from_dict(data: Mapping[str, Any], field_name: str) -> Finger:
    data = check_fields(data, FINGER_FIELDS, field_name)
    name = data.get("name", "")
    if not isinstance(name, str):
        raise InvalidInputError(f"{field_name}.name", "must be a string", name)
    if len(name) > MAX_NAME_LENGTH:
        raise InvalidInputError(
            f"{field_name}.name", f"allows at most {MAX_NAME_LENGTH} characters", len(name)
        )
    base = check_point(required(data, "base", field_name), f"{field_name}.base")
    base_angle = check_finite(required(data, "base_angle", field_name), f"{field_name}.base_angle")
    flex_raw = required(data, "flex", field_name)
    if isinstance(flex_raw, bool) or not isinstance(flex_raw, int) or flex_raw not in (1, -1):
        raise InvalidInputError(f"{field_name}.flex", "must be +1 or -1", flex_raw)
    links_raw = check_list(
        required(data, "links", field_name), f"{field_name}.links", 1, MAX_LINKS_PER_FINGER
    )
    links = []
    for i, link in enumerate(links_raw):
        lf = f"{field_name}.links[{i}]"
        link = check_fields(link, LINK_FIELDS, lf)
        links.append(
            Link(
                length=check_dimension(required(link, "length", lf), f"{lf}.length"),
                width=check_dimension(required(link, "width", lf), f"{lf}.width"),
            )
        )
    limits_raw = check_list(
        required(data, "joint_limits", field_name), f"{field_name}.joint_limits"
    )
    if len(limits_raw) != len(links):
        raise InvalidInputError(
            f"{field_name}.joint_limits",
            f"needs one [lo, hi] per link ({len(links)})",
            len(limits_raw),
        )
    limits = []
    for i, pair in enumerate(limits_raw):
        lo, hi = check_point(pair, f"{field_name}.joint_limits[{i}]")
        if lo > hi:
            raise InvalidInputError(f"{field_name}.joint_limits[{i}]", "lo > hi", [lo, hi])
        if hi - lo > 2 * math.pi:
            raise InvalidInputError(
                f"{field_name}.joint_limits[{i}]", "range wider than a full turn", [lo, hi]
            )
        limits.append((lo, hi))
    return Finger(
        name=name,
        base=base,
        base_angle=base_angle,
        flex=int(flex_raw),
        links=tuple(links),
        joint_limits=tuple(limits),
    )


def hand_from_dict(data: Mapping[str, Any], field_name: str = "hand") -> Hand:
    """Build and validate a :class:`Hand` from its wire dictionary."""
    data = check_fields(data, HAND_FIELDS, field_name)
    palm = palm_from_dict(required(data, "palm", field_name), f"{field_name}.palm")
    fingers_raw = check_list(
        required(data, "fingers", field_name), f"{field_name}.fingers", 1, MAX_FINGERS
    )
    fingers = tuple(
        finger_from_dict(f, f"{field_name}.fingers[{i}]") for i, f in enumerate(fingers_raw)
    )
    # absent: the paper's sequential closing; present, it must name a strategy (not null)
    closing = check_closing(data.get("closing", "sequential"), f"{field_name}.closing")
    raw_height = data.get("grasp_height")
    height = (
        None if raw_height is None else check_dimension(raw_height, f"{field_name}.grasp_height")
    )
    return Hand(palm=palm, fingers=fingers, closing=closing, grasp_height=height)


def hand_to_dict(hand: Hand) -> dict[str, Any]:
    out = _hand_dict(hand)
    if hand.grasp_height is not None:  # absent otherwise: a planar hand's form is unchanged
        out["grasp_height"] = hand.grasp_height
    return out


def _hand_dict(hand: Hand) -> dict[str, Any]:
    return {
        "palm": {
            "start": list(hand.palm.start),
            "end": list(hand.palm.end),
            "width": hand.palm.width,
        },
        "fingers": [
            {
                "name": f.name,
                "base": list(f.base),
                "base_angle": f.base_angle,
                "flex": f.flex,
                "links": [{"length": lk.length, "width": lk.width} for lk in f.links],
                "joint_limits": [list(lim) for lim in f.joint_limits],
            }
            for f in hand.fingers
        ],
        "closing": hand.closing,
    }


def object_from_dict(data: Mapping[str, Any], field_name: str = "objects[0]") -> ObjectModel:
    """Build and validate an :class:`ObjectModel` (simple, counter-clockwise polygon)."""
    data = check_fields(data, OBJECT_FIELDS, field_name)
    obj_id = data.get("id", "object")
    check_resource_id(obj_id, f"{field_name}.id")
    verts_raw = check_list(
        required(data, "vertices", field_name), f"{field_name}.vertices", 3, MAX_OBJECT_VERTICES
    )
    verts = tuple(check_point(v, f"{field_name}.vertices[{i}]") for i, v in enumerate(verts_raw))
    check_simple_ccw_polygon(np.asarray(verts, dtype=float), f"{field_name}.vertices")
    return ObjectModel(id=obj_id, vertices=verts)


def object_to_dict(obj: ObjectModel) -> dict[str, Any]:
    return {"id": obj.id, "vertices": [list(v) for v in obj.vertices]}


def _flag(value: Any, field_name: str) -> TorqueFlag:
    if value is None or isinstance(value, bool):
        return value
    raise InvalidInputError(field_name, "must be true, false or null", value)


def reading_from_dict(
    data: Mapping[str, Any], hand: Hand, joint_noise: float = 0.0
) -> GraspReading:
    """Validate joint angles and flags against ``hand`` (shapes, finiteness, limits)."""
    angles_raw = check_list(required(data, "joint_angles", ""), "joint_angles")
    if len(angles_raw) != len(hand.fingers):
        raise InvalidInputError(
            "joint_angles", f"needs one list per finger ({len(hand.fingers)})", len(angles_raw)
        )
    margin = LIMIT_SIGMAS * effective_noise(joint_noise)
    angles: list[tuple[float, ...]] = []
    for f, (finger, row) in enumerate(zip(hand.fingers, angles_raw, strict=True)):
        items = check_list(row, f"joint_angles[{f}]")
        if len(items) != finger.n_joints:
            raise InvalidInputError(
                f"joint_angles[{f}]", f"needs one angle per joint ({finger.n_joints})", len(items)
            )
        qs = []
        for j, q in enumerate(items):
            qf = check_finite(q, f"joint_angles[{f}][{j}]")
            lo, hi = finger.joint_limits[j]
            if qf < lo - margin or qf > hi + margin:
                raise InvalidInputError(
                    f"joint_angles[{f}][{j}]",
                    f"outside the joint limits [{lo}, {hi}] by more than the declared noise",
                    qf,
                )
            qs.append(qf)
        angles.append(tuple(qs))
    flags = _flag_matrix(required(data, "torque_flags", ""), "torque_flags", hand)
    if flags is None:
        raise InvalidInputError("torque_flags", "is required: one list of flags per finger")
    link_contacts = _flag_matrix(data.get("link_contacts"), "link_contacts", hand)
    palm_contact = _flag(data.get("palm_contact"), "palm_contact")
    return GraspReading(
        joint_angles=tuple(angles),
        torque_flags=flags,
        link_contacts=link_contacts,
        palm_contact=palm_contact,
    )


def _flag_matrix(raw: Any, name: str, hand: Hand) -> tuple[tuple[TorqueFlag, ...], ...] | None:
    if raw is None:
        return None
    rows = check_list(raw, name)
    if len(rows) != len(hand.fingers):
        raise InvalidInputError(name, f"needs one list per finger ({len(hand.fingers)})", len(rows))
    out = []
    for f, (finger, row) in enumerate(zip(hand.fingers, rows, strict=True)):
        items = check_list(row, f"{name}[{f}]")
        if len(items) != finger.n_joints:
            raise InvalidInputError(
                f"{name}[{f}]", f"needs one entry per joint ({finger.n_joints})", len(items)
            )
        out.append(tuple(_flag(x, f"{name}[{f}][{j}]") for j, x in enumerate(items)))
    return tuple(out)


def _bounded(data: Mapping[str, Any], name: str, default: float) -> Any:
    lo, hi, unit = OPTION_BOUNDS[name]
    value = data.get(name, default)
    field_name = f"options.{name}"
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            raise InvalidInputError(field_name, f"must be an integer in [{lo}, {hi}]", value)
        return value
    out = check_finite(value, field_name)
    if not lo <= out <= hi:
        raise InvalidInputError(field_name, f"must lie in [{lo:g}, {hi:g}] {unit}", value)
    return out


def _choice(data: Mapping[str, Any], name: str, default: str | None) -> Any:
    value = data.get(name, default)
    if value is None and default is None:
        return None
    choices = OPTION_CHOICES[name]
    if not isinstance(value, str) or value not in choices:
        said = ", ".join(choices[:-1]) + f" or {choices[-1]}"
        raise InvalidInputError(f"options.{name}", f"must be {said}", value)
    return value


def options_from_dict(data: Mapping[str, Any] | None) -> SolveOptions:
    """Validate solver options (absent fields take their defaults)."""
    if data is None:
        return SolveOptions()
    if not isinstance(data, Mapping):
        raise InvalidInputError("options", "must be an object", data)
    reject_unknown(data, OPTION_NAMES, "options", "is not a known option")
    d = SolveOptions()
    raw_prior = data.get("prior")
    return SolveOptions(
        joint_noise=_bounded(data, "joint_noise", d.joint_noise),
        mode=_choice(data, "mode", d.mode),
        max_candidates=_bounded(data, "max_candidates", d.max_candidates),
        deadline_ms=_bounded(data, "deadline_ms", d.deadline_ms),
        max_nodes=_bounded(data, "max_nodes", d.max_nodes),
        faces=_choice(data, "faces", d.faces),
        closing=_choice(data, "closing", d.closing),
        prior=None if raw_prior is None else prior_from_dict(raw_prior, "options.prior"),
        family_samples=_bounded(data, "family_samples", d.family_samples),
        disambiguation=_choice(data, "disambiguation", d.disambiguation),
    )


def check_pose(value: Any, field_name: str) -> Pose:
    """Coerce ``{"x", "y", "theta"}`` to a :class:`Pose` or raise naming the bad field."""
    if not isinstance(value, Mapping):
        raise InvalidInputError(field_name, "must be an object {x, y, theta}", value)
    reject_unknown(value, ("x", "y", "theta"), field_name, "is not a pose field")
    x, y, theta = (check_finite(value.get(k), f"{field_name}.{k}") for k in ("x", "y", "theta"))
    return Pose(x, y, theta)


def prior_from_dict(data: Any, field_name: str = "prior") -> Prior:
    """``{"mean": pose, "covariance": 3x3}`` (Gaussian) or ``{"low": pose, "high": pose}``
    (uniform box); ``kind`` (``gaussian`` or ``box``) may say which."""
    if not isinstance(data, Mapping):
        raise InvalidInputError(field_name, "must be an object", data)
    kind = data.get("kind", "box" if "low" in data or "high" in data else "gaussian")
    if kind == "gaussian":
        allowed = ("kind", "mean", "covariance")
        reject_unknown(data, allowed, field_name, "is not a Gaussian prior field")
        mean = check_pose(data.get("mean"), f"{field_name}.mean")
        cov = check_covariance3(data.get("covariance"), f"{field_name}.covariance")
        return GaussianPrior(mean, cov)
    if kind == "box":
        reject_unknown(data, ("kind", "low", "high"), field_name, "is not a box prior field")
        low = check_pose(data.get("low"), f"{field_name}.low")
        high = check_pose(data.get("high"), f"{field_name}.high")
        for k in ("x", "y", "theta"):
            if not getattr(low, k) < getattr(high, k):
                raise InvalidInputError(f"{field_name}.high.{k}", "must exceed low", data)
        if high.theta - low.theta > 2 * math.pi:
            raise InvalidInputError(f"{field_name}.high.theta", "must lie within 2 pi of low")
        return BoxPrior(low, high)
    raise InvalidInputError(f"{field_name}.kind", "must be gaussian or box", kind)


def prior_to_dict(prior: Prior) -> dict[str, Any]:
    """The wire form of a prior (what :func:`prior_from_dict` reads)."""

    def pose(p: Pose) -> dict[str, float]:
        return {"x": p.x, "y": p.y, "theta": p.theta}

    if isinstance(prior, GaussianPrior):
        return {
            "kind": "gaussian",
            "mean": pose(prior.mean),
            "covariance": [list(r) for r in prior.covariance],
        }
    return {"kind": "box", "low": pose(prior.low), "high": pose(prior.high)}


def pose_to_dict(pose: Pose) -> dict[str, float]:
    return {"x": pose.x, "y": pose.y, "theta": pose.theta}


def reading_to_dict(reading: GraspReading) -> dict[str, Any]:
    return {
        "joint_angles": [list(r) for r in reading.joint_angles],
        "torque_flags": [list(r) for r in reading.torque_flags],
        "link_contacts": None
        if reading.link_contacts is None
        else [list(r) for r in reading.link_contacts],
        "palm_contact": reading.palm_contact,
    }


def contact_to_dict(contact: Contact) -> dict[str, Any]:
    """A contact in the wire's vocabulary: ``kind`` and the members that name its parts."""
    out: dict[str, Any] = {"kind": contact.kind}
    for key in ("vertex", "finger", "link", "face", "end", "edge"):
        value = getattr(contact, key)
        if value is not None:
            out[key] = value
    return out


def contact_from_dict(data: Any, field_name: str = "contact") -> Contact:
    """The inverse of :func:`contact_to_dict` (a stored or wire contact), checking each type."""
    if not isinstance(data, Mapping):
        raise InvalidInputError(field_name, "must be an object", data)
    kind = data.get("kind")
    if not isinstance(kind, str):
        raise InvalidInputError(f"{field_name}.kind", "must be a string", kind)

    def _int(key: str) -> int | None:
        value = data.get(key)
        if value is None or (isinstance(value, int) and not isinstance(value, bool)):
            return value
        raise InvalidInputError(f"{field_name}.{key}", "must be an integer", value)

    def _str(key: str) -> str | None:
        value = data.get(key)
        if value is None or isinstance(value, str):
            return value
        raise InvalidInputError(f"{field_name}.{key}", "must be a string", value)

    return Contact(
        kind=kind,
        vertex=_int("vertex"),
        edge=_int("edge"),
        finger=_int("finger"),
        link=_int("link"),
        face=_str("face"),
        end=_str("end"),
    )


def stats_to_dict(stats: SolveStats) -> dict[str, Any]:
    """The interpretation-tree statistics (the paper's tables 3.1-3.8)."""
    return {
        "expanded_nodes": stats.expanded_nodes,
        "expanded_paths": stats.expanded_paths,
        "generated_poses": stats.generated_poses,
        "verified_poses": stats.verified_poses,
        "full_tree_paths": stats.full_tree_paths,
        "solve_ms": stats.solve_ms,
        "hypotheses": stats.hypotheses,
    }
