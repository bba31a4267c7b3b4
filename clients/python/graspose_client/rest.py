"""REST clients of graspose: :class:`RestClient` (sync) and :class:`AsyncRestClient`.

Bodies and answers are the JSON contract's dictionaries (``openapi.yaml``).  Every call has a
deadline (``deadline_s``, else the client's default) that bounds all its attempts together;
transport failures and 502/503 answers are retried with backoff (honouring ``Retry-After``)
while the deadline allows.  Errors raise :class:`GrasposeClientError` carrying the problem
document and its ``field``.  ``transport=`` takes any httpx transport (tests pass
``httpx.ASGITransport(app)`` or ``httpx.MockTransport``).  ``api_key`` (default: the
``GRASPOSE_API_KEY`` environment variable) is sent as the ``X-API-Key`` header.
"""

from __future__ import annotations

import asyncio
import base64
import os
import time
from pathlib import Path
from typing import Any

import httpx

from graspose_client.errors import DeadlineExceededError, GrasposeClientError
from graspose_client.retry import Deadline, RetryPolicy

JSON = dict[str, Any]
_PROBLEM_PREFIX = "urn:graspose:problem:"


#: File name endings of mesh files and the format each names.
MESH_SUFFIXES = {".stl": "stl", ".obj": "obj", ".ply": "ply"}


def mesh_object(
    object_id: str | None,
    mesh: str | Path | bytes,
    *,
    file_format: str | None = None,
    unit: str = "m",
    min_face_probability: float | None = None,
    loops: str | None = None,
    convex: bool | None = None,
) -> JSON:
    """A 3-D part in the contract's shape (``{"id", "mesh": {"format", "data", "unit"},
    ...}``), for ``put_mesh`` or inline in a pose request's ``objects``.

    ``mesh`` is a path (the format from its ending, unless ``file_format`` says) or the
    file's bytes (then ``file_format`` is required).
    """
    if isinstance(mesh, bytes):
        data = mesh
    else:
        path = Path(mesh)
        data = path.read_bytes()
        file_format = file_format or MESH_SUFFIXES.get(path.suffix.lower())
    if file_format is None:
        raise ValueError(
            "file_format is required for a mesh given as bytes or without .stl/.obj/.ply"
        )
    out: JSON = {
        "mesh": {"format": file_format, "data": base64.b64encode(data).decode(), "unit": unit}
    }
    if object_id is not None:
        out["id"] = object_id
    if min_face_probability is not None:
        out["min_face_probability"] = min_face_probability
    section = {k: v for k, v in (("loops", loops), ("convex", convex)) if v is not None}
    if section:
        out["section"] = section
    return out


def _error_of(response: httpx.Response) -> GrasposeClientError:
    problem: dict[str, Any] | None = None
    try:
        data = response.json()
        if isinstance(data, dict):
            problem = data
    except ValueError:
        pass
    detail = str(problem.get("detail")) if problem else response.text[:200]
    slug = None
    if problem and isinstance(problem.get("type"), str):
        slug = problem["type"].removeprefix(_PROBLEM_PREFIX)
    field = problem.get("field") if problem else None
    cls = DeadlineExceededError if response.status_code == 504 else GrasposeClientError
    return cls(
        f"{response.status_code} {detail}",
        status=response.status_code,
        code=slug,
        field=field if isinstance(field, str) else None,
        problem=problem,
    )


def _retry_after(response: httpx.Response) -> float | None:
    value = response.headers.get("retry-after")
    try:
        return None if value is None else float(value)
    except ValueError:
        return None


def _headers(headers: dict[str, str] | None, api_key: str | None) -> dict[str, str]:
    out = dict(headers or {})
    key = api_key if api_key is not None else os.environ.get("GRASPOSE_API_KEY")
    if key:
        out["X-API-Key"] = key
    return out


