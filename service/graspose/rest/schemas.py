"""Pydantic schemas of the REST API: they document the wire contract (docs/service.md).

They are kept apart from the domain types and validate nothing: a route hands its JSON body
to :mod:`graspose.wire_json` and the domain types, where every rule is checked once for
every interface.  Their limits, choices, id pattern and defaults are read from the domain
(:mod:`graspose.core.model`), so ``openapi.yaml`` states the rules the parser applies:
extra fields are refused, numbers must be finite, and numbers, booleans and strings are
not coerced into one another.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, RootModel

from graspose.core.calibration.fit import MAX_ITERATIONS, MAX_SAMPLES, MAX_TIPS
from graspose.core.calibration.orientation import MAX_FACES
from graspose.core.model import (
    MAX_FINGERS,
    MAX_LINKS_PER_FINGER,
    MAX_NAME_LENGTH,
    MAX_OBJECT_VERTICES,
    OPTION_BOUNDS,
    RESOURCE_ID,
    ClosingStrategy,
    Disambiguation,
    FaceSet,
    SolveMode,
    SolveOptions,
)
from graspose.core.solid.mesh import (
    DEFAULT_MIN_FACE_PROBABILITY,
    MAX_MESH_BYTES,
    MAX_MESH_TRIANGLES,
)
from graspose.wire_json import MAX_OBJECTS

ResourceId = Annotated[
    str,
    Field(
        pattern=f"^{RESOURCE_ID.pattern}$",
        description="Letters, digits and . _ : - (1-128 characters, a letter or digit first)",
    ),
]
Point = Annotated[list[float], Field(min_length=2, max_length=2, description="[x, y] in metres")]
Flag = bool | None


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)


# ----------------------------------------------------------------------- models


class PalmSchema(Strict):
    """The palm's contact face start -> end (inner normal: its left normal) and its depth."""

    start: Point
    end: Point
    width: float = Field(gt=0, description="Depth of the palm body behind the face (m)")


class LinkSchema(Strict):
    length: float = Field(gt=0, description="Joint-to-joint length (m)")
    width: float = Field(gt=0, description="Depth of the link body behind its face (m)")


class FingerSchema(Strict):
    """A planar serial finger; link i points along base_angle + flex * (q_1 + ... + q_i)."""

    name: str = Field(default="", max_length=MAX_NAME_LENGTH)
    base: Point
    base_angle: float = Field(description="rad")
    flex: Literal[1, -1] = Field(description="+1 or -1: the sense in which increasing q curls")
    links: list[LinkSchema] = Field(min_length=1, max_length=MAX_LINKS_PER_FINGER)
    joint_limits: list[Point] = Field(
        min_length=1, max_length=MAX_LINKS_PER_FINGER, description="[[lo, hi]] per joint (rad)"
    )


Closing = ClosingStrategy


class HandSchema(Strict):
    """A planar hand: palm and fingers, in the palm frame."""

    palm: PalmSchema
    fingers: list[FingerSchema] = Field(min_length=1, max_length=MAX_FINGERS)
    closing: Closing = Field(
        default="sequential",
        description="How the hand's controller closes it: sequential (joint by joint, "
        "move-until-contact, the part stands still) or simultaneous (every joint at once "
        "under a torque limit; the part may slide)",
    )
    grasp_height: float | None = Field(
        default=None,
        gt=0,
        description="How high above the table the hand's plane grasps a 3-D part (m); "
        "absent: each stable face's middle, unless the request gives grasp_height",
    )


class ObjectSchema(Strict):
    """A simple counter-clockwise polygon in the object's own frame."""

    id: ResourceId = "object"
    vertices: list[Point] = Field(min_length=3, max_length=MAX_OBJECT_VERTICES)


class PolygonBodySchema(Strict):
    """A planar part: a simple counter-clockwise polygon (the id comes from the path)."""

    id: ResourceId | None = Field(default=None, description="If given, must equal the path id")
    vertices: list[Point] = Field(min_length=3, max_length=MAX_OBJECT_VERTICES)


