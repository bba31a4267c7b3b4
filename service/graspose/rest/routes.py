"""The routes: thin adapters over :class:`graspose.app.service.PoseService`.

A route reads its JSON body as a plain object (:data:`~graspose.rest.jsonio.JsonBody`) and
hands it to the service, which parses it with the domain rules every interface shares.
``POST /v1/poses`` hands the service the bytes instead, with the decoder and encoder to use
(:meth:`~graspose.app.service.PoseService.pose_answer`: a repeated body is answered from
them).  The
pydantic schemas of :mod:`graspose.rest.schemas` document each body (``openapi_extra``) and
each response; they validate nothing.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Path, Request, Response, status
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest
from pydantic import BaseModel

from graspose.core.errors import InvalidInputError
from graspose.core.model import RESOURCE_ID, SolveResult
from graspose.rest.deps import CellDep, MetricsDep, ServiceDep, get_cell
from graspose.rest.jsonio import (
    MESH_MEDIA_TYPES,
    CompactJSONResponse,
    JsonBody,
    ObjectBody,
    compact_json,
    json_object,
)
from graspose.rest.problems import PROBLEM_JSON
from graspose.rest.schemas import (
    CalibrationRequestSchema,
    CalibrationResponseSchema,
    HandSchema,
    HealthSchema,
    MemoryClearedSchema,
    ObjectBodySchema,
    OrientationRequestSchema,
    OrientationResponseSchema,
    PoseRequestSchema,
    PoseResponseSchema,
    ProblemSchema,
    RegisteredHandSchema,
    RegisteredObjectSchema,
    SimulateRequestSchema,
    SimulateResponseSchema,
)
from graspose.wire_json import result_to_dict

_ID_PATTERN = f"^{RESOURCE_ID.pattern}$"
IdPath = Annotated[str, Path(pattern=_ID_PATTERN, description="Resource id")]


def _problems(*codes: int) -> dict[int | str, dict[str, Any]]:
    ref = {"$ref": f"#/components/schemas/{ProblemSchema.__name__}"}
    return {
        code: {"description": "Problem (RFC 9457)", "content": {PROBLEM_JSON: {"schema": ref}}}
        for code in codes
    }


_BODY_ERRORS = _problems(400, 413, 415, 422)

#: Every request body's schema by name, for the OpenAPI components (``rest.app``).
REQUEST_SCHEMAS: dict[str, type[BaseModel]] = {}


def _body(schema: type[BaseModel]) -> dict[str, Any]:
    """``openapi_extra`` documenting a route's JSON body by ``schema``."""
    REQUEST_SCHEMAS[schema.__name__] = schema
    ref = {"$ref": f"#/components/schemas/{schema.__name__}"}
    return {"requestBody": {"content": {"application/json": {"schema": ref}}, "required": True}}


def _mesh_upload(extra: dict[str, Any]) -> dict[str, Any]:
    """``extra`` with the mesh file media types a body may also have (``object_body``)."""
    binary = {"schema": {"type": "string", "format": "binary"}}
    extra["requestBody"]["content"].update({media: binary for media in MESH_MEDIA_TYPES})
    params = {
        "format": ("string", "stl, obj or ply (needed with application/octet-stream)"),
        "unit": ("string", "m (default), cm, mm or in"),
        "min_face_probability": ("number", "stable faces less probable are not solved"),
        "loops": ("string", "refuse (default) or outer: a slice with holes"),
        "convex": ("boolean", "take each slice's convex hull"),
    }
    extra["parameters"] = [
        {
            "name": name,
            "in": "query",
            "required": False,
            "schema": {"type": kind},
            "description": f"Mesh file bodies only: {said}",
        }
        for name, (kind, said) in params.items()
    ]
    return extra


#: Health and metrics: open, for probes and scrapers.
router = APIRouter(default_response_class=CompactJSONResponse)
#: The API: every route resolves the caller's cell (401 without a valid key when keys are on).
v1 = APIRouter(
    default_response_class=CompactJSONResponse,
    dependencies=[Depends(get_cell)],
    responses=_problems(401),
)


# ---------------------------------------------------------------------- health