class _Base:
    def __init__(self, base_url: str, deadline_s: float | None, retry: RetryPolicy | None) -> None:
        self.base_url = base_url.rstrip("/")
        self.deadline_s = deadline_s
        self.retry = retry or RetryPolicy()

    def _deadline(self, deadline_s: float | None) -> Deadline:
        return Deadline(self.deadline_s if deadline_s is None else deadline_s)

    def _timeout(self, deadline: Deadline) -> httpx.Timeout:
        left = deadline.remaining()
        if left is not None and left <= 0:
            raise DeadlineExceededError("the deadline passed before the call", code="deadline")
        return httpx.Timeout(left)

    def _outcome(
        self, response: httpx.Response | None, exc: Exception | None
    ) -> tuple[JSON | None, GrasposeClientError | None, float | None]:
        """(answer, error if none, Retry-After) of one attempt."""
        if response is not None:
            if response.status_code < 400:
                body: JSON = {} if response.status_code == 204 else response.json()
                return body, None, None
            return None, _error_of(response), _retry_after(response)
        where = _target_of(exc)
        if isinstance(exc, httpx.TimeoutException):
            return None, DeadlineExceededError(f"timed out: {where}: {exc!r}", code="timeout"), None
        err = GrasposeClientError(f"cannot reach {where}: {exc!r}", code="UNAVAILABLE")
        return None, err, None

    def _should_retry(
        self, err: GrasposeClientError, attempt: int, deadline: Deadline, wait: float
    ) -> bool:
        if attempt >= self.retry.attempts or not deadline.allows(wait):
            return False
        return err.retryable or (isinstance(err, DeadlineExceededError) and err.status is None)


def _target_of(exc: Exception | None) -> str:
    """The method and URL a transport error was for (httpx keeps the request on it)."""
    try:
        request = exc.request if isinstance(exc, httpx.RequestError) else None
    except RuntimeError:  # an error raised before a request was built
        request = None
    return "the service" if request is None else f"{request.method} {request.url}"


class RestClient(_Base):
    """Synchronous REST client; use as a context manager or call :meth:`close`."""

    def __init__(
        self,
        base_url: str = "http://127.0.0.1:8080",
        *,
        deadline_s: float | None = 10.0,
        retry: RetryPolicy | None = None,
        transport: httpx.BaseTransport | None = None,
        headers: dict[str, str] | None = None,
        api_key: str | None = None,
    ) -> None:
        super().__init__(base_url, deadline_s, retry)
        self._http = httpx.Client(
            base_url=self.base_url, transport=transport, headers=_headers(headers, api_key)
        )

    def __enter__(self) -> RestClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._http.close()

    def request(
        self, method: str, path: str, body: JSON | None = None, deadline_s: float | None = None
    ) -> JSON:
        """One call with retries inside its deadline; the JSON answer (``{}`` for 204)."""
        deadline = self._deadline(deadline_s)
        attempt = 0
        while True:
            attempt += 1
            response: httpx.Response | None = None
            exc: Exception | None = None
            try:
                response = self._http.request(
                    method, path, json=body, timeout=self._timeout(deadline)
                )
            except httpx.TransportError as e:
                exc = e
            answer, err, retry_after = self._outcome(response, exc)
            if err is None:
                return answer or {}
            wait = self.retry.delay(attempt, retry_after)
            if not self._should_retry(err, attempt, deadline, wait):
                raise err
            time.sleep(wait)

    # the API
    def poses(self, body: JSON, deadline_s: float | None = None) -> JSON:
        """``POST /v1/poses``: every pose consistent with the hand shape, best first."""
        return self.request("POST", "/v1/poses", body, deadline_s)

    def put_hand(self, hand_id: str, hand: JSON) -> JSON:
        return self.request("PUT", f"/v1/hands/{hand_id}", hand)

    def get_hand(self, hand_id: str) -> JSON:
        return self.request("GET", f"/v1/hands/{hand_id}")

    def delete_hand(self, hand_id: str) -> None:
        self.request("DELETE", f"/v1/hands/{hand_id}")

    def put_object(self, object_id: str, vertices: list[list[float]]) -> JSON:
        return self.request("PUT", f"/v1/objects/{object_id}", {"vertices": vertices})

    def put_mesh(self, object_id: str, mesh: str | Path | bytes, **options: Any) -> JSON:
        """Register a 3-D part from a mesh file (a path, or its bytes with ``file_format``);
        ``options`` are :func:`mesh_object`'s. The answer lists its stable faces."""
        return self.request("PUT", f"/v1/objects/{object_id}", mesh_object(None, mesh, **options))

    def get_object(self, object_id: str) -> JSON:
        return self.request("GET", f"/v1/objects/{object_id}")

    def delete_object(self, object_id: str) -> None:
        self.request("DELETE", f"/v1/objects/{object_id}")

    def calibrate(self, body: JSON, deadline_s: float | None = None) -> JSON:
        """``POST /v1/calibrations``: per-tip corrections from a batch of samples."""
        return self.request("POST", "/v1/calibrations", body, deadline_s)

    def orient(self, body: JSON, deadline_s: float | None = None) -> JSON:
        """``POST /v1/orientations``: the object orientation from contact normals."""
        return self.request("POST", "/v1/orientations", body, deadline_s)

    def ready(self) -> bool:
        try:
            self.request("GET", "/readyz")
        except GrasposeClientError:
            return False
        return True