class MeshFileSchema(Strict):
    """A mesh file in base64: STL (binary or ASCII), OBJ or PLY, watertight."""

    format: Literal["stl", "obj", "ply"]
    data: str = Field(
        description=f"The file's bytes in base64 (at most {MAX_MESH_BYTES} bytes decoded, "
        f"{MAX_MESH_TRIANGLES} triangles)"
    )
    unit: Literal["m", "cm", "mm", "in"] = Field(
        default="m", description="What one unit of the file's coordinates is"
    )


class SectionOptionsSchema(Strict):
    """How a stable face's slice at the grasp plane becomes the planar part."""

    loops: Literal["refuse", "outer"] = Field(
        default="refuse", description="A slice with holes: refuse it, or take its outer loop"
    )
    convex: bool = Field(
        default=False, description="Take the slice's convex hull (pieces and holes included)"
    )


class MeshObjectSchema(Strict):
    """A 3-D part: its mesh; the service finds its stable faces and slices each at the grasp
    plane (one planar problem per face)."""

    id: ResourceId = "object"
    mesh: MeshFileSchema
    mesh_hash: str | None = Field(
        default=None, description="If given, must be the SHA-256 (hex) of the decoded data"
    )
    min_face_probability: float = Field(
        default=DEFAULT_MIN_FACE_PROBABILITY,
        ge=0,
        lt=1,
        description="Stable faces less probable than this are not solved",
    )
    section: SectionOptionsSchema | None = None


class MeshBodySchema(MeshObjectSchema):
    """A 3-D part's ``PUT /v1/objects/{id}`` body (the id comes from the path)."""

    id: ResourceId | None = Field(  # type: ignore[assignment]
        default=None, description="If given, must equal the path id"
    )


class ObjectBodySchema(RootModel[PolygonBodySchema | MeshBodySchema]):
    """``PUT /v1/objects/{id}`` body: a polygon or a 3-D part (the id comes from the path)."""


class PoseSchema(Strict):
    """A point p of the object frame lands at R(theta) p + (x, y) in the palm frame."""

    x: float
    y: float
    theta: float = Field(description="rad")


Vec3 = Annotated[list[float], Field(min_length=3, max_length=3, description="[x, y, z]")]
Matrix3 = Annotated[list[Vec3], Field(min_length=3, max_length=3, description="3x3, row-major")]


class GaussianPriorSchema(Strict):
    """A Gaussian belief about the pre-grasp pose."""

    kind: Literal["gaussian"] = "gaussian"
    mean: PoseSchema
    covariance: Matrix3 = Field(
        description="Of (x, y, theta) (m^2, m rad, rad^2), symmetric positive definite"
    )


class BoxPriorSchema(Strict):
    """A uniform belief about the pre-grasp pose: low <= (x, y, theta) <= high."""

    kind: Literal["box"] = "box"
    low: PoseSchema
    high: PoseSchema


_DEFAULT = SolveOptions()


def _bounded(name: str, description: str = "") -> Any:
    """A numeric option's field: its default and its bounds from the domain."""
    lo, hi, unit = OPTION_BOUNDS[name]
    said = f"{description} ({unit})" if unit else description
    return Field(default=getattr(_DEFAULT, name), ge=lo, le=hi, description=said or None)


class OptionsSchema(Strict):
    joint_noise: float = _bounded("joint_noise", "Declared sigma")
    mode: SolveMode = Field(
        default=_DEFAULT.mode,
        description="memory: this exact reading's answer if one was given before (by any "
        "replica on the store), else searched and kept; exact: always searched, nothing kept; "
        "precomputed / interpolate: from a loaded object-space memory (approximate)",
    )
    max_candidates: int = _bounded("max_candidates")
    deadline_ms: float = _bounded("deadline_ms", "Search budget")
    max_nodes: int = _bounded("max_nodes")
    faces: FaceSet = _DEFAULT.faces
    closing: Closing | None = Field(
        default=None, description="Overrides the hand's closing strategy for this request"
    )
    prior: GaussianPriorSchema | BoxPriorSchema | None = Field(
        default=None,
        description="What is known of the pre-grasp pose: weighs the candidates' "
        "probabilities (for simultaneous closing widened by how far parts slide)",
    )
    family_samples: int = _bounded("family_samples", "Poses to sample along each family (0: none)")
    disambiguation: Disambiguation = Field(
        default=_DEFAULT.disambiguation,
        description="Advice for an ambiguous answer: sensing (contact sensors, closing a joint "
        "further), regrasp (also simulated re-grasps: tens of ms more), auto (re-grasps only "
        "when no sensing is more likely than not to leave fewer candidates) or none",
    )


