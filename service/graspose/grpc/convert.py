"""The gRPC wire format: proto messages <-> the JSON contract's dictionaries.

The one conversion module of gRPC.  Requests become the same dictionaries REST hands to the
application layer (so validation, and its field names, are shared); the application layer's
response dictionaries become messages.  Nothing is validated here beyond what the message
types already guarantee: a malformed value is passed on, in its wire shape, to the layer whose
rules reject it naming the field (e.g. a ``Matrix3`` without 9 values stays a flat list, and the
calibration core rejects ``samples[k].hand_rotation``).
"""

from __future__ import annotations

import base64
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from graspose.core.model import OPTION_NAMES
from graspose.grpc.gen import calibration_pb2 as cpb
from graspose.grpc.gen import poses_pb2 as ppb

_FLAG_IN: dict[int, bool | None] = {
    ppb.FLAG_UNKNOWN: None,
    ppb.FLAG_TRUE: True,
    ppb.FLAG_FALSE: False,
}
#: Each is an optional field of the Options message (the prior is a message of its own).
_OPTION_FIELDS = tuple(n for n in OPTION_NAMES if n != "prior")
_CONTACT_FIELDS = ("vertex", "finger", "link", "face", "end", "edge")
_STATS_FIELDS = (
    "expanded_nodes",
    "expanded_paths",
    "generated_poses",
    "verified_poses",
    "full_tree_paths",
    "solve_ms",
    "hypotheses",
)


# ----------------------------------------------------------------------- poses in


def _point(p: ppb.Point) -> list[float]:
    return [p.x, p.y]


def flag_to_json(flag: int) -> bool | int | None:
    """A :class:`Flag` as the contract's ``true`` / ``false`` / ``null``.

    A value outside the enum (proto3 keeps unknown enum numbers) stays an int, so validation
    refuses it naming the field instead of reading it as "unknown".
    """
    return _FLAG_IN.get(flag, flag)


def hand_from_message(hand: ppb.Hand) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if hand.HasField("palm"):
        palm = hand.palm
        out["palm"] = {
            "start": _point(palm.start),
            "end": _point(palm.end),
            "width": palm.width,
        }
    out["fingers"] = [
        {
            "name": f.name,
            "base": _point(f.base),
            "base_angle": f.base_angle,
            "flex": f.flex,
            "links": [{"length": k.length, "width": k.width} for k in f.links],
            "joint_limits": [[j.lo, j.hi] for j in f.joint_limits],
        }
        for f in hand.fingers
    ]
    if hand.HasField("closing"):
        out["closing"] = hand.closing
    if hand.HasField("grasp_height"):
        out["grasp_height"] = hand.grasp_height
    return out


def object_from_message(obj: ppb.ObjectModel) -> dict[str, Any]:
    """A planar part, or a 3-D part (``mesh`` set: its bytes go on in base64, as in JSON)."""
    out: dict[str, Any] = {}
    if obj.id:
        out["id"] = obj.id
    if not obj.HasField("mesh"):
        out["vertices"] = [_point(v) for v in obj.vertices]
        return out
    if obj.vertices:
        out["vertices"] = [_point(v) for v in obj.vertices]  # refused: a part is one or other
    mesh: dict[str, Any] = {
        "format": obj.mesh.format,
        "data": base64.b64encode(obj.mesh.data).decode("ascii"),
    }
    if obj.mesh.HasField("unit"):
        mesh["unit"] = obj.mesh.unit
    out["mesh"] = mesh
    if obj.HasField("min_face_probability"):
        out["min_face_probability"] = obj.min_face_probability
    if obj.HasField("mesh_hash"):
        out["mesh_hash"] = obj.mesh_hash
    if obj.HasField("section"):
        section: dict[str, Any] = {}
        for name in ("loops", "convex"):
            if obj.section.HasField(name):
                section[name] = getattr(obj.section, name)
        out["section"] = section
    return out


def _pose_from_message(p: ppb.Pose) -> dict[str, float]:
    return {"x": p.x, "y": p.y, "theta": p.theta}


def prior_from_message(prior: ppb.Prior) -> dict[str, Any]:
    """A ``Prior`` in the JSON shape; a covariance without 9 values stays flat (refused later)."""
    kind = prior.WhichOneof("kind")
    if kind == "gaussian":
        g = prior.gaussian
        values = list(g.covariance)
        cov: Any = [values[0:3], values[3:6], values[6:9]] if len(values) == 9 else values
        out: dict[str, Any] = {"kind": "gaussian", "covariance": cov}
        if g.HasField("mean"):
            out["mean"] = _pose_from_message(g.mean)
        return out
    if kind == "box":
        b = prior.box
        out = {"kind": "box"}
        if b.HasField("low"):
            out["low"] = _pose_from_message(b.low)
        if b.HasField("high"):
            out["high"] = _pose_from_message(b.high)
        return out
    return {"kind": "none"}  # an empty Prior message: refused, naming options.prior.kind


