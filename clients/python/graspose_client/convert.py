"""The JSON contract's dictionaries <-> graspose.v1 messages, on the client's side.

Requests go dictionary -> message; answers message -> dictionary, in exactly the shape the
REST API answers (so code written against one works with the other).
"""

from __future__ import annotations

import base64
import math
from collections.abc import Mapping, Sequence
from typing import Any

from graspose_client._gen import calibration_pb2 as cpb
from graspose_client._gen import poses_pb2 as ppb

JSON = dict[str, Any]
_FLAG_OUT: dict[bool | None, ppb.Flag] = {
    True: ppb.FLAG_TRUE,
    False: ppb.FLAG_FALSE,
    None: ppb.FLAG_UNKNOWN,
}
_OPTIONS = (
    "joint_noise",
    "mode",
    "max_candidates",
    "deadline_ms",
    "max_nodes",
    "faces",
    "closing",
    "prior",
    "family_samples",
    "disambiguation",
)
_CONTACT = ("vertex", "finger", "link", "face", "end", "edge")
_STATS = (
    "expanded_nodes",
    "expanded_paths",
    "generated_poses",
    "verified_poses",
    "full_tree_paths",
    "solve_ms",
    "hypotheses",
)
_SETTINGS = ("weight", "method", "frame", "loss", "loss_scale", "max_iterations")


def _flag(value: bool | None) -> ppb.Flag:
    return _FLAG_OUT[value]


def _point(p: Sequence[float]) -> ppb.Point:
    return ppb.Point(x=p[0], y=p[1])


def hand_message(hand: Mapping[str, Any]) -> ppb.Hand:
    palm = hand["palm"]
    msg = ppb.Hand(
        palm=ppb.Palm(start=_point(palm["start"]), end=_point(palm["end"]), width=palm["width"]),
        fingers=[
            ppb.Finger(
                name=f.get("name", ""),
                base=_point(f["base"]),
                base_angle=f["base_angle"],
                flex=f["flex"],
                links=[ppb.Link(length=k["length"], width=k["width"]) for k in f["links"]],
                joint_limits=[ppb.JointLimit(lo=j[0], hi=j[1]) for j in f["joint_limits"]],
            )
            for f in hand["fingers"]
        ],
    )
    if hand.get("closing") is not None:
        msg.closing = hand["closing"]
    if hand.get("grasp_height") is not None:
        msg.grasp_height = hand["grasp_height"]
    return msg


def object_message(o: Mapping[str, Any]) -> ppb.ObjectModel:
    """An object of a pose request: a polygon, or a 3-D part (``mesh``, its data in base64)."""
    msg = ppb.ObjectModel(id=o.get("id", ""), vertices=[_point(v) for v in o.get("vertices", [])])
    mesh = o.get("mesh")
    if mesh is not None:
        msg.mesh.CopyFrom(ppb.MeshFile(format=mesh["format"], data=base64.b64decode(mesh["data"])))
        if mesh.get("unit") is not None:
            msg.mesh.unit = mesh["unit"]
        for name in ("min_face_probability", "mesh_hash"):
            if o.get(name) is not None:
                setattr(msg, name, o[name])
        section = o.get("section") or {}
        if section:
            msg.section.SetInParent()
            for name in ("loops", "convex"):
                if section.get(name) is not None:
                    setattr(msg.section, name, section[name])
    return msg


def pose_request_message(body: Mapping[str, Any]) -> ppb.PoseRequest:
    """A ``POST /v1/poses`` body as a ``PoseRequest``."""
    msg = ppb.PoseRequest(
        objects=[object_message(o) for o in body.get("objects") or []],
        object_ids=list(body.get("object_ids") or []),
        joint_angles=[ppb.FingerAngles(angles=list(r)) for r in body["joint_angles"]],
        torque_flags=[ppb.FingerFlags(flags=[_flag(x) for x in r]) for r in body["torque_flags"]],
        link_contacts=[
            ppb.FingerFlags(flags=[_flag(x) for x in r]) for r in body.get("link_contacts") or []
        ],
        palm_contact=_flag(body.get("palm_contact")),
    )
    if body.get("hand") is not None:
        msg.hand.CopyFrom(hand_message(body["hand"]))
    elif body.get("hand_id") is not None:
        msg.hand_id = body["hand_id"]
    if body.get("grasp_height") is not None:
        msg.grasp_height = body["grasp_height"]
    options = body.get("options")
    if options is not None:
        msg.options.SetInParent()
        for name in _OPTIONS:
            if name != "prior" and options.get(name) is not None:
                setattr(msg.options, name, options[name])
        if options.get("prior") is not None:
            msg.options.prior.CopyFrom(prior_message(options["prior"]))
    return msg