# ---------------------------------------------------------------------- requests


class PoseRequestSchema(Strict):
    """``POST /v1/poses``: a hand (or ``hand_id``), objects (or ``object_ids``) and the reading."""

    hand: HandSchema | None = None
    hand_id: ResourceId | None = None
    objects: list[ObjectSchema | MeshObjectSchema] | None = Field(
        default=None, max_length=MAX_OBJECTS
    )
    object_ids: list[ResourceId] | None = Field(default=None, max_length=MAX_OBJECTS)
    joint_angles: list[list[float]] = Field(
        max_length=MAX_FINGERS, description="joint_angles[f][j] (rad)"
    )
    torque_flags: list[list[Flag]] = Field(
        max_length=MAX_FINGERS,
        description="true: stopped by the object; false: at its upper limit; null: unknown",
    )
    link_contacts: list[list[Flag]] | None = Field(default=None, max_length=MAX_FINGERS)
    palm_contact: bool | None = None
    grasp_height: float | None = Field(
        default=None,
        gt=0,
        description="3-D parts: the grasp plane's height above the table (m); absent: the "
        "hand's grasp_height, else each stable face's middle",
    )
    options: OptionsSchema | None = None


MaybeFloat = float | None


class CalibrationSampleSchema(Strict):
    """One static pose: per tip, the force the object applies to it (N).

    ``forces`` in each tip's nominal world frame, or ``raw_forces`` in the tip frame plus the
    nominal ``tip_rotations`` (tip to world).  ``hand_rotation``: the arm's hand-to-world
    rotation (required for ``frame: "hand"``).
    """

    forces: list[Vec3] | None = Field(default=None, min_length=1, max_length=MAX_TIPS)
    raw_forces: list[Vec3] | None = Field(default=None, min_length=1, max_length=MAX_TIPS)
    tip_rotations: list[Matrix3] | None = Field(default=None, min_length=1, max_length=MAX_TIPS)
    hand_rotation: Matrix3 | None = None


class CalibrationRequestSchema(Strict):
    """``POST /v1/calibrations``: a batch of samples (docs/calibration.md)."""

    samples: list[CalibrationSampleSchema] = Field(min_length=1, max_length=MAX_SAMPLES)
    weight: float | None = Field(default=None, description="Object weight (N); null: estimated")
    method: Literal["lm", "linear", "iterated"] = "lm"
    frame: Literal["world", "hand"] = "world"
    loss: Literal["linear", "soft_l1", "huber"] = "linear"
    loss_scale: float | None = Field(default=None, description="Robust loss scale (N)")
    tip_masses: list[float] | None = Field(default=None, max_length=MAX_TIPS, description="kg")
    max_iterations: int | None = Field(default=None, ge=1, le=MAX_ITERATIONS)


class OrientationRequestSchema(Strict):
    """``POST /v1/orientations``: measured (world) and model (object) normals of K >= 3 faces."""

    measured_normals: list[Vec3] = Field(min_length=3, max_length=MAX_FACES)
    model_normals: list[Vec3] = Field(min_length=3, max_length=MAX_FACES)


class SimulateRequestSchema(Strict):
    """``POST /v1/grasps:simulate``: close the hand on the object placed at ``pose``."""

    hand: HandSchema | None = None
    hand_id: ResourceId | None = None
    object: ObjectSchema | MeshObjectSchema | None = None
    object_id: ResourceId | None = None
    pose: PoseSchema
    face: int | None = Field(
        default=None, ge=0, description="A 3-D part's stable face to rest on (default 0)"
    )
    grasp_height: float | None = Field(
        default=None, gt=0, description="A 3-D part: the grasp plane's height (m)"
    )


# --------------------------------------------------------------------- responses


