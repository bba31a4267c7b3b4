"""The gRPC servicers: unpack (``convert``), call :class:`PoseService` (as REST does), pack.

Errors are translated once, here, to status codes: invalid input is ``INVALID_ARGUMENT``
with the failing field (in the contract's notation) in the trailing metadata key
``graspose-field`` and at the start of the details; an unknown id is ``NOT_FOUND``; a busy or
broken dependency ``UNAVAILABLE``; a solver past its deadline ``DEADLINE_EXCEEDED``.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass
from typing import Any, NoReturn, TypeVar

import grpc
from google.protobuf.message import DecodeError

from graspose.app.access import Cell, key_from_headers
from graspose.app.errors import (
    AuthenticationError,
    LimitExceededError,
    NotAvailableError,
    RegistryLimitError,
    ServiceUnavailableError,
    SolverTimeoutError,
    UnknownReferenceError,
)
from graspose.app.service import PoseService, StreamEstimate
from graspose.core.errors import GrasposeError, InvalidInputError, UnknownResourceError
from graspose.core.model import SolveResult
from graspose.grpc import convert
from graspose.grpc.gen import calibration_pb2 as cpb
from graspose.grpc.gen import calibration_pb2_grpc as cpb_grpc
from graspose.grpc.gen import poses_pb2 as ppb
from graspose.grpc.gen import poses_pb2_grpc as ppb_grpc
from graspose.wire_json import result_to_dict

log = logging.getLogger("graspose.grpc")

FIELD_KEY = "graspose-field"
#: Time kept back from the call's deadline: the solver checks its deadline between slices of
#: work (up to ~60 ms each), then verifies and packs what it found.  The larger of the two.
DEADLINE_MARGIN_MS = 50.0
DEADLINE_MARGIN_FRACTION = 0.1
#: How long a failed stream keeps reading the client's remaining messages (see :func:`drain`).
DRAIN_LIMIT_S = 1.0

T = TypeVar("T")
Context = Any  # grpc.aio.ServicerContext (grpc ships no type information)
Metadata = tuple[tuple[str, str], ...]


def status_for(exc: BaseException) -> tuple[Any, str, Metadata]:
    """The status code, details and trailing metadata that ``exc`` means."""
    if isinstance(exc, InvalidInputError):
        return grpc.StatusCode.INVALID_ARGUMENT, str(exc), ((FIELD_KEY, exc.field),)
    if isinstance(exc, UnknownResourceError):
        meta = ((FIELD_KEY, exc.field),) if isinstance(exc, UnknownReferenceError) else ()
        return grpc.StatusCode.NOT_FOUND, str(exc), meta
    if isinstance(exc, LimitExceededError):
        return grpc.StatusCode.RESOURCE_EXHAUSTED, str(exc), ((FIELD_KEY, exc.field),)
    if isinstance(exc, AuthenticationError):
        details = f"{exc}: send it as metadata x-api-key (or authorization: Bearer <key>)"
        return grpc.StatusCode.UNAUTHENTICATED, details, ((FIELD_KEY, "x-api-key"),)
    codes = (
        (ServiceUnavailableError, grpc.StatusCode.UNAVAILABLE),
        (SolverTimeoutError, grpc.StatusCode.DEADLINE_EXCEEDED),
        (RegistryLimitError, grpc.StatusCode.RESOURCE_EXHAUSTED),
        (NotAvailableError, grpc.StatusCode.UNIMPLEMENTED),
        (GrasposeError, grpc.StatusCode.FAILED_PRECONDITION),
    )
    for cls, code in codes:
        if isinstance(exc, cls):
            return code, str(exc), ()
    log.error("unhandled error in a gRPC call", exc_info=exc)
    return grpc.StatusCode.INTERNAL, f"an internal error occurred ({type(exc).__name__})", ()


async def abort_for(context: Context, exc: BaseException) -> NoReturn:
    """End a unary call with the status that ``exc`` means."""
    code, details, meta = status_for(exc)
    await context.abort(code, details, trailing_metadata=meta)
    raise AssertionError("unreachable")  # context.abort always raises


async def drain(messages: AsyncIterator[Any], limit_s: float) -> None:
    """Read (and drop) what the client still sends, for at most ``limit_s``.

    Ending a bidirectional call while the client is still writing races, in grpc.aio
    clients, with their writes: the client may then see INTERNAL instead of the status sent
    (grpc/grpc#36066).  A client that half-closes soon gets the real status.
    """

    async def consume() -> None:
        async for _ in messages:
            pass

    with contextlib.suppress(Exception, TimeoutError):
        await asyncio.wait_for(consume(), limit_s)


async def guarded(context: Context, call: Callable[[], Awaitable[T]]) -> T:
    """Run ``call``; translate the application layer's errors to a status."""
    try:
        return await call()
    except Exception as exc:
        if _is_abort(exc):
            raise
        await abort_for(context, exc)


def _is_abort(exc: BaseException) -> bool:
    """``context.abort`` raised it: let it through."""
    return isinstance(exc, grpc.aio.AbortError)


@dataclass(frozen=True)
class Undecodable:
    """A request message that did not parse (invalid UTF-8 in a string, truncated bytes).

    The server's deserializers (:func:`tolerant`) hand it to the servicer instead of failing
    inside grpcio (which answers ``UNKNOWN``), so that it becomes ``INVALID_ARGUMENT``.
    """

    error: str


def tolerant(parse: Callable[[bytes], T]) -> Callable[[bytes], T | Undecodable]:
    """A request deserializer that returns :class:`Undecodable` instead of raising."""

    def deserialize(data: bytes) -> T | Undecodable:
        try:
            return parse(data)
        except DecodeError as exc:
            return Undecodable(str(exc))

    return deserialize


def decoded(message: T | Undecodable, field: str) -> T:
    """``message``, or InvalidInputError naming ``field`` when it did not decode."""
    if isinstance(message, Undecodable):
        raise InvalidInputError(field, f"the message does not decode ({message.error})")
    return message


def cell_of(service: PoseService, context: Context) -> Cell:
    """The caller's robot cell, from its ``x-api-key`` metadata (raises AuthenticationError)."""
    metadata = context.invocation_metadata() or ()
    return service.access.authenticate(key_from_headers((str(k), str(v)) for k, v in metadata))


def cap_deadline(body: dict[str, Any], context: Context) -> None:
    """Let the solver stop (``complete: false``) before the call's own gRPC deadline."""
    remaining = context.time_remaining()
    if remaining is None:
        return
    options = body.setdefault("options", {})
    given = options.get("deadline_ms", 1000.0)
    if not isinstance(given, float | int) or not 1.0 <= given <= 60_000.0:
        return  # invalid: the options' validation names it
    remaining_ms = remaining * 1000.0
    limit = remaining_ms - max(DEADLINE_MARGIN_MS, DEADLINE_MARGIN_FRACTION * remaining_ms)
    if limit < given:
        options["deadline_ms"] = max(1.0, limit)


class PoseServicer(ppb_grpc.PoseServiceServicer):
    def __init__(self, service: PoseService) -> None:
        self.service = service

    async def SolvePoses(  # noqa: N802
        self, request: ppb.PoseRequest, context: Context
    ) -> ppb.PoseResponse:
        async def run() -> ppb.PoseResponse:
            cell = cell_of(self.service, context)
            message = decoded(request, "request")

            def body(_: bytes) -> dict[str, Any]:
                out = convert.pose_request_from_message(message)
                cap_deadline(out, context)
                return out

            raw = message.SerializeToString(deterministic=True)
            answer = await self.service.pose_answer(raw, "protobuf", cell, body, _protobuf_answer)
            return ppb.PoseResponse.FromString(answer)

        return await guarded(context, run)


def _protobuf_answer(result: SolveResult) -> bytes:
    response = convert.pose_response_message(result_to_dict(result))
    return response.SerializeToString(deterministic=True)


def _estimate_message(est: StreamEstimate) -> cpb.CalibrationEstimate:
    return cpb.CalibrationEstimate(
        result=convert.calibration_result_message(est.result),
        samples_seen=est.samples_seen,
        samples_in_window=est.samples_in_window,
        final=est.final,
    )


class CalibrationServicer(cpb_grpc.CalibrationServiceServicer):
    def __init__(self, service: PoseService) -> None:
        self.service = service

    async def Calibrate(  # noqa: N802
        self, request: cpb.CalibrationRequest, context: Context
    ) -> cpb.CalibrationResult:
        async def run() -> dict[str, Any]:
            cell_of(self.service, context)
            body = convert.calibration_request_from_message(decoded(request, "request"))
            return await self.service.calibrate(body)

        data = await guarded(context, run)
        return convert.calibration_result_message(data)

    async def FitOrientation(  # noqa: N802
        self, request: cpb.OrientationRequest, context: Context
    ) -> cpb.OrientationResult:
        async def run() -> dict[str, Any]:
            cell_of(self.service, context)
            body = convert.orientation_request_from_message(decoded(request, "request"))
            return await self.service.orient(body)

        data = await guarded(context, run)
        return convert.orientation_result_message(data)

    async def StreamCalibration(  # noqa: N802
        self, request_iterator: AsyncIterator[cpb.CalibrationStreamRequest], context: Context
    ) -> AsyncIterator[cpb.CalibrationEstimate]:
        messages = aiter(request_iterator)
        try:
            cell_of(self.service, context)
            first = await anext(messages, None)
            if first is not None:
                first = decoded(first, "config")
            if first is None or first.WhichOneof("kind") != "config":
                raise InvalidInputError("config", "the stream must start with a config message")
            config = first.config
            settings = convert.settings_from_message(config.settings)
            async with self.service.calibration_stream(
                settings, config.every, config.window
            ) as stream:
                async for raw in messages:
                    msg = decoded(raw, f"samples[{stream.samples_seen}]")
                    if msg.WhichOneof("kind") != "sample":
                        raise InvalidInputError(
                            f"samples[{stream.samples_seen}]",
                            "only the first message may be a config; send samples",
                        )
                    est = await stream.add(convert.sample_from_message(msg.sample))
                    if est is not None:
                        yield _estimate_message(est)
                yield _estimate_message(await stream.finish())
        except Exception as exc:
            if _is_abort(exc):
                raise
            await drain(messages, DRAIN_LIMIT_S)
            await abort_for(context, exc)
