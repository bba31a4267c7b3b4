"""gRPC clients of graspose: :class:`GrpcClient` (sync) and :class:`AsyncGrpcClient`.

The same dictionaries as the REST client in and out (the JSON contract's shapes), carried as
``graspose.v1`` messages.  Unary calls have a deadline (``deadline_s``) bounding every attempt
together and are retried on ``UNAVAILABLE`` with backoff; a stream is not retried.  Errors
raise :class:`GrasposeClientError` with ``code`` (the status name) and ``field`` (from the
``graspose-field`` trailing metadata).  ``transport=`` takes a ready channel (sync:
``grpc.Channel``; async: ``grpc.aio.Channel``), e.g. with interceptors.

``api_key`` (default: the ``GRASPOSE_API_KEY`` environment variable) is sent as ``x-api-key``
metadata on every call; ``tls=True`` (or any of the TLS files) opens a TLS channel, trusting
``ca_file`` (default: the system roots) and presenting ``cert_file``/``key_file`` when the
server asks for a client certificate.
"""

from __future__ import annotations

import asyncio
import os
import time
from collections.abc import AsyncIterable, AsyncIterator, Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import grpc

from graspose_client import convert
from graspose_client._gen import calibration_pb2 as cpb
from graspose_client._gen import poses_pb2 as ppb
from graspose_client.errors import DeadlineExceededError, GrasposeClientError
from graspose_client.retry import Deadline, RetryPolicy

JSON = dict[str, Any]
FIELD_KEY = "graspose-field"
_POSES = "/graspose.v1.PoseService/SolvePoses"
_CALIBRATE = "/graspose.v1.CalibrationService/Calibrate"
_ORIENT = "/graspose.v1.CalibrationService/FitOrientation"
_STREAM = "/graspose.v1.CalibrationService/StreamCalibration"


def channel_options(max_message_bytes: int = 4 << 20) -> list[tuple[str, int]]:
    """Channel arguments matching the server's limits (it tolerates pings every >= 10 s)."""
    return [
        ("grpc.max_receive_message_length", max_message_bytes),
        ("grpc.max_send_message_length", max_message_bytes),
        ("grpc.keepalive_time_ms", 30_000),
        ("grpc.keepalive_timeout_ms", 10_000),
        ("grpc.keepalive_permit_without_calls", 0),
        ("grpc.enable_retries", 0),  # retries are this client's, inside the deadline
    ]


def error_of(exc: grpc.RpcError) -> GrasposeClientError:
    """A failed call's status as a :class:`GrasposeClientError`."""
    code = exc.code() if hasattr(exc, "code") else None
    name = code.name if code is not None else "UNKNOWN"
    details = exc.details() if hasattr(exc, "details") else str(exc)
    field = None
    meta = exc.trailing_metadata() if hasattr(exc, "trailing_metadata") else None
    for key, value in meta or ():
        if key == FIELD_KEY:
            field = value if isinstance(value, str) else value.decode()
    cls = DeadlineExceededError if name == "DEADLINE_EXCEEDED" else GrasposeClientError
    return cls(f"{name}: {details}", code=name, field=field)


def _stream_messages(
    samples: Iterable[Mapping[str, Any]], settings: Mapping[str, Any], every: int, window: int
) -> Iterator[cpb.CalibrationStreamRequest]:
    config = cpb.StreamConfig(
        settings=convert.settings_message(settings), every=every, window=window
    )
    yield cpb.CalibrationStreamRequest(config=config)
    for sample in samples:
        yield cpb.CalibrationStreamRequest(sample=convert.sample_message(sample))


def channel_credentials(
    ca_file: str | None = None, cert_file: str | None = None, key_file: str | None = None
) -> grpc.ChannelCredentials:
    """TLS credentials: trust ``ca_file`` (else the system roots), present a cert if given."""
    if (cert_file is None) != (key_file is None):
        raise ValueError("give both cert_file and key_file, or neither")

    def read(path: str | None) -> bytes | None:
        return None if path is None else Path(path).read_bytes()

    return grpc.ssl_channel_credentials(
        root_certificates=read(ca_file),
        private_key=read(key_file),
        certificate_chain=read(cert_file),
    )