class ContactSchema(BaseModel):
    """One contact: a vertex on a hand face, or a hand body point on an object edge."""

    kind: Literal["vertex_on_link", "vertex_on_palm", "link_point_on_edge", "palm_point_on_edge"]
    vertex: int | None = None
    finger: int | None = None
    link: int | None = None
    face: str | None = None
    end: str | None = None
    edge: int | None = None


class UncertaintySchema(BaseModel):
    """The covariance's 1-sigma sizes."""

    semi_axes_mm: list[float] = Field(
        min_length=2, max_length=2, description="Translation ellipse semi-axes, major first (mm)"
    )
    theta_deg: float = Field(description="Standard deviation of theta (degrees)")


class FamilyBranchSchema(BaseModel):
    """One curve of poses leaving the candidate that the reading cannot tell from it."""

    direction: list[float] = Field(
        min_length=3, max_length=3, description="Unit tangent (x, y, theta x hand size)"
    )
    length: float = Field(description="How far it reaches (m, in the same measure)")
    end: PoseSchema


class FamilySchema(BaseModel):
    branches: list[FamilyBranchSchema]
    samples: list[PoseSchema] = Field(description="Poses along it (options.family_samples)")


class OutcomeSchema(BaseModel):
    label: str
    probability: float
    candidates: list[int] = Field(description="Indices of the candidates predicting it")


class AdviceSchema(BaseModel):
    """One thing the hand could sense or do, and how well it splits the candidates."""

    action: Literal[
        "sense_link_contact", "sense_palm_contact", "close_joint_further", "regrasp_rotated"
    ]
    params: dict[str, float]
    outcomes: list[OutcomeSchema]
    expected_candidates: float
    expected_entropy: float = Field(description="bits")


class Pose3DSchema(BaseModel):
    """A 3-D part's pose in the palm frame, the grasp plane z = 0 and z up from the table
    (docs/conventions.md: it maps onto geometry_msgs/Pose)."""

    position: Vec3 = Field(description="Where the mesh's origin lands, [x, y, z] (m)")
    quaternion: Annotated[list[float], Field(min_length=4, max_length=4)] = Field(
        description="The mesh frame's orientation, [x, y, z, w] (scalar last, w >= 0)"
    )


class CandidateSchema(BaseModel):
    object_id: str
    pose: PoseSchema
    score: float = Field(
        description="Posterior probability among every verified candidate of the request"
    )
    contacts: list[ContactSchema]
    covariance: Matrix3 | None = Field(
        default=None,
        description="Covariance of (x, y, theta) at the declared joint noise (m^2, m rad, "
        "rad^2), row-major; null when the contacts do not fix the pose",
    )
    uncertainty: UncertaintySchema | None = None
    constraints: int = Field(
        default=3, description="Independent contact constraints (3: the pose is fixed)"
    )
    family: FamilySchema | None = Field(
        default=None, description="The poses the grasp cannot tell from this one (null: none)"
    )
    face: int | None = Field(
        default=None,
        description="3-D parts only: the stable face the part rests on (its index in GET "
        "/v1/objects/{id}'s stable_faces); pose is then the pose of that face's slice",
    )
    face_probability: float | None = Field(
        default=None, description="3-D parts only: that face's prior probability"
    )
    pose3d: Pose3DSchema | None = Field(
        default=None, description="3-D parts only: the part's full pose in the palm frame"
    )


class StatsSchema(BaseModel):
    """The paper's interpretation-tree statistics (its tables 3.1-3.8)."""

    expanded_nodes: int
    expanded_paths: int = 0
    generated_poses: int
    verified_poses: int
    full_tree_paths: float
    solve_ms: float
    hypotheses: int = 0


class PoseResponseSchema(BaseModel):
    candidates: list[CandidateSchema] = Field(description="Every consistent pose, best first")
    ambiguous: bool
    source: Literal["solver", "memory"] = Field(
        description="memory: this exact reading's answer given before (kept by this replica, "
        "or re-solved from the store's entry)"
    )
    complete: bool = Field(description="false when a budget or the deadline cut the search")
    determinate: bool = Field(
        default=False,
        description="true when the grasp fixes the pose: no candidate lies in a family",
    )
    disambiguation: list[AdviceSchema] = Field(
        default_factory=list, description="When ambiguous: what would tell them apart, best first"
    )
    stats: StatsSchema
    warnings: list[str] | None = None