def options_from_message(options: ppb.Options) -> dict[str, Any]:
    out = {name: getattr(options, name) for name in _OPTION_FIELDS if options.HasField(name)}
    if options.HasField("prior"):
        out["prior"] = prior_from_message(options.prior)
    return out


def pose_request_from_message(msg: ppb.PoseRequest) -> dict[str, Any]:
    """A ``PoseRequest`` in the shape of the ``POST /v1/poses`` body."""
    out: dict[str, Any] = {}
    source = msg.WhichOneof("hand_source")
    if source == "hand":
        out["hand"] = hand_from_message(msg.hand)
    elif source == "hand_id":
        out["hand_id"] = msg.hand_id
    if msg.objects:
        out["objects"] = [object_from_message(o) for o in msg.objects]
    if msg.object_ids:
        out["object_ids"] = list(msg.object_ids)
    out["joint_angles"] = [list(f.angles) for f in msg.joint_angles]
    out["torque_flags"] = [[flag_to_json(x) for x in f.flags] for f in msg.torque_flags]
    if msg.link_contacts:
        out["link_contacts"] = [[flag_to_json(x) for x in f.flags] for f in msg.link_contacts]
    out["palm_contact"] = flag_to_json(msg.palm_contact)
    if msg.HasField("options"):
        out["options"] = options_from_message(msg.options)
    if msg.HasField("grasp_height"):
        out["grasp_height"] = msg.grasp_height
    return out


# ---------------------------------------------------------------------- poses out


def contact_message(data: Mapping[str, Any]) -> ppb.Contact:
    msg = ppb.Contact(kind=data["kind"])
    for name in _CONTACT_FIELDS:
        value = data.get(name)
        if value is not None:
            setattr(msg, name, value)
    return msg


def _pose(p: Mapping[str, float]) -> ppb.Pose:
    return ppb.Pose(x=p["x"], y=p["y"], theta=p["theta"])


def family_message(f: Mapping[str, Any]) -> ppb.Family:
    return ppb.Family(
        branches=[
            ppb.FamilyBranch(direction=b["direction"], length=b["length"], end=_pose(b["end"]))
            for b in f["branches"]
        ],
        samples=[_pose(p) for p in f.get("samples", [])],
    )


def advice_message(a: Mapping[str, Any]) -> ppb.Advice:
    return ppb.Advice(
        action=a["action"],
        params={k: float(v) for k, v in a["params"].items()},
        outcomes=[
            ppb.Outcome(label=o["label"], probability=o["probability"], candidates=o["candidates"])
            for o in a["outcomes"]
        ],
        expected_candidates=a["expected_candidates"],
        expected_entropy=a["expected_entropy"],
    )


def candidate_message(c: Mapping[str, Any]) -> ppb.Candidate:
    msg = ppb.Candidate(
        object_id=c["object_id"],
        pose=_pose(c["pose"]),
        score=c["score"],
        contacts=[contact_message(k) for k in c["contacts"]],
        constraints=c.get("constraints", 3),
    )
    if c.get("family") is not None:
        msg.family.CopyFrom(family_message(c["family"]))
    if c.get("face") is not None:
        msg.face = c["face"]
        msg.face_probability = c["face_probability"]
        p3 = c["pose3d"]
        msg.pose3d.CopyFrom(ppb.Pose3D(position=p3["position"], quaternion=p3["quaternion"]))
    if c.get("covariance") is not None:
        msg.covariance.extend(x for row in c["covariance"] for x in row)
        u = c["uncertainty"]
        msg.uncertainty.CopyFrom(
            ppb.Uncertainty(semi_axes_mm=u["semi_axes_mm"], theta_deg=u["theta_deg"])
        )
    return msg


def pose_response_message(data: Mapping[str, Any]) -> ppb.PoseResponse:
    """The ``POST /v1/poses`` response dictionary (``result_to_dict``) as a message."""
    stats = data["stats"]
    return ppb.PoseResponse(
        candidates=[candidate_message(c) for c in data["candidates"]],
        ambiguous=data["ambiguous"],
        source=data["source"],
        complete=data["complete"],
        stats=ppb.Stats(**{k: stats[k] for k in _STATS_FIELDS if k in stats}),
        warnings=list(data.get("warnings") or []),
        determinate=data.get("determinate", False),
        disambiguation=[advice_message(a) for a in data.get("disambiguation", [])],
    )