def _metadata(api_key: str | None) -> tuple[tuple[str, str], ...] | None:
    key = api_key if api_key is not None else os.environ.get("GRASPOSE_API_KEY")
    return (("x-api-key", key),) if key else None


class _Base:
    """What both clients share: the channel (made or given), the method stubs, deadlines."""

    #: The module whose channels the client makes: ``grpc`` or ``grpc.aio``.
    _channels: Any = grpc

    def __init__(
        self,
        target: str = "127.0.0.1:50051",
        *,
        deadline_s: float | None = 10.0,
        retry: RetryPolicy | None = None,
        transport: Any = None,
        max_message_bytes: int = 4 << 20,
        api_key: str | None = None,
        tls: bool = False,
        ca_file: str | None = None,
        cert_file: str | None = None,
        key_file: str | None = None,
    ) -> None:
        self.deadline_s = deadline_s
        self.retry = retry or RetryPolicy()
        self.metadata = _metadata(api_key)
        self._own = transport is None
        secure = tls or any(f is not None for f in (ca_file, cert_file, key_file))
        creds = channel_credentials(ca_file, cert_file, key_file) if secure else None
        options = channel_options(max_message_bytes)
        self.channel: Any = transport or (
            self._channels.insecure_channel(target, options=options)
            if creds is None
            else self._channels.secure_channel(target, creds, options=options)
        )
        ch = self.channel
        self._poses = ch.unary_unary(
            _POSES, ppb.PoseRequest.SerializeToString, ppb.PoseResponse.FromString
        )
        self._calibrate = ch.unary_unary(
            _CALIBRATE, cpb.CalibrationRequest.SerializeToString, cpb.CalibrationResult.FromString
        )
        self._orient = ch.unary_unary(
            _ORIENT, cpb.OrientationRequest.SerializeToString, cpb.OrientationResult.FromString
        )
        self._stream = ch.stream_stream(
            _STREAM,
            cpb.CalibrationStreamRequest.SerializeToString,
            cpb.CalibrationEstimate.FromString,
        )

    def _deadline(self, deadline_s: float | None) -> Deadline:
        return Deadline(self.deadline_s if deadline_s is None else deadline_s)

    @staticmethod
    def _timeout(deadline: Deadline) -> float | None:
        left = deadline.remaining()
        if left is not None and left <= 0:
            raise DeadlineExceededError("the deadline passed", code="DEADLINE_EXCEEDED")
        return left


class GrpcClient(_Base):
    """Synchronous gRPC client; a context manager (closes the channel it made)."""

    def __enter__(self) -> GrpcClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._own:
            self.channel.close()

    def _unary(self, method: Callable[..., Any], request: Any, deadline_s: float | None) -> Any:
        deadline = self._deadline(deadline_s)
        attempt = 0
        while True:
            attempt += 1
            try:
                return method(request, timeout=self._timeout(deadline), metadata=self.metadata)
            except grpc.RpcError as exc:
                err = error_of(exc)
                wait = self.retry.delay(attempt)
                if not (err.retryable and attempt < self.retry.attempts and deadline.allows(wait)):
                    raise err from None
                time.sleep(wait)

    def poses(self, body: Mapping[str, Any], deadline_s: float | None = None) -> JSON:
        """``SolvePoses``: the answer of ``POST /v1/poses`` to the same body."""
        msg = self._unary(self._poses, convert.pose_request_message(body), deadline_s)
        return convert.pose_response_dict(msg)

    def calibrate(self, body: Mapping[str, Any], deadline_s: float | None = None) -> JSON:
        msg = self._unary(self._calibrate, convert.calibration_request_message(body), deadline_s)
        return convert.calibration_result_dict(msg)

    def orient(self, body: Mapping[str, Any], deadline_s: float | None = None) -> JSON:
        msg = self._unary(self._orient, convert.orientation_request_message(body), deadline_s)
        return convert.orientation_result_dict(msg)

    def stream_calibration(
        self,
        samples: Iterable[Mapping[str, Any]],
        settings: Mapping[str, Any] | None = None,
        *,
        every: int = 0,
        window: int = 0,
        deadline_s: float | None = None,
    ) -> Iterator[JSON]:
        """Send samples as they come; yield an estimate every ``every`` samples, then the final.

        Each estimate is ``{result, samples_seen, samples_in_window, final}`` with ``result``
        in the ``POST /v1/calibrations`` answer's shape.  Stopping the iteration early cancels
        the call.  ``deadline_s`` bounds the whole stream (``None`` here: no deadline, not the
        client's default: streams are long).
        """
        call = self._stream(
            _stream_messages(samples, settings or {}, every, window),
            timeout=deadline_s,
            metadata=self.metadata,
        )
        try:
            for msg in call:
                yield convert.estimate_dict(msg)
        except grpc.RpcError as exc:
            raise error_of(exc) from None
        finally:
            call.cancel()


