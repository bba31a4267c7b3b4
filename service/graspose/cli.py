"""The ``graspose`` command line: solve, simulate, render, bench, serve, calib.

``graspose solve FILE`` reads one ``POST /v1/poses`` body (or JSON Lines of
them; ``-`` is standard input) and prints one response per line in the
contract's shape, exactly as the REST API would answer with the solver.
"""

from __future__ import annotations

import argparse
import base64
import importlib
import json
import re
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import graspose
from graspose.core.errors import GrasposeError, GraspSimulationError, InvalidInputError
from graspose.core.geometry.frames import pose3d_of
from graspose.core.model import (
    ObjectModel,
    Pose,
    check_dimension,
    check_finite,
    with_skipped_faces,
)
from graspose.core.simulation.grasp import simulate_grasp
from graspose.core.solid.section import check_height, face_height, face_section
from graspose.core.solver.search import solve
from graspose.wire_json import (
    contact_to_dict,
    hand_from_dict,
    hand_to_dict,
    loads_strict,
    mesh_part_from_dict,
    mesh_part_to_dict,
    object_from_dict,
    object_to_dict,
    parse_pose_request,
    pose3d_to_dict,
    pose_to_dict,
    result_to_dict,
)
from memory_store.object_space_file import read_memory_file


def _read_text(path: str) -> str:
    if path == "-":
        return sys.stdin.read()
    return Path(path).read_text(encoding="utf-8")


def iter_requests(text: str) -> Iterator[tuple[int, Any]]:
    """One JSON document, or JSON Lines: yields ``(line_number, parsed_or_exception)``."""
    stripped = text.strip()
    if not stripped:
        return
    try:
        yield 1, loads_strict(stripped)
        return
    except ValueError as exc:
        whole_error = exc
    parsed: list[tuple[int, Any]] = []
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            parsed.append((number, loads_strict(line)))
        except ValueError as exc:
            parsed.append((number, exc))
    if all(isinstance(item, Exception) for _, item in parsed):
        # no line is a document: one pretty-printed document whose own error says most
        yield 1, whole_error
        return
    yield from parsed


def error_dict(exc: Exception, line: int | None = None) -> dict[str, Any]:
    """A problem document (RFC 9457 fields) for a failed request line."""
    out: dict[str, Any] = {"type": "about:blank", "status": 422, "title": "Invalid request"}
    if isinstance(exc, InvalidInputError):
        out.update(detail=str(exc), field=exc.field)
    elif isinstance(exc, ValueError) and not isinstance(exc, GrasposeError):
        out.update(status=400, title="Malformed JSON", detail=str(exc))
    else:
        out.update(detail=str(exc))
    if line is not None:
        out["line"] = line
    return out


def solve_request(data: Any, memory_file: str | None = None) -> dict[str, Any]:
    """Validate one request body and answer it (the contract's response).

    ``exact`` and ``memory`` are answered by the search (the CLI keeps no memory between
    runs); ``precomputed`` and ``interpolate`` need an object-space memory file.
    """
    request = parse_pose_request(data)
    mode = request.options.mode
    if mode in ("precomputed", "interpolate"):
        if memory_file is None:
            raise InvalidInputError(
                "options.mode", "needs an object-space memory: graspose solve --memory FILE", mode
            )
        from graspose.core.memory.answer import precomputed_answer
        from graspose.core.memory.interpolation import build_interpolation, interpolate_answer

        memory = _load_memory(memory_file, read_memory_file)
        args = (request.hand, request.objects, request.reading, request.options)
        if mode == "precomputed":
            return result_to_dict(precomputed_answer(memory, *args))
        return result_to_dict(interpolate_answer(build_interpolation(memory), *args))
    result = solve(request.hand, request.objects, request.reading, request.options)
    return result_to_dict(with_skipped_faces(result, request))


_MEMORIES: dict[str, Any] = {}


def _load_memory(path: str, loader: Any) -> Any:
    if path not in _MEMORIES:
        _MEMORIES[path] = loader(path)
    return _MEMORIES[path]