@router.get("/healthz", response_model=HealthSchema, tags=["health"])
async def healthz() -> CompactJSONResponse:
    """Alive: the process answers."""
    return CompactJSONResponse({"status": "ok"})


@router.get(
    "/readyz",
    response_model=HealthSchema,
    responses={503: {"model": HealthSchema, "description": "Not ready: the store does not answer"}},
    tags=["health"],
)
async def readyz(service: ServiceDep) -> CompactJSONResponse:
    """Ready: the store answers (always, for the embedded store)."""
    ok, detail = await service.ready()
    return CompactJSONResponse(
        {"status": "ok" if ok else "unavailable", "detail": detail},
        status_code=200 if ok else status.HTTP_503_SERVICE_UNAVAILABLE,
    )


@router.get(
    "/metrics",
    tags=["health"],
    response_class=Response,
    responses={200: {"content": {CONTENT_TYPE_LATEST: {}}, "description": "Prometheus text"}},
)
async def metrics(metrics: MetricsDep, service: ServiceDep) -> Response:
    """Prometheus metrics of this replica."""
    service.refresh_gauges()
    return Response(generate_latest(metrics.registry), media_type=CONTENT_TYPE_LATEST)


# ----------------------------------------------------------------------- poses


@v1.post(
    "/v1/poses",
    response_model=PoseResponseSchema,
    responses=_problems(400, 404, 413, 415, 422, 503, 504),
    tags=["poses"],
    openapi_extra=_body(PoseRequestSchema),
)
async def post_poses(request: Request, service: ServiceDep, cell: CellDep) -> Response:
    """Every object pose consistent with the hand shape (docs/service.md)."""
    raw = await request.body()
    answer = await service.pose_answer(raw, "json", cell, json_object, _json_answer)
    return Response(answer, media_type=CompactJSONResponse.media_type)


def _json_answer(result: SolveResult) -> bytes:
    return compact_json(result_to_dict(result))


@v1.post(
    "/v1/poses:render",
    response_class=Response,
    responses={
        200: {"content": {"image/svg+xml": {}}, "description": "SVG picture"},
        **_problems(400, 404, 413, 415, 422, 501, 503, 504),
    },
    tags=["poses"],
    openapi_extra=_body(PoseRequestSchema),
)
async def render_poses(body: JsonBody, service: ServiceDep, cell: CellDep) -> Response:
    """The hand and every candidate of the answer to the same body as ``POST /v1/poses``."""
    svg = await service.render(body, cell)
    return Response(svg, media_type="image/svg+xml")


@v1.post(
    "/v1/grasps:simulate",
    response_model=SimulateResponseSchema,
    responses=_problems(400, 404, 413, 415, 422),
    tags=["poses"],
    openapi_extra=_body(SimulateRequestSchema),
)
async def simulate(body: JsonBody, service: ServiceDep, cell: CellDep) -> CompactJSONResponse:
    """Close the hand on the object at ``pose`` (move-until-contact) and report the reading."""
    return CompactJSONResponse(await service.simulate(body, cell))


# ----------------------------------------------------------------- calibration


@v1.post(
    "/v1/calibrations",
    response_model=CalibrationResponseSchema,
    responses=_BODY_ERRORS,
    tags=["calibration"],
    openapi_extra=_body(CalibrationRequestSchema),
)
async def post_calibrations(body: JsonBody, service: ServiceDep) -> CompactJSONResponse:
    """Fingertip force-sensor corrections from a batch of samples (docs/calibration.md)."""
    return CompactJSONResponse(await service.calibrate(body))


@v1.post(
    "/v1/orientations",
    response_model=OrientationResponseSchema,
    responses=_BODY_ERRORS,
    tags=["calibration"],
    openapi_extra=_body(OrientationRequestSchema),
)
async def post_orientations(body: JsonBody, service: ServiceDep) -> CompactJSONResponse:
    """The object-to-world rotation that best fits corrected contact normals."""
    return CompactJSONResponse(await service.orient(body))


# -------------------------------------------------------------------- registry