class AsyncGrpcClient(_Base):
    """Asynchronous gRPC client (``grpc.aio``); ``async with`` or ``await close()``."""

    _channels = grpc.aio

    async def __aenter__(self) -> AsyncGrpcClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def close(self) -> None:
        if self._own:
            await self.channel.close()

    async def _unary(
        self, method: Callable[..., Any], request: Any, deadline_s: float | None
    ) -> Any:
        deadline = self._deadline(deadline_s)
        attempt = 0
        while True:
            attempt += 1
            try:
                return await method(
                    request, timeout=self._timeout(deadline), metadata=self.metadata
                )
            except grpc.RpcError as exc:
                err = error_of(exc)
                wait = self.retry.delay(attempt)
                if not (err.retryable and attempt < self.retry.attempts and deadline.allows(wait)):
                    raise err from None
                await asyncio.sleep(wait)

    async def poses(self, body: Mapping[str, Any], deadline_s: float | None = None) -> JSON:
        msg = await self._unary(self._poses, convert.pose_request_message(body), deadline_s)
        return convert.pose_response_dict(msg)

    async def calibrate(self, body: Mapping[str, Any], deadline_s: float | None = None) -> JSON:
        request = convert.calibration_request_message(body)
        return convert.calibration_result_dict(
            await self._unary(self._calibrate, request, deadline_s)
        )

    async def orient(self, body: Mapping[str, Any], deadline_s: float | None = None) -> JSON:
        request = convert.orientation_request_message(body)
        return convert.orientation_result_dict(await self._unary(self._orient, request, deadline_s))

    async def stream_calibration(
        self,
        samples: Iterable[Mapping[str, Any]] | AsyncIterable[Mapping[str, Any]],
        settings: Mapping[str, Any] | None = None,
        *,
        every: int = 0,
        window: int = 0,
        deadline_s: float | None = None,
    ) -> AsyncIterator[JSON]:
        """As :meth:`GrpcClient.stream_calibration`; ``samples`` may be an async iterable."""

        async def messages() -> AsyncIterator[cpb.CalibrationStreamRequest]:
            config = cpb.StreamConfig(
                settings=convert.settings_message(settings or {}), every=every, window=window
            )
            yield cpb.CalibrationStreamRequest(config=config)
            if isinstance(samples, AsyncIterable):
                async for s in samples:
                    yield cpb.CalibrationStreamRequest(sample=convert.sample_message(s))
            else:
                for s in samples:
                    yield cpb.CalibrationStreamRequest(sample=convert.sample_message(s))

        call = self._stream(messages(), timeout=deadline_s, metadata=self.metadata)
        try:
            async for msg in call:
                yield convert.estimate_dict(msg)
        except grpc.RpcError as exc:
            raise error_of(exc) from None
        finally:
            call.cancel()