def cmd_solve(args: argparse.Namespace) -> int:
    failed = 0
    for line, data in iter_requests(_read_text(args.file)):
        if isinstance(data, Exception):
            print(json.dumps({"error": error_dict(data, line)}))
            failed += 1
            continue
        try:
            out = solve_request(data, args.memory)
        except GrasposeError as exc:
            print(json.dumps({"error": error_dict(exc, line)}))
            failed += 1
            continue
        if args.summary:
            print("\n".join(summary_lines(out)))
        else:
            print(json.dumps(out, indent=args.indent or None))
    return 1 if failed else 0


def summary_lines(answer: dict[str, Any]) -> list[str]:
    """The answer in plain lines: whether the grasp fixes the pose, each candidate with its
    probability (and family), and the advice."""
    cands = answer["candidates"]
    if not cands:
        return ["no consistent pose"]
    fixed = "fixes the pose" if answer["determinate"] else "does NOT fix the pose"
    out = [f"{len(cands)} candidate(s), {answer['source']}; the grasp {fixed}"]
    for i, c in enumerate(cands):
        p = c["pose"]
        line = (
            f"  [{i}] p={c['score']:.3f} {c['object_id']} x={p['x']:.5f} y={p['y']:.5f} "
            f"theta={p['theta']:.4f} constraints={c['constraints']}"
        )
        if c.get("face") is not None:
            pos, q = c["pose3d"]["position"], c["pose3d"]["quaternion"]
            line += (
                f" face={c['face']} (p={c['face_probability']:.3f}) position="
                f"[{pos[0]:.5f}, {pos[1]:.5f}, {pos[2]:.5f}] quaternion="
                f"[{q[0]:.4f}, {q[1]:.4f}, {q[2]:.4f}, {q[3]:.4f}]"
            )
        if c["family"]:
            line += " family: " + "; ".join(
                f"{b['length'] * 1000:.1f} mm to x={b['end']['x']:.5f} y={b['end']['y']:.5f} "
                f"theta={b['end']['theta']:.4f}"
                for b in c["family"]["branches"]
            )
        out.append(line)
    for a in answer["disambiguation"][:3]:
        params = ", ".join(f"{k}={v:g}" for k, v in a["params"].items())
        out.append(
            f"  advice: {a['action']}({params}) leaves {a['expected_candidates']:.2f} "
            f"candidate(s), {a['expected_entropy']:.2f} bits"
        )
    return out


def _load_json_file(path: str, what: str) -> Any:
    try:
        return loads_strict(_read_text(path))
    except (OSError, ValueError) as exc:
        raise InvalidInputError(what, f"cannot read {path}: {exc}") from exc


#: File name endings of mesh files (a 3-D part), and the format each names.
MESH_SUFFIXES = {".stl": "stl", ".obj": "obj", ".ply": "ply"}


def _load_part(args: argparse.Namespace) -> tuple[ObjectModel, dict[str, Any]]:
    """``--object``: the planar part to simulate and the object's wire form for the request
    (a mesh file: a 3-D part, simulated on the slice of its stable face ``--face``)."""
    fmt = MESH_SUFFIXES.get(Path(args.object).suffix.lower())
    if fmt is None:
        for name in ("face", "grasp_height", "unit"):
            if getattr(args, name) is not None:
                flag = "--" + name.replace("_", "-")
                raise InvalidInputError(flag, "applies to a mesh file (.stl, .obj, .ply) only")
        obj = object_from_dict(_load_json_file(args.object, "--object"), "object")
        return obj, object_to_dict(obj)
    try:
        data = Path(args.object).read_bytes()
    except OSError as exc:
        raise InvalidInputError("--object", f"cannot read {args.object}: {exc}") from exc
    part_id = re.sub(r"[^A-Za-z0-9._:-]", "-", Path(args.object).stem) or "part"
    part = mesh_part_from_dict(
        {
            "id": part_id if part_id[0].isalnum() else "part-" + part_id,
            "mesh": {
                "format": fmt,
                "data": base64.b64encode(data).decode("ascii"),
                "unit": args.unit or "m",
            },
        },
        "--object",
    )
    face = 0 if args.face is None else args.face
    if not 0 <= face < len(part.faces):
        raise InvalidInputError(
            "--face", f"must be a stable face of {part.id}: 0 to {len(part.faces) - 1}", face
        )
    height = None
    if args.grasp_height is not None:
        height = check_dimension(args.grasp_height, "--grasp-height")
    resting = part.faces[face]
    check_height(part, resting, face_height(part, resting, height), "--grasp-height")
    return face_section(part, face, height, "--grasp-height"), mesh_part_to_dict(part)