def _pose(p: Mapping[str, float]) -> ppb.Pose:
    return ppb.Pose(x=p["x"], y=p["y"], theta=p["theta"])


def prior_message(prior: Mapping[str, Any]) -> ppb.Prior:
    """``options.prior`` (``{"mean", "covariance"}`` or ``{"low", "high"}``) as a ``Prior``."""
    kind = prior.get("kind", "box" if "low" in prior or "high" in prior else "gaussian")
    msg = ppb.Prior()
    if kind == "box":
        msg.box.SetInParent()
        if prior.get("low") is not None:
            msg.box.low.CopyFrom(_pose(prior["low"]))
        if prior.get("high") is not None:
            msg.box.high.CopyFrom(_pose(prior["high"]))
        return msg
    msg.gaussian.SetInParent()
    if prior.get("mean") is not None:
        msg.gaussian.mean.CopyFrom(_pose(prior["mean"]))
    msg.gaussian.covariance.extend(x for row in prior.get("covariance") or [] for x in row)
    return msg


def _pose_dict(p: ppb.Pose) -> JSON:
    return {"x": p.x, "y": p.y, "theta": p.theta}


def family_dict(f: ppb.Family) -> JSON:
    return {
        "branches": [
            {"direction": list(b.direction), "length": b.length, "end": _pose_dict(b.end)}
            for b in f.branches
        ],
        "samples": [_pose_dict(p) for p in f.samples],
    }


def advice_dict(a: ppb.Advice) -> JSON:
    return {
        "action": a.action,
        "params": dict(a.params),
        "outcomes": [
            {"label": o.label, "probability": o.probability, "candidates": list(o.candidates)}
            for o in a.outcomes
        ],
        "expected_candidates": a.expected_candidates,
        "expected_entropy": a.expected_entropy,
    }


def candidate_dict(c: ppb.Candidate) -> JSON:
    """A ``Candidate`` in the shape of the REST answer (an empty covariance is null)."""
    cov = list(c.covariance)
    return {
        "object_id": c.object_id,
        "pose": {"x": c.pose.x, "y": c.pose.y, "theta": c.pose.theta},
        "score": c.score,
        "contacts": [
            {"kind": k.kind, **{n: getattr(k, n) for n in _CONTACT if k.HasField(n)}}
            for k in c.contacts
        ],
        "covariance": [cov[0:3], cov[3:6], cov[6:9]] if len(cov) == 9 else None,
        "uncertainty": {
            "semi_axes_mm": list(c.uncertainty.semi_axes_mm),
            "theta_deg": c.uncertainty.theta_deg,
        }
        if len(cov) == 9
        else None,
        "constraints": c.constraints,
        "family": family_dict(c.family) if c.HasField("family") else None,
        **_face_dict(c),
    }


def _face_dict(c: ppb.Candidate) -> JSON:
    """A 3-D part's candidate: its face, the face's probability and the full pose."""
    if not c.HasField("face"):
        return {}
    return {
        "face": c.face,
        "face_probability": c.face_probability,
        "pose3d": {"position": list(c.pose3d.position), "quaternion": list(c.pose3d.quaternion)},
    }


def pose_response_dict(msg: ppb.PoseResponse) -> JSON:
    """A ``PoseResponse`` in the shape of the REST answer."""
    out: JSON = {
        "candidates": [candidate_dict(c) for c in msg.candidates],
        "ambiguous": msg.ambiguous,
        "source": msg.source,
        "complete": msg.complete,
        "determinate": msg.determinate,
        "disambiguation": [advice_dict(a) for a in msg.disambiguation],
        "stats": {n: getattr(msg.stats, n) for n in _STATS},
    }
    if msg.warnings:
        out["warnings"] = list(msg.warnings)
    return out