class AsyncRestClient(_Base):
    """Asynchronous REST client (``async with`` or ``await close()``)."""

    def __init__(
        self,
        base_url: str = "http://127.0.0.1:8080",
        *,
        deadline_s: float | None = 10.0,
        retry: RetryPolicy | None = None,
        transport: httpx.AsyncBaseTransport | None = None,
        headers: dict[str, str] | None = None,
        api_key: str | None = None,
    ) -> None:
        super().__init__(base_url, deadline_s, retry)
        self._http = httpx.AsyncClient(
            base_url=self.base_url, transport=transport, headers=_headers(headers, api_key)
        )

    async def __aenter__(self) -> AsyncRestClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def close(self) -> None:
        await self._http.aclose()

    async def request(
        self, method: str, path: str, body: JSON | None = None, deadline_s: float | None = None
    ) -> JSON:
        deadline = self._deadline(deadline_s)
        attempt = 0
        while True:
            attempt += 1
            response: httpx.Response | None = None
            exc: Exception | None = None
            try:
                response = await self._http.request(
                    method, path, json=body, timeout=self._timeout(deadline)
                )
            except httpx.TransportError as e:
                exc = e
            answer, err, retry_after = self._outcome(response, exc)
            if err is None:
                return answer or {}
            wait = self.retry.delay(attempt, retry_after)
            if not self._should_retry(err, attempt, deadline, wait):
                raise err
            await asyncio.sleep(wait)

    async def poses(self, body: JSON, deadline_s: float | None = None) -> JSON:
        return await self.request("POST", "/v1/poses", body, deadline_s)

    async def put_hand(self, hand_id: str, hand: JSON) -> JSON:
        return await self.request("PUT", f"/v1/hands/{hand_id}", hand)

    async def put_object(self, object_id: str, vertices: list[list[float]]) -> JSON:
        return await self.request("PUT", f"/v1/objects/{object_id}", {"vertices": vertices})

    async def put_mesh(self, object_id: str, mesh: str | Path | bytes, **options: Any) -> JSON:
        """:meth:`RestClient.put_mesh`."""
        body = mesh_object(None, mesh, **options)
        return await self.request("PUT", f"/v1/objects/{object_id}", body)

    async def calibrate(self, body: JSON, deadline_s: float | None = None) -> JSON:
        return await self.request("POST", "/v1/calibrations", body, deadline_s)

    async def orient(self, body: JSON, deadline_s: float | None = None) -> JSON:
        return await self.request("POST", "/v1/orientations", body, deadline_s)