def cmd_simulate(args: argparse.Namespace) -> int:
    hand = hand_from_dict(_load_json_file(args.hand, "--hand"))
    obj, wire_object = _load_part(args)
    x, y, theta = (check_finite(v, "--pose") for v in args.pose)
    pose = Pose(x, y, theta)
    if args.engine == "mujoco":
        return _simulate_mujoco(args, hand, obj, pose, wire_object)
    for name in ("friction", "torque"):
        if getattr(args, name) is not None:
            raise InvalidInputError(f"--{name}", "applies to --engine mujoco only")
    try:
        grasp = simulate_grasp(hand, obj, pose)
    except GraspSimulationError as exc:
        print(
            json.dumps({"error": {"status": 422, "title": "Cannot simulate", "detail": str(exc)}})
        )
        return 1
    angles = [list(r) for r in grasp.joint_angles]
    if args.noise > 0:
        import numpy as np

        rng = np.random.default_rng(args.seed)
        angles = []
        for finger, row in zip(hand.fingers, grasp.joint_angles, strict=True):
            noisy = []
            for (lo, hi), q in zip(finger.joint_limits, row, strict=True):
                value = q + float(rng.normal(0.0, args.noise))
                noisy.append(min(max(value, lo - 3 * args.noise), hi + 3 * args.noise))
            angles.append(noisy)
    body: dict[str, Any] = {
        "hand": hand_to_dict(hand),
        "objects": [wire_object],
        "joint_angles": angles,
        "torque_flags": [list(r) for r in grasp.torque_flags],
        "options": {"joint_noise": args.noise},
    }
    if args.grasp_height is not None:
        body["grasp_height"] = args.grasp_height
    if args.contact_sensing:
        body["link_contacts"] = [list(r) for r in grasp.link_contacts]
        body["palm_contact"] = grasp.palm_contact
    if args.truth:
        truth = {
            "object_id": wire_object["id"],
            "pose": pose_to_dict(pose),
            "contacts": [contact_to_dict(c) for c in grasp.contacts],
        }
        Path(args.truth).write_text(json.dumps(_on_face(truth, obj), indent=2) + "\n")
    print(json.dumps(body, indent=args.indent or None))
    return 0


def _on_face(truth: dict[str, Any], obj: ObjectModel) -> dict[str, Any]:
    """A truth file's entry for a 3-D part: its face and full pose beside the slice's pose."""
    if obj.section is None:
        return truth
    pose = Pose(truth["pose"]["x"], truth["pose"]["y"], truth["pose"]["theta"])
    return {
        **truth,
        "object_id": obj.section.part_id,
        "face": obj.section.face,
        "pose3d": pose3d_to_dict(pose3d_of(pose, obj.section)),
    }