# ------------------------------------------------------------------- calibration


def _vec3(v: Sequence[float]) -> cpb.Vec3:
    return cpb.Vec3(x=v[0], y=v[1], z=v[2])


def _matrix(m: Sequence[Sequence[float]]) -> cpb.Matrix3:
    return cpb.Matrix3(values=[float(x) for row in m for x in row])


def settings_message(settings: Mapping[str, Any]) -> cpb.CalibrationSettings:
    """The non-sample fields of a calibration body (``samples`` is ignored)."""
    msg = cpb.CalibrationSettings(tip_masses=list(settings.get("tip_masses") or []))
    for name in _SETTINGS:
        if settings.get(name) is not None:
            setattr(msg, name, settings[name])
    return msg


def sample_message(sample: Mapping[str, Any]) -> cpb.Sample:
    msg = cpb.Sample(
        forces=[_vec3(f) for f in sample.get("forces") or []],
        raw_forces=[_vec3(f) for f in sample.get("raw_forces") or []],
        tip_rotations=[_matrix(m) for m in sample.get("tip_rotations") or []],
    )
    if sample.get("hand_rotation") is not None:
        msg.hand_rotation.CopyFrom(_matrix(sample["hand_rotation"]))
    return msg


def calibration_request_message(body: Mapping[str, Any]) -> cpb.CalibrationRequest:
    """A ``POST /v1/calibrations`` body as a ``CalibrationRequest``."""
    return cpb.CalibrationRequest(
        settings=settings_message(body), samples=[sample_message(s) for s in body["samples"]]
    )


def orientation_request_message(body: Mapping[str, Any]) -> cpb.OrientationRequest:
    return cpb.OrientationRequest(
        measured_normals=[_vec3(v) for v in body["measured_normals"]],
        model_normals=[_vec3(v) for v in body["model_normals"]],
    )


def _num(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _opt(msg: Any, name: str) -> float | None:
    return _num(getattr(msg, name)) if msg.HasField(name) else None


def _rows(vectors: Sequence[cpb.Vec3]) -> list[list[float | None]]:
    return [[_num(v.x), _num(v.y), _num(v.z)] for v in vectors]


def calibration_result_dict(msg: cpb.CalibrationResult) -> JSON:
    """A ``CalibrationResult`` in the shape of the REST answer (non-finite numbers: None)."""
    se, obs = msg.standard_errors, msg.observability
    return {
        "corrections": [
            {
                "quaternion": list(c.quaternion),
                "rotation_vector": list(c.rotation_vector),
                "euler_zyx": list(c.euler_zyx),
            }
            for c in msg.corrections
        ],
        "weight": _opt(msg, "weight"),
        "residual_rms": _opt(msg, "residual_rms"),
        "residuals": [_num(r) for r in msg.residuals],
        "standard_errors": {
            "rotation_vector": _rows(se.rotation_vector),
            "weight": _opt(se, "weight"),
            "sigma": _opt(se, "sigma"),
        },
        "converged": msg.converged,
        "iterations": msg.iterations,
        "gauge": msg.gauge,
        "method": msg.method,
        "frame": msg.frame,
        "loss": msg.loss,
        "n_samples": msg.n_samples,
        "observability": {
            "condition": _opt(obs, "condition"),
            "weakest_direction": _rows(obs.weakest_direction),
            "information_ratio": _opt(obs, "information_ratio"),
        },
        "warnings": list(msg.warnings),
    }


def estimate_dict(msg: cpb.CalibrationEstimate) -> JSON:
    """One streamed estimate: ``{result, samples_seen, samples_in_window, final}``."""
    return {
        "result": calibration_result_dict(msg.result),
        "samples_seen": msg.samples_seen,
        "samples_in_window": msg.samples_in_window,
        "final": msg.final,
    }


def orientation_result_dict(msg: cpb.OrientationResult) -> JSON:
    return {
        "quaternion": list(msg.quaternion),
        "rotation_vector": list(msg.rotation_vector),
        "euler_zyx": list(msg.euler_zyx),
        "residuals_rad": list(msg.residuals_rad),
        "rms_rad": msg.rms_rad,
        "converged": msg.converged,
        "iterations": msg.iterations,
    }