class SimulateResponseSchema(BaseModel):
    joint_angles: list[list[float]]
    torque_flags: list[list[bool]]
    contacts: list[ContactSchema]
    link_contacts: list[list[bool]]
    palm_contact: bool


class CorrectionSchema(BaseModel):
    """One tip's correction, nominal to true world frame."""

    quaternion: list[float] = Field(description="[x, y, z, w], scalar last, w >= 0")
    rotation_vector: list[float] = Field(description="rad")
    euler_zyx: list[float] = Field(description="[yaw, pitch, roll] (rad), intrinsic Z-Y'-X''")


class StandardErrorsSchema(BaseModel):
    rotation_vector: list[list[MaybeFloat]]
    weight: MaybeFloat = None
    sigma: MaybeFloat = None


class ObservabilitySchema(BaseModel):
    condition: MaybeFloat = None
    weakest_direction: list[list[float]]
    information_ratio: MaybeFloat = Field(default=None, description="null: infinite (no noise)")


class CalibrationResponseSchema(BaseModel):
    """Per-tip corrections, weight, residuals, uncertainty and observability (null: non-finite)."""

    corrections: list[CorrectionSchema]
    weight: MaybeFloat
    residual_rms: MaybeFloat
    residuals: list[MaybeFloat]
    standard_errors: StandardErrorsSchema
    converged: bool
    iterations: int
    gauge: str = Field(description="How the unobservable common rotation was fixed")
    method: str
    frame: str
    loss: str
    n_samples: int
    observability: ObservabilitySchema
    warnings: list[str]


class OrientationResponseSchema(BaseModel):
    quaternion: list[float]
    rotation_vector: list[float]
    euler_zyx: list[float]
    residuals_rad: list[float]
    rms_rad: float
    converged: bool
    iterations: int


class RegisteredHandSchema(HandSchema):
    id: str
    fingerprint: str = Field(description="sha256 of the canonical hand model: its memory namespace")


class RegisteredPolygonSchema(BaseModel):
    id: str
    vertices: list[Point]
    fingerprint: str


class SliceSchema(BaseModel):
    height: float = Field(description="Of the grasp plane above the table (m)")
    vertices: list[Point] | None = Field(
        description="The slice in the face's section frame; null when it cannot be made"
    )
    error: str | None = Field(default=None, description="Why the slice cannot be made")


class StableFaceSchema(BaseModel):
    """One way the part rests on the table."""

    index: int
    probability: float = Field(description="Of coming to rest so (trimesh's estimate)")
    top: float = Field(description="How high the part stands on this face (m)")
    equivalent: int = Field(description="Resting poses a symmetry of the part makes this one")
    rest_from_mesh: list[list[float]] = Field(
        description="4 x 4, row-major: a mesh point to the rest frame (z up from the table)"
    )
    section: SliceSchema = Field(description="The slice at half the part's height there")


class RegisteredMeshFileSchema(BaseModel):
    format: str
    unit: str
    bytes: int


class RegisteredMeshSchema(BaseModel):
    id: str
    mesh: RegisteredMeshFileSchema
    mesh_hash: str = Field(description="SHA-256 (hex) of the mesh file")
    min_face_probability: float
    section: SectionOptionsSchema
    stable_faces: list[StableFaceSchema]
    fingerprint: str


RegisteredObjectSchema = RegisteredPolygonSchema | RegisteredMeshSchema


class MemoryClearedSchema(BaseModel):
    namespace: str
    removed_keys: int


class HealthSchema(BaseModel):
    status: str
    detail: dict[str, str | bool] | None = None


class ValidationItemSchema(BaseModel):
    field: str
    message: str
    type: str


class ProblemSchema(BaseModel):
    """RFC 9457 problem details, plus ``field`` and ``errors``."""

    type: str
    title: str
    status: int
    detail: str
    instance: str | None = None
    field: str | None = Field(default=None, description="The failing field, dotted path")
    errors: list[ValidationItemSchema] | None = None