def _simulate_mujoco(
    args: argparse.Namespace, hand: Any, obj: ObjectModel, pose: Pose, wire_object: dict[str, Any]
) -> int:
    """``simulate --engine mujoco``: close every joint at once in the physics engine."""
    from graspose.physics.mujoco_grasp import simulate_physics_grasp

    friction = 0.5 if args.friction is None else check_finite(args.friction, "--friction")
    torque = [0.2] if args.torque is None else [check_finite(t, "--torque") for t in args.torque]
    try:
        grasp = simulate_physics_grasp(
            hand,
            obj,
            pose,
            friction=friction,
            torque=torque,
            joint_noise=args.noise,
            seed=args.seed,
        )
    except GraspSimulationError as exc:
        print(
            json.dumps({"error": {"status": 422, "title": "Cannot simulate", "detail": str(exc)}})
        )
        return 1
    body = {**grasp.request, "objects": [wire_object]}
    if args.grasp_height is not None:
        body["grasp_height"] = args.grasp_height
    if args.contact_sensing:
        body["link_contacts"], body["palm_contact"] = grasp.contact_flags()
    if args.truth:
        truth = _on_face(grasp.truth_dict(), obj)
        Path(args.truth).write_text(json.dumps(truth, indent=2) + "\n")
    print(json.dumps(body, indent=args.indent or None))
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    from graspose.core.model import section_id
    from graspose.core.solid.mesh import MeshPart
    from graspose.render import (
        answer_candidates,
        best_contacts,
        describe_answer,
        face_label,
        render_answer_png,
        render_part_png,
        render_svg,
    )
    from graspose.wire_json import ParsedModels

    def refuse(flag: str, detail: str) -> int:
        error = {"status": 422, "title": "Cannot render", "detail": detail, "field": flag}
        print(json.dumps({"error": error}), file=sys.stderr)
        return 1

    data = _load_json_file(args.file, "file")
    models = ParsedModels()  # the request's 3-D parts, loaded once, for --3d
    request = parse_pose_request(data, models=models)
    if args.candidate is not None and not args.three_d:
        return refuse("--candidate", "--candidate chooses the candidate --3d draws; give --3d")
    if args.three_d and not any(o.section is not None for o in request.objects):
        return refuse(
            "--3d",
            "--3d draws a 3-D part (a mesh object) in a candidate's pose; this request's "
            "objects are all planar",
        )
    if args.response:
        response = _load_json_file(args.response, "--response")
    else:
        response = solve_request(data)
    try:
        every = answer_candidates(response, request.objects)
    except ValueError as exc:
        raise InvalidInputError("--response", str(exc)) from None
    solid = [k for k, (obj, _) in enumerate(every) if obj.section is not None]
    if args.three_d:  # the candidate to draw in 3-D, checked before anything is written
        if not solid:
            return refuse("--3d", "--3d: the answer has no candidate on a 3-D part to draw")
        chosen = solid[0] if args.candidate is None else args.candidate
        if chosen not in solid:
            listed_solid = ", ".join(map(str, solid[:10])) + (", ..." if len(solid) > 10 else "")
            return refuse(
                "--candidate",
                f"--3d --candidate {chosen}: not a candidate on a 3-D part (those are "
                f"{listed_solid})",
            )
    drawn = every[: args.max]
    cands = [(obj, c.pose) for obj, c in drawn]
    scores = [c.score for _, c in drawn]
    faces = [c.face for _, c in drawn]
    truth = None
    true_face = None
    if args.truth:
        t = _load_json_file(args.truth, "--truth")
        tp = t["pose"]
        oid = str(t.get("object_id", request.objects[0].id))
        true_face = t.get("face")
        by_id = {o.id: o for o in request.objects}
        # a 3-D part's truth names the part and its face (the slice's id may be given too)
        wanted = oid if true_face is None or oid in by_id else section_id(oid, int(true_face))
        if wanted not in by_id:
            raise InvalidInputError("--truth", "names no part of the request", wanted)
        truth = (by_id[wanted], Pose(tp["x"], tp["y"], tp["theta"]))
    listed = response.get("candidates", [])
    title = args.title or describe_answer(
        [str(c["object_id"]) for c in listed],
        bool(response.get("determinate")),
        [c.get("face") for c in listed],
    )
    if not args.title and len(drawn) < len(listed):
        title += f"; the best {len(drawn)} drawn"
    points, kinds = best_contacts(request.hand, request.reading.joint_angles, cands, response)
    svg = render_svg(
        request.hand,
        request.reading.joint_angles,
        cands,
        scores=scores,
        true_pose=truth,
        contacts_points=points,
        contact_kinds=kinds,
        title=title,
        faces=faces,
        true_face=true_face,
    )
    out = Path(args.out) if args.out else None
    if out is None:
        sys.stdout.write(svg)
    else:
        out.write_text(svg, encoding="utf-8")
        print(f"wrote {out}", file=sys.stderr)
    if args.png:  # a panel per stable face when the candidates lie on several
        render_answer_png(
            request.hand,
            request.reading.joint_angles,
            cands,
            args.png,
            scores=scores,
            true_pose=truth,
            contacts_points=points,
            contact_kinds=kinds,
            title=title,
            faces=faces,
            true_face=true_face,
        )
        print(f"wrote {args.png}", file=sys.stderr)
    if args.three_d:
        obj, candidate = every[chosen]
        section = obj.section
        assert section is not None
        part = next(
            (
                p
                for i, raw in enumerate(data.get("objects") or [])
                if isinstance(p := models.object(raw, f"objects[{i}]"), MeshPart)
                and p.mesh_hash == section.mesh_hash
            ),
            None,
        )
        if part is None:  # a registered part (object_ids): the CLI has no registry
            return refuse("--3d", f"--3d needs the mesh of {section.part_id!r} in the request")
        true_section = None if truth is None else truth[0].section
        on_part = true_section is not None and true_section.mesh_hash == part.mesh_hash
        true_3d = truth if on_part else None
        label = f"{part.id} {face_label(chosen, candidate)}"
        render_part_png(
            request.hand,
            request.reading.joint_angles,
            part,
            obj,
            candidate.pose,
            args.three_d,
            true_pose=true_3d,
            label=label,
            title=args.title or f"{label}: the part in the candidate's pose",
        )
        print(f"wrote {args.three_d}", file=sys.stderr)
    return 0


