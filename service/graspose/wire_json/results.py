"""Responses: solve results, candidates, pose families, advice and simulated grasps."""

from __future__ import annotations

from typing import Any

import numpy as np

from graspose.core.model import Advice, Candidate, Pose3D, PoseFamily, SolveResult
from graspose.core.simulation.grasp import SimulatedGrasp
from graspose.core.solver.covariance import uncertainty_of
from graspose.wire_json.models import contact_to_dict, pose_to_dict, stats_to_dict


def grasp_to_dict(grasp: SimulatedGrasp) -> dict[str, Any]:
    """A simulated grasp in the ``POST /v1/grasps:simulate`` response shape."""
    return {
        "joint_angles": [list(r) for r in grasp.joint_angles],
        "torque_flags": [list(r) for r in grasp.torque_flags],
        "contacts": [contact_to_dict(c) for c in grasp.contacts],
        "link_contacts": [list(r) for r in grasp.link_contacts],
        "palm_contact": grasp.palm_contact,
    }


def candidate_to_dict(c: Candidate) -> dict[str, Any]:
    out: dict[str, Any] = {
        "object_id": c.object_id,
        "pose": pose_to_dict(c.pose),
        "score": c.score,
        "contacts": [contact_to_dict(x) for x in c.contacts],
        "covariance": None,
        "uncertainty": None,
        "constraints": c.constraints,
        "family": None if c.family is None else family_to_dict(c.family),
    }
    if c.face is not None:  # a 3-D part's: its stable face and its full pose
        out["face"] = c.face
        out["face_probability"] = c.face_probability
        out["pose3d"] = None if c.pose3d is None else pose3d_to_dict(c.pose3d)
    if c.covariance is not None:
        out["covariance"] = [list(row) for row in c.covariance]
        u = uncertainty_of(np.array(c.covariance, dtype=float))
        out["uncertainty"] = {"semi_axes_mm": list(u.semi_axes_mm), "theta_deg": u.theta_deg}
    return out


def pose3d_to_dict(p: Pose3D) -> dict[str, list[float]]:
    """``{"position": [x, y, z], "quaternion": [x, y, z, w]}`` (palm frame, ROS order)."""
    return {"position": list(p.position), "quaternion": list(p.quaternion)}


def family_to_dict(family: PoseFamily) -> dict[str, Any]:
    return {
        "branches": [
            {"direction": list(b.direction), "length": b.length, "end": pose_to_dict(b.end)}
            for b in family.branches
        ],
        "samples": [pose_to_dict(p) for p in family.samples],
    }


def advice_to_dict(a: Advice) -> dict[str, Any]:
    return {
        "action": a.action,
        "params": dict(a.params),
        "outcomes": [
            {"label": label, "probability": p, "candidates": list(members)}
            for label, p, members in a.outcomes
        ],
        "expected_candidates": a.expected_candidates,
        "expected_entropy": a.expected_entropy,
    }


def result_to_dict(result: SolveResult) -> dict[str, Any]:
    """A :class:`SolveResult` in the contract's response shape."""
    out: dict[str, Any] = {
        "candidates": [candidate_to_dict(c) for c in result.candidates],
        "ambiguous": result.ambiguous,
        "source": result.source,
        "complete": result.complete,
        "determinate": result.determinate,
        "disambiguation": [advice_to_dict(a) for a in result.disambiguation],
        "stats": stats_to_dict(result.stats),
    }
    if result.warnings:
        out["warnings"] = list(result.warnings)
    return out