@v1.put(
    "/v1/hands/{hand_id}",
    response_model=RegisteredHandSchema,
    responses={**_BODY_ERRORS, **_problems(503, 507)},
    tags=["registry"],
    openapi_extra=_body(HandSchema),
)
async def put_hand(
    hand_id: IdPath, body: JsonBody, service: ServiceDep, cell: CellDep
) -> CompactJSONResponse:
    """Register (or replace) a hand model (in the caller's cell)."""
    return CompactJSONResponse(await service.put_hand(hand_id, body, cell))


@v1.get(
    "/v1/hands/{hand_id}",
    response_model=RegisteredHandSchema,
    responses=_problems(404, 422, 503),
    tags=["registry"],
)
async def get_hand(hand_id: IdPath, service: ServiceDep, cell: CellDep) -> CompactJSONResponse:
    return CompactJSONResponse(await service.get_hand(hand_id, cell))


@v1.delete(
    "/v1/hands/{hand_id}",
    status_code=204,
    response_class=Response,
    responses=_problems(404, 422, 503),
    tags=["registry"],
)
async def delete_hand(hand_id: IdPath, service: ServiceDep, cell: CellDep) -> Response:
    await service.delete_resource("hand", hand_id, cell)
    return Response(status_code=204)


@v1.put(
    "/v1/objects/{object_id}",
    response_model=RegisteredObjectSchema,
    responses={**_BODY_ERRORS, **_problems(503, 507)},
    tags=["registry"],
    openapi_extra=_mesh_upload(_body(ObjectBodySchema)),
)
async def put_object(
    object_id: IdPath, body: ObjectBody, service: ServiceDep, cell: CellDep, request: Request
) -> CompactJSONResponse:
    """Register (or replace) an object model (in the caller's cell); its id is the path's.

    A polygon or a 3-D part as JSON, or a mesh file as the whole body (``model/stl``,
    ``model/obj``, ``model/ply`` or ``application/octet-stream`` with ``?format=``), with
    ``?unit=``, ``?min_face_probability=``, ``?loops=`` and ``?convex=``.
    """
    try:
        return CompactJSONResponse(await service.put_object(object_id, body, cell))
    except InvalidInputError as exc:
        if not getattr(request.state, "mesh_upload", False):
            raise
        # a mesh file sent as the body: its fields are the body and the query parameters
        field = _UPLOAD_FIELDS.get(exc.field, exc.field.removeprefix("section."))
        raise InvalidInputError(field, exc.message, exc.value) from None


#: A mesh upload's error fields: where the file and its query parameters went in the body.
_UPLOAD_FIELDS = {"mesh.data": "body", "mesh.format": "format", "mesh.unit": "unit"}


@v1.get(
    "/v1/objects/{object_id}",
    response_model=RegisteredObjectSchema,
    responses=_problems(404, 422, 503),
    tags=["registry"],
)
async def get_object(object_id: IdPath, service: ServiceDep, cell: CellDep) -> CompactJSONResponse:
    return CompactJSONResponse(await service.get_object(object_id, cell))


@v1.delete(
    "/v1/objects/{object_id}",
    status_code=204,
    response_class=Response,
    responses=_problems(404, 422, 503),
    tags=["registry"],
)
async def delete_object(object_id: IdPath, service: ServiceDep, cell: CellDep) -> Response:
    await service.delete_resource("object", object_id, cell)
    return Response(status_code=204)


# ---------------------------------------------------------------------- memory


@v1.get("/v1/memory/stats", tags=["memory"])
async def memory_stats(service: ServiceDep) -> CompactJSONResponse:
    """This replica's memory counters (hits, misses, solver calls...) and the store's figures."""
    return CompactJSONResponse(await service.memory_stats())


@v1.delete(
    "/v1/memory/hands/{hand}",
    response_model=MemoryClearedSchema,
    responses=_problems(404, 422, 503),
    tags=["memory"],
)
async def clear_hand_memory(
    hand: Annotated[str, Path(pattern=_ID_PATTERN, description="A hand fingerprint or a hand id")],
    service: ServiceDep,
    cell: CellDep,
) -> CompactJSONResponse:
    """Forget every stored answer of one hand (its namespace in the caller's cell)."""
    namespace, removed = await service.clear_hand(hand, cell)
    return CompactJSONResponse({"namespace": namespace, "removed_keys": removed})