# ----------------------------------------------------------------- calibration in


def _vec(v: cpb.Vec3) -> list[float]:
    return [v.x, v.y, v.z]


def matrix_to_list(m: cpb.Matrix3) -> Any:
    """Row-major 9 values as a 3x3 list; any other count stays flat (and is refused later)."""
    values = list(m.values)
    if len(values) == 9:
        return [values[0:3], values[3:6], values[6:9]]
    return values


def settings_from_message(msg: cpb.CalibrationSettings) -> dict[str, Any]:
    """Calibration settings in the request's JSON shape (absent fields: the defaults)."""
    out: dict[str, Any] = {}
    for name in ("weight", "method", "frame", "loss", "loss_scale", "max_iterations"):
        if msg.HasField(name):
            out[name] = getattr(msg, name)
    if msg.tip_masses:
        out["tip_masses"] = list(msg.tip_masses)
    return out


def sample_from_message(msg: cpb.Sample) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if msg.forces:
        out["forces"] = [_vec(v) for v in msg.forces]
    if msg.raw_forces:
        out["raw_forces"] = [_vec(v) for v in msg.raw_forces]
    if msg.tip_rotations:
        out["tip_rotations"] = [matrix_to_list(m) for m in msg.tip_rotations]
    if msg.HasField("hand_rotation"):
        out["hand_rotation"] = matrix_to_list(msg.hand_rotation)
    return out


def calibration_request_from_message(msg: cpb.CalibrationRequest) -> dict[str, Any]:
    """A ``CalibrationRequest`` in the shape of the ``POST /v1/calibrations`` body."""
    out = settings_from_message(msg.settings)
    out["samples"] = [sample_from_message(s) for s in msg.samples]
    return out


def orientation_request_from_message(msg: cpb.OrientationRequest) -> dict[str, Any]:
    return {
        "measured_normals": [_vec(v) for v in msg.measured_normals],
        "model_normals": [_vec(v) for v in msg.model_normals],
    }


# ---------------------------------------------------------------- calibration out


def _nan(value: float | None) -> float:
    return math.nan if value is None else float(value)


def _vecs(rows: Iterable[Sequence[float | None]]) -> list[cpb.Vec3]:
    return [cpb.Vec3(x=_nan(r[0]), y=_nan(r[1]), z=_nan(r[2])) for r in rows]


def _optional(msg: Any, name: str, value: float | None) -> None:
    if value is not None:
        setattr(msg, name, value)


def calibration_result_message(data: Mapping[str, Any]) -> cpb.CalibrationResult:
    """``calibration_result_to_dict`` as a message (JSON null: absent, or NaN in a list)."""
    se = data["standard_errors"]
    obs = data["observability"]
    errors = cpb.StandardErrors(rotation_vector=_vecs(se["rotation_vector"]))
    _optional(errors, "weight", se.get("weight"))
    _optional(errors, "sigma", se.get("sigma"))
    observability = cpb.Observability(weakest_direction=_vecs(obs["weakest_direction"]))
    _optional(observability, "condition", obs.get("condition"))
    _optional(observability, "information_ratio", obs.get("information_ratio"))
    msg = cpb.CalibrationResult(
        corrections=[
            cpb.Correction(
                quaternion=c["quaternion"],
                rotation_vector=c["rotation_vector"],
                euler_zyx=c["euler_zyx"],
            )
            for c in data["corrections"]
        ],
        residuals=[_nan(r) for r in data["residuals"]],
        standard_errors=errors,
        converged=data["converged"],
        iterations=data["iterations"],
        gauge=data["gauge"],
        method=data["method"],
        frame=data["frame"],
        loss=data["loss"],
        n_samples=data["n_samples"],
        observability=observability,
        warnings=list(data["warnings"]),
    )
    _optional(msg, "weight", data.get("weight"))
    _optional(msg, "residual_rms", data.get("residual_rms"))
    return msg


def orientation_result_message(data: Mapping[str, Any]) -> cpb.OrientationResult:
    return cpb.OrientationResult(
        quaternion=data["quaternion"],
        rotation_vector=data["rotation_vector"],
        euler_zyx=data["euler_zyx"],
        residuals_rad=data["residuals_rad"],
        rms_rad=data["rms_rad"],
        converged=data["converged"],
        iterations=data["iterations"],
    )