def bench_module(name: str) -> Any:
    """``graspose_bench.<name>``, or exit saying which extra the benchmarks need."""
    try:
        return importlib.import_module(f"graspose_bench.{name}")
    except ModuleNotFoundError as exc:
        sys.exit(
            f"graspose: the benchmarks are the graspose-bench distribution, in the repository's "
            f"bench/ folder: pip install -e bench ({exc.name} is missing)"
        )


def cmd_experiments_solver(args: argparse.Namespace) -> int:
    """``graspose experiments solver``: the paper's chapter-3 cases, side by side."""
    experiments = bench_module("paper_solver")
    result = experiments.run(quick=args.quick, out_dir=Path(args.out), seed=args.seed)
    print(experiments.markdown(result))
    print(f"wrote {Path(args.out) / 'paper_solver.json'} and paper_solver.md")
    return 0


def cmd_bench_solver(args: argparse.Namespace) -> int:
    bench_module("solver").run(quick=args.quick, out_dir=Path(args.out), seed=args.seed)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="graspose", description="Pose determination of a grasped object (after Siegel 1991)."
    )
    parser.add_argument(
        "--version",
        action="version",
        version=f"graspose {graspose.__version__} (solver {graspose.SOLVER_VERSION})",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser(
        "solve", help="answer POST /v1/poses bodies from a file (JSON or JSON Lines)"
    )
    p.add_argument("file", help="request file, or - for standard input")
    p.add_argument(
        "--indent",
        type=int,
        default=0,
        help="indent the JSON by this many spaces (breaks JSON Lines)",
    )
    p.add_argument("--memory", help="object-space memory file for mode precomputed/interpolate")
    p.add_argument(
        "--summary",
        action="store_true",
        help="plain lines instead of JSON: determinacy, probabilities, families, advice",
    )
    p.set_defaults(func=cmd_solve)

    p = sub.add_parser("simulate", help="simulate a grasp: hand + object + pose -> request body")
    p.add_argument("--hand", required=True, help="hand model JSON file")
    p.add_argument(
        "--object",
        required=True,
        help="object model JSON file (a polygon), or a mesh file (.stl, .obj, .ply: a 3-D "
        "part, grasped on one of its stable faces)",
    )
    p.add_argument(
        "--pose",
        required=True,
        nargs=3,
        type=float,
        metavar=("X", "Y", "THETA"),
        help="the object's true pose in the palm frame: x and y in metres, theta in radians "
        "(a 3-D part: the pose of its face's slice)",
    )
    p.add_argument(
        "--face",
        type=int,
        help="a mesh: the stable face it rests on (default 0, the most probable; the order "
        "of GET /v1/objects/{id}'s stable_faces)",
    )
    p.add_argument(
        "--grasp-height",
        type=float,
        help="a mesh: the grasp plane's height above the table (m; default: the hand's "
        "grasp_height, else half the part's height on that face)",
    )
    p.add_argument("--unit", help="a mesh: the file's unit, m (default), cm, mm or in")
    p.add_argument("--noise", type=float, default=0.0, help="joint noise sigma (rad) to add")
    p.add_argument("--seed", type=int, default=0, help="seed of the added joint noise")
    p.add_argument("--contact-sensing", action="store_true", help="add link/palm contact flags")
    p.add_argument("--truth", help="also write the true pose and contacts to this file")
    p.add_argument("--indent", type=int, default=2, help="indent the JSON by this many spaces")
    p.add_argument(
        "--engine",
        choices=("kinematic", "mujoco"),
        default="kinematic",
        help="kinematic: move-until-contact, the part stays put (closing sequential); "
        "mujoco: every joint at once under a torque limit, the part slides (closing "
        "simultaneous; needs graspose[physics]). --pose is then the start pose",
    )
    p.add_argument("--friction", type=float, help="mujoco: hand-part friction (default 0.5)")
    p.add_argument(
        "--torque",
        type=float,
        nargs="+",
        metavar="NM",
        help="mujoco: torque limit (N m), one for every joint or one per joint, fingers in "
        "order (default 0.2)",
    )
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("render", help="SVG (and PNG) of a request's hand and its candidates")
    p.add_argument("file", help="request JSON file")
    p.add_argument("--response", help="draw these candidates instead of solving")
    p.add_argument(
        "--truth", help="truth JSON ({object_id, pose}; a 3-D part's adds face) to draw too"
    )
    p.add_argument("--out", help="SVG file (default: standard output)")
    p.add_argument(
        "--png",
        help="also write a PNG here (a panel per stable face when the candidates of 3-D "
        "parts lie on several)",
    )
    p.add_argument("--max", type=int, default=8, help="draw at most this many candidates")
    p.add_argument(
        "--title",
        help="the picture's title (default: the parts, how many candidates, on how many "
        "stable faces, and whether the grasp fixes the pose)",
    )
    p.add_argument(
        "--3d",
        dest="three_d",
        metavar="PNG",
        help="also write a PNG of a 3-D part (mesh object) in a candidate's pose, in 3-D, "
        "against the hand's plane and the table",
    )
    p.add_argument(
        "--candidate",
        type=int,
        metavar="K",
        help="--3d: draw candidate K (default: the first on a 3-D part)",
    )
    p.set_defaults(func=cmd_render)

    bench = sub.add_parser("bench", help="benchmarks (print figures and write them to files)")
    bench_sub = bench.add_subparsers(dest="bench_command", required=True, metavar="WHAT")
    p = bench_sub.add_parser("solver", help="the paper's tables 3.1-3.8, timing and recall")
    p.add_argument("--quick", action="store_true", help="small counts (CI smoke run)")
    p.add_argument("--out", default="bench/results", help="results folder")
    p.add_argument("--seed", type=int, default=2026, help="random seed (default: %(default)s)")
    p.set_defaults(func=cmd_bench_solver)

    from graspose.calib_cli import add_calib_commands, add_calib_experiments
    from graspose.memory_cli import add_memory_commands
    from graspose.serve_cli import add_service_commands

    add_service_commands(sub, bench_sub)
    add_calib_commands(sub)
    experiments = add_memory_commands(sub)
    add_calib_experiments(experiments)
    p = experiments.add_parser(
        "solver", help="chapter 3: simulations 1-8 (tables 3.1-3.8), the Utah-MIT trials"
    )
    p.add_argument("--out", default="bench/results", help="results folder (default: %(default)s)")
    p.add_argument("--quick", action="store_true", help="3 grasps a case (a smoke run)")
    p.add_argument("--seed", type=int, default=2026, help="random seed (default: %(default)s)")
    p.set_defaults(func=cmd_experiments_solver)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:  # a bare ``graspose``: what it can do, not an error
        parser.print_help()
        return 0
    try:
        code: int = args.func(args)
    except GrasposeError as exc:
        print(json.dumps({"error": error_dict(exc)}), file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0
    return code


if __name__ == "__main__":
    sys.exit(main())


__all__ = ["build_parser", "error_dict", "iter_requests", "main"]
