"""Reading a pose answer the way a cell controller should act on it.

>>> best = act_on(answer)          # a candidate, or None: do not act on this grasp
>>> print(summary(answer))         # what the answer says, in a few plain lines

A cell acts when the grasp fixes the pose (``determinate``) and the first candidate is
likely enough; otherwise it follows the answer's ``disambiguation`` advice (sense a
contact, close a joint further, re-grasp) or re-grasps.
"""

from __future__ import annotations

from typing import Any

#: The probability the first candidate needs before :func:`act_on` returns it.
ACT_PROBABILITY = 0.9


def act_on(answer: dict[str, Any], threshold: float = ACT_PROBABILITY) -> dict[str, Any] | None:
    """The candidate to act on, or None: no candidate, the pose is not fixed (a family of
    poses fits the reading), or the best candidate's probability is below ``threshold``."""
    candidates = answer.get("candidates") or []
    if not candidates or not answer.get("determinate"):
        return None
    best: dict[str, Any] = candidates[0]
    return best if best["score"] >= threshold else None


def summary(answer: dict[str, Any], limit: int = 3) -> str:
    """A few plain lines: determinacy, the first ``limit`` candidates, the best advice."""
    candidates = answer.get("candidates") or []
    if not candidates:
        return "no consistent pose: re-grasp"
    lines = [
        f"{len(candidates)} candidate(s); the grasp "
        + ("fixes the pose" if answer.get("determinate") else "does NOT fix the pose")
    ]
    for c in candidates[:limit]:
        p = c["pose"]
        line = (
            f"  p={c['score']:.3f} {c['object_id']} x={p['x']:.4f} y={p['y']:.4f} "
            f"theta={p['theta']:.4f}"
        )
        if c.get("face") is not None:
            pos = ", ".join(f"{v:.4f}" for v in c["pose3d"]["position"])
            line += f" on stable face {c['face']} (prior {c['face_probability']:.2f}) at [{pos}]"
        family = c.get("family")
        if family:
            reach = ", ".join(f"{b['length'] * 1000:.1f} mm" for b in family["branches"])
            line += f" (a family of poses, {c['constraints']} constraint(s), reaching {reach})"
        lines.append(line)
    advice = answer.get("disambiguation") or []
    if advice:
        a = advice[0]
        params = ", ".join(f"{k}={v:g}" for k, v in a["params"].items())
        lines.append(
            f"  to tell them apart: {a['action']}({params}): about "
            f"{a['expected_candidates']:.2f} candidate(s) left"
        )
    return "\n".join(lines)
