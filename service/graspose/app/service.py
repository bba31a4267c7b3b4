"""The pose service: memory lookup, single-flight, solver pool, registry, simulation, rendering.

This is the one application layer; REST (and gRPC) are thin adapters over it.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import hashlib
import logging
import re
import time
from collections.abc import AsyncIterator, Awaitable, Callable, Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

from graspose.app.access import AccessPolicy, Cell
from graspose.app.errors import (
    LimitExceededError,
    NotAvailableError,
    ServiceUnavailableError,
    SolverTimeoutError,
    UnknownReferenceError,
)
from graspose.app.memory import (
    LocalAnswers,
    MemoryKey,
    basis_of_entry,
    copy_result,
    entry_from_result,
    hand_fingerprint,
    holds,
    memory_key,
)
from graspose.app.metrics import Metrics
from graspose.app.pool import SolverPool
from graspose.app.registry import Registry
from graspose.app.settings import Settings
from graspose.app.stores import redis_options
from graspose.core.errors import GrasposeError, InvalidInputError, UnknownResourceError
from graspose.core.memory.answer import find_memory, precomputed_answer
from graspose.core.memory.interpolation import (
    InterpolationModel,
    build_interpolation,
    interpolate_answer,
)
from graspose.core.model import (
    Hand,
    PoseRequest,
    SolveResult,
    Triple,
    check_resource_id,
    with_skipped_faces,
)
from graspose.core.simulation.grasp import simulate_grasp
from graspose.core.solid.mesh import MeshPart
from graspose.wire_json import (
    ParsedModels,
    Part,
    accumulator_from_dict,
    add_sample,
    calibrate_dict,
    calibration_result_to_dict,
    fit_orientation_dict,
    grasp_to_dict,
    hand_to_dict,
    mesh_part_to_dict,
    object_to_dict,
    parse_pose_request,
    parse_simulate_request,
    registered_part_to_dict,
)
from memory_store import (
    CircuitBreaker,
    MemoryEntry,
    PoseMemory,
    StoreUnavailableError,
    fingerprint,
)
from memory_store.base import ResourceKind
from memory_store.object_space import load_memory

log = logging.getLogger("graspose.service")

_FINGERPRINT_RE = re.compile(r"^[0-9a-f]{64}$")

ResolveFn = Callable[..., SolveResult]
T = TypeVar("T")
#: A model a request named by id, as the registry gave it: (kind, id, model).
Reference = tuple[ResourceKind, str, "Hand | Part"]

#: A pose request body up to this size may be answered again from its bytes
#: (:meth:`PoseService.pose_answer`); a larger one (a mesh sent inline) is parsed each time:
#: it is not a cell's repeated request, and the bound keeps each request's hashing small.
MAX_REPEAT_BODY_BYTES = 64 * 1024


def _body_key(body: bytes, form: str, cell: Cell) -> bytes:
    """The key of a request body of ``form`` (``json``, ``protobuf``) sent by ``cell`` (each
    name with its length first: no two callers, forms and bodies share one)."""
    digest = hashlib.blake2b(digest_size=32)
    for name in (cell.name.encode("utf-8"), form.encode("ascii")):
        digest.update(b"%d:%s" % (len(name), name))
    digest.update(body)
    return digest.digest()


def _solver_resolve() -> ResolveFn:
    from graspose.core.solver.resolve import resolve

    return resolve


@dataclass
class Counters:
    """Plain counts of this replica (also exported as Prometheus metrics)."""

    hits: int = 0
    misses: int = 0
    stale: int = 0
    corrupt: int = 0
    store_errors: int = 0
    solver_calls: int = 0
    joined_local: int = 0
    joined_remote: int = 0
    writes: int = 0
    #: hits answered from this replica's own recent answers (counted in ``hits`` too)
    local_hits: int = 0


@dataclass(frozen=True)
class _Outcome:
    """What an in-flight solve ended with, for the requests that waited on it."""

    request: PoseRequest
    result: SolveResult | None
    error: BaseException | None = None


@dataclass(frozen=True)
class StreamEstimate:
    """One estimate of a calibration stream: the batch response shape plus the stream's counts."""

    result: dict[str, Any]
    samples_seen: int
    samples_in_window: int
    final: bool


class CalibrationStream:
    """A calibration over a stream of samples, in bounded memory (a sliding window).

    ``add`` answers an estimate every ``every`` samples; ``finish`` the final one (reusing the
    last estimate when no sample came after it).  Each estimate is the batch calibration of the
    samples in the window (warm-started from the previous estimate), so it equals
    ``POST /v1/calibrations`` of those samples to the solver's tolerance.
    """

    def __init__(
        self, settings: Mapping[str, Any], every: int, window: int, max_samples: int = 1_000_000
    ) -> None:
        if "samples" in settings:
            raise InvalidInputError("config.settings.samples", "samples come as stream messages")
        self.every = every
        self.max_samples = max_samples
        self._acc = accumulator_from_dict(settings, window=window)
        self._last: StreamEstimate | None = None

    @property
    def window(self) -> int:
        return self._acc.window

    @property
    def samples_seen(self) -> int:
        return self._acc.n_seen

    async def add(self, sample: Mapping[str, Any]) -> StreamEstimate | None:
        """Validate and keep one sample (errors name ``samples[k]...``, k its running index).

        Raises
        ------
        LimitExceededError
            The stream already had ``max_samples`` samples.
        """
        if self._acc.n_seen >= self.max_samples:
            raise LimitExceededError(
                f"samples[{self._acc.n_seen}]",
                f"a calibration stream may send at most {self.max_samples} samples; "
                "finish this one and open another",
            )
        add_sample(self._acc, sample)
        if self._acc.n_seen % self.every == 0:
            return await self._estimate(final=False)
        return None

    async def finish(self) -> StreamEstimate:
        last = self._last
        if last is not None and last.samples_seen == self._acc.n_seen:
            return dataclasses.replace(last, final=True)
        return await self._estimate(final=True)

    async def _estimate(self, final: bool) -> StreamEstimate:
        result = await asyncio.to_thread(self._acc.estimate)
        est = StreamEstimate(
            calibration_result_to_dict(result), self._acc.n_seen, self._acc.n_samples, final
        )
        self._last = est
        return est


class PoseService:
    """Answers pose requests from the memory or the solver, exactly either way."""

    def __init__(
        self,
        settings: Settings,
        store: PoseMemory,
        pool: SolverPool,
        metrics: Metrics,
        resolve_fn: ResolveFn | None = None,
    ) -> None:
        self.settings = settings
        self.store = store
        self.pool = pool
        self.metrics = metrics
        self.registry = Registry(store, settings.registry_cache_size)
        #: inline hands and parts validated once per distinct content (issue 13)
        self.models = ParsedModels(settings.registry_cache_size)
        keys = settings.api_keys
        self.access = AccessPolicy.from_text(None if keys is None else keys.get_secret_value())
        self.counters = Counters()
        self.local = LocalAnswers(settings.memory_local_answers)
        self._flights: dict[str, asyncio.Future[_Outcome]] = {}
        self._resolve_fn = resolve_fn
        self.active_streams = 0
        options = redis_options(settings)
        self.precomputed = [load_memory(p, options) for p in settings.precomputed_memories]
        #: Interpolation fits, built on first use and kept per memory (by identity).
        self._interpolators: dict[int, InterpolationModel] = {}

    @property
    def resolve_fn(self) -> ResolveFn:
        if self._resolve_fn is None:
            self._resolve_fn = _solver_resolve()
        return self._resolve_fn

    # ----------------------------------------------------------------- parsing

    async def parse_pose_request(self, data: Mapping[str, Any], cell: Cell) -> PoseRequest:
        """Validate a request in the contract's shape, fetching ``hand_id`` / ``object_ids``."""
        req, _ = await self._parse_with_references(data, cell)
        return req

    async def _parse_with_references(
        self, data: Mapping[str, Any], cell: Cell
    ) -> tuple[PoseRequest, tuple[Reference, ...]]:
        """:meth:`parse_pose_request`, and the registered models it named as the registry
        gave them."""
        # Ids are checked for their form before any lookup: a malformed id is invalid input,
        # never an unknown resource (the rest of the body is validated by parse_pose_request).
        hands = await self._registered(data, "hand", "hand_id", self._fetch_hand, cell)
        objects: dict[str, Part] = {}
        ids = data.get("object_ids")
        if isinstance(ids, list):
            for i, oid in enumerate(ids):
                if isinstance(oid, str) and oid not in objects:
                    check_resource_id(oid, f"object_ids[{i}]")
                    objects[oid] = await self._fetch_object(oid, f"object_ids[{i}]", cell)
        req = parse_pose_request(data, hands.__getitem__, objects.__getitem__, self.models)
        references: list[Reference] = [("hand", k, v) for k, v in hands.items()]
        references += [("object", k, v) for k, v in objects.items()]
        return req, tuple(references)

    async def _registered(
        self,
        data: Mapping[str, Any],
        key: str,
        id_key: str,
        fetch: Callable[[str, str, Cell], Awaitable[T]],
        cell: Cell,
    ) -> dict[str, T]:
        """The model registered under ``data[id_key]`` when ``data[key]`` gives none inline,
        by id (the id's form checked first); empty otherwise (the parser then decides)."""
        resource_id = data.get(id_key)
        if not isinstance(resource_id, str) or data.get(key) is not None:
            return {}
        check_resource_id(resource_id, id_key)
        return {resource_id: await fetch(resource_id, id_key, cell)}

    async def _fetch_hand(self, hand_id: str, field: str, cell: Cell) -> Hand:
        try:
            return await self.registry.get_hand(hand_id, cell)
        except UnknownResourceError:
            raise UnknownReferenceError("hand", hand_id, field) from None

    async def _fetch_object(self, object_id: str, field: str, cell: Cell) -> Part:
        try:
            return await self.registry.get_object(object_id, cell)
        except UnknownResourceError:
            raise UnknownReferenceError("object", object_id, field) from None

    # ------------------------------------------------------------------ poses

    async def poses(self, data: Mapping[str, Any], cell: Cell) -> tuple[PoseRequest, SolveResult]:
        req = await self.parse_pose_request(data, cell)
        return req, with_skipped_faces(await self.solve_request(req, cell), req)

    async def pose_answer(
        self,
        body: bytes,
        form: str,
        cell: Cell,
        decode: Callable[[bytes], Mapping[str, Any]],
        encode: Callable[[SolveResult], bytes],
    ) -> bytes:
        """The answer to a pose request sent as ``body`` in ``form`` (``json``, ``protobuf``),
        as ``encode`` writes it; ``decode`` gives the body as the parser reads it.

        A body that this replica answered from its kept answers before gets the bytes it was
        answered with, undecoded, while that answer is kept and every hand and object it
        names by id is still the model it was answered with (the registry is read as for a
        parsed request: a registration may change under an id).  The bytes decide the rest:
        the caller's cell is in the key, the replica's settings are fixed and the solver is
        deterministic.  Counted as a hit of this replica's answers, as the parsed repeat is.
        Only bodies asking for the memory, of at most :data:`MAX_REPEAT_BODY_BYTES`, are tied.
        """
        body_key = None
        if self.settings.memory_enabled and len(body) <= MAX_REPEAT_BODY_BYTES:
            body_key = _body_key(body, form, cell)
            repeated = await self._repeated(body_key, cell)
            if repeated is not None:
                return repeated
        req, references = await self._parse_with_references(decode(body), cell)
        result = with_skipped_faces(await self.solve_request(req, cell), req)
        encoded = encode(result)
        if (
            body_key is not None
            and result.source == "memory"
            and result.complete
            and req.options.mode == "memory"
        ):
            key = memory_key(req, cell)
            self.local.keep_encoded(body_key, key, req.options, encoded, references)
        return encoded

    async def _repeated(self, body_key: bytes, cell: Cell) -> bytes | None:
        """The bytes tied to ``body_key`` (:meth:`pose_answer`), or ``None``."""
        t0 = time.perf_counter()
        tie = self.local.tie(body_key)
        if tie is None:
            return None
        encoded, references = tie
        for kind, resource_id, model in references:
            try:
                if kind == "hand":
                    now: Hand | Part = await self.registry.get_hand(resource_id, cell)
                else:
                    now = await self.registry.get_object(resource_id, cell)
            except Exception:  # the parsed request, next, says what is wrong
                return None
            if now is not model:
                return None
        self._count("hit")
        self.counters.local_hits += 1
        self.metrics.memory_hit_seconds.observe(time.perf_counter() - t0)
        return encoded

    async def solve_request(self, req: PoseRequest, cell: Cell) -> SolveResult:
        """The answer to a validated request, by ``options.mode``.

        ``exact`` searches; ``memory`` answers a hit in the on-demand memory (re-solved
        exactly) or searches and stores; ``precomputed`` and ``interpolate`` answer from a
        loaded object-space memory.  Every answer is verified against the query's hand shape.
        """
        mode = req.options.mode
        if mode in ("precomputed", "interpolate"):
            return await self._object_space_answer(req)
        if mode == "exact" or not self.settings.memory_enabled:
            return await self._run_solver(req)
        key = memory_key(req, cell)
        t0 = time.perf_counter()
        kept = self.local.get(key, req.options)
        if kept is not None:
            self._count("hit")
            self.counters.local_hits += 1
            self.metrics.memory_hit_seconds.observe(time.perf_counter() - t0)
            return kept
        result = await self._lookup(req, key, count=True)
        if result is None:
            result = await self._miss(req, key)
        self.local.put(key, req.options, result)
        return result

    async def _object_space_answer(self, req: PoseRequest) -> SolveResult:
        memory = find_memory(self.precomputed, req.hand)
        if memory is None:
            raise InvalidInputError(
                "options.mode", "no precomputed memory is loaded for this hand", req.options.mode
            )
        args = (req.hand, req.objects, req.reading, req.options)
        if req.options.mode == "precomputed":
            return await asyncio.to_thread(precomputed_answer, memory, *args)
        model = self._interpolators.get(id(memory))
        if model is None:
            model = await asyncio.to_thread(build_interpolation, memory)
            self._interpolators[id(memory)] = model
        return await asyncio.to_thread(interpolate_answer, model, *args)

    def resolve_entry(self, req: PoseRequest, entries: list[tuple[str, Triple]]) -> SolveResult:
        """Re-solve stored triples for the request's joint angles, verify and rank them.

        It costs milliseconds to hundreds of them (the ranking traces pose families), so
        the service calls it off the event loop (:meth:`_resolve_off_loop`)."""
        result = self.resolve_fn(req.hand, req.objects, req.reading, req.options, entries)
        result.source = "memory"
        return result

    async def _resolve_off_loop(
        self, req: PoseRequest, entries: list[tuple[str, Triple]]
    ) -> SolveResult:
        """:meth:`resolve_entry` in a thread: health checks and other requests go on."""
        return await asyncio.to_thread(self.resolve_entry, req, entries)

    async def _lookup(self, req: PoseRequest, key: MemoryKey, count: bool) -> SolveResult | None:
        t0 = time.perf_counter()
        try:
            found = await self.store.get_entries(key.namespace, (key.key,), key.context)
        except StoreUnavailableError:
            if count:
                self._count("error")
            return None
        if found.corrupt:
            # Never trusted: recompute, and the miss path rewrites it.
            self._count("corrupt", found.corrupt)
            return None
        result = None
        if found.entries:
            result = await self._resolve_stored(req, found.entries[0][1])
        if count:
            if result is not None:
                self._count("hit")
                self.metrics.memory_hit_seconds.observe(time.perf_counter() - t0)
            else:
                self._count("stale" if found.entries else "miss")
        return result

    async def _resolve_stored(self, req: PoseRequest, entry: MemoryEntry) -> SolveResult | None:
        """The stored answer re-solved for ``req``, or ``None`` when it may not answer it."""
        try:
            stored = basis_of_entry(entry)
            result = await self._resolve_off_loop(req, stored.triples())
        except Exception:  # a foreign entry must never fail the request
            log.warning("ignoring a stored entry that does not re-solve", exc_info=True)
            self._count("corrupt")
            return None
        if not entry.complete or not holds(stored, result):
            return None  # not what this reading's solve stored: solve
        return result

    def _count(self, what: str, n: int = 1) -> None:
        c = self.counters
        if what == "hit":
            c.hits += n
        elif what == "miss":
            c.misses += n
        elif what == "stale":
            c.stale += n
        elif what == "corrupt":
            c.corrupt += n
        elif what == "error":
            c.store_errors += n
        self.metrics.memory_lookups.labels(what).inc(n)

    async def _miss(self, req: PoseRequest, key: MemoryKey) -> SolveResult:
        flight_key = key.key
        running = self._flights.get(flight_key)
        if running is not None:
            self.counters.joined_local += 1
            self.metrics.singleflight.labels("local").inc()
            outcome = await asyncio.shield(running)
            return await self._adopt(req, key, outcome)
        fut: asyncio.Future[_Outcome] = asyncio.get_running_loop().create_future()
        self._flights[flight_key] = fut
        try:
            result = await self._lead(req, key)
        except BaseException as exc:
            fut.set_result(_Outcome(req, None, exc))
            raise
        else:
            fut.set_result(_Outcome(req, result))
            return result
        finally:
            del self._flights[flight_key]

    async def _adopt(self, req: PoseRequest, key: MemoryKey, outcome: _Outcome) -> SolveResult:
        """Answer from another request's in-flight solve of the same key."""
        if outcome.result is None:
            if isinstance(outcome.error, GrasposeError):
                raise outcome.error
            return await self._lead(req, key)
        if outcome.request.options == req.options:
            # the same question: the key is the exact reading's (a prior, the family samples
            # or the advice asked for, which the key leaves out, would rank it differently:
            # those re-solve below)
            return copy_result(outcome.result)
        stored = outcome.result.basis
        if outcome.result.complete and stored is not None:
            try:
                result = await self._resolve_off_loop(req, stored.triples())
            except Exception:
                log.warning("re-solving an in-flight answer failed", exc_info=True)
            else:
                if holds(stored, result):
                    return result
        return await self._lead(req, key)

    async def _lead(self, req: PoseRequest, key: MemoryKey) -> SolveResult:
        """Solve once across replicas: take the key's lock, or wait for whoever holds it."""
        ns, k0 = key.namespace, key.key
        s = self.settings
        ttl_ms = int(req.options.deadline_ms + s.deadline_margin_ms + s.lock_wait_margin_ms)
        token: str | None
        try:
            token = await self.store.acquire_lock(ns, k0, ttl_ms)
        except StoreUnavailableError:
            token = ""  # no store: solve without the lock
        if token is None:
            self.counters.joined_remote += 1
            self.metrics.singleflight.labels("remote").inc()
            waited = await self._await_remote(req, key)
            if waited is not None:
                return waited
            try:  # the holder is gone (or stored nothing): solve, under the lock if we can
                token = await self.store.acquire_lock(ns, k0, ttl_ms) or ""
            except StoreUnavailableError:
                token = ""
        try:
            result = await self._run_solver(req)
            entry = entry_from_result(key, result)
            if entry is not None:
                try:
                    await self.store.put_entry(ns, (key.key,), entry)
                    self.counters.writes += 1
                    self.metrics.memory_writes.inc()
                except StoreUnavailableError:
                    pass
            return result
        finally:
            if token:
                with contextlib.suppress(StoreUnavailableError):
                    await self.store.release_lock(ns, k0, token)

    async def _await_remote(self, req: PoseRequest, key: MemoryKey) -> SolveResult | None:
        """Poll for another replica's answer, for a bounded time; ``None``: solve yourself."""
        s = self.settings
        loop = asyncio.get_running_loop()
        give_up = loop.time() + (req.options.deadline_ms + s.lock_wait_margin_ms) / 1000.0
        interval = s.lock_poll_ms / 1000.0
        while loop.time() < give_up:
            await asyncio.sleep(interval)
            interval = min(interval * 1.5, 0.05)
            result = await self._lookup(req, key, count=False)
            if result is not None:
                return result
            try:
                held = await self.store.lock_held(key.namespace, key.key)
            except StoreUnavailableError:
                return None
            if not held:
                return await self._lookup(req, key, count=False)
        return None

    async def _run_solver(self, req: PoseRequest) -> SolveResult:
        self.counters.solver_calls += 1
        self.metrics.solver_calls.inc()
        try:
            result, seconds = await self.pool.solve(req.hand, req.objects, req.reading, req.options)
        except SolverTimeoutError:
            self.metrics.solver_timeouts.inc()
            raise
        self.metrics.solver_seconds.observe(seconds)
        result.source = "solver"
        return result

    # ------------------------------------------------------------- simulation

    async def simulate(self, data: Mapping[str, Any], cell: Cell) -> dict[str, Any]:
        """Close the hand on the object at ``pose`` (move-until-contact)."""
        hands = await self._registered(data, "hand", "hand_id", self._fetch_hand, cell)
        objects = await self._registered(data, "object", "object_id", self._fetch_object, cell)
        req = parse_simulate_request(data, hands.__getitem__, objects.__getitem__, self.models)
        grasp = await asyncio.to_thread(simulate_grasp, req.hand, req.obj, req.pose)
        return grasp_to_dict(grasp)

    # --------------------------------------------------------------- registry

    async def put_hand(self, hand_id: str, data: Any, cell: Cell) -> dict[str, Any]:
        """Register (or replace) a hand; the answer is the stored model, id and fingerprint."""
        hand, fp = await self.registry.put_hand(hand_id, data, cell)
        return {"id": hand_id, "fingerprint": fp, **hand_to_dict(hand)}

    async def get_hand(self, hand_id: str, cell: Cell) -> dict[str, Any]:
        hand = await self.registry.get_hand(hand_id, cell)
        return {"id": hand_id, "fingerprint": hand_fingerprint(hand), **hand_to_dict(hand)}

    async def put_object(self, object_id: str, data: Any, cell: Cell) -> dict[str, Any]:
        """Register (or replace) an object model; its id is ``object_id``.  A 3-D part's
        mesh is loaded and its stable faces found off the event loop."""
        obj, fp = await self.registry.put_object(object_id, data, cell)
        return {**_registered_object(obj), "fingerprint": fp}

    async def get_object(self, object_id: str, cell: Cell) -> dict[str, Any]:
        obj = await self.registry.get_object(object_id, cell)
        stored = mesh_part_to_dict(obj) if isinstance(obj, MeshPart) else object_to_dict(obj)
        return {**_registered_object(obj), "fingerprint": fingerprint(stored)}

    async def delete_resource(self, kind: ResourceKind, resource_id: str, cell: Cell) -> None:
        await self.registry.delete(kind, resource_id, cell)

    # -------------------------------------------------------------- rendering

    async def render(self, data: Mapping[str, Any], cell: Cell) -> str:
        """An SVG picture of the hand and every candidate of the request's answer; a 3-D
        part's candidate is drawn on its own stable face's slice, labelled with the face."""
        from graspose.core.solver.faces import planar_part_of

        try:
            from graspose.render import contact_marks, describe_answer, render_svg
        except ImportError as exc:
            raise NotAvailableError("the renderer is not available in this build") from exc
        req, result = await self.poses(data, cell)
        drawn = [(planar_part_of(c, req.objects), c) for c in result.candidates]
        listed = [(obj, c) for obj, c in drawn if obj is not None]
        shown = [(obj, c.pose) for obj, c in listed]
        points, kinds = (
            contact_marks(req.hand, req.reading.joint_angles, *shown[0], listed[0][1].contacts)
            if listed
            else (None, None)
        )
        return render_svg(
            req.hand,
            req.reading.joint_angles,
            shown,
            scores=[c.score for _, c in listed],
            contacts_points=points,
            contact_kinds=kinds,
            faces=[c.face for _, c in listed],
            title=describe_answer(
                [c.object_id for c in result.candidates],
                result.determinate,
                [c.face for c in result.candidates],
            ),
        )

    # ------------------------------------------------------------ calibration

    async def calibrate(self, data: Mapping[str, Any]) -> dict[str, Any]:
        """A batch fingertip calibration (``calibrate_dict``), off the event loop."""
        return await asyncio.to_thread(calibrate_dict, data)

    async def orient(self, data: Mapping[str, Any]) -> dict[str, Any]:
        """The object orientation from contact normals (``fit_orientation_dict``)."""
        return await asyncio.to_thread(fit_orientation_dict, data)

    @contextlib.asynccontextmanager
    async def calibration_stream(
        self, settings: Mapping[str, Any], every: int = 0, window: int = 0
    ) -> AsyncIterator[CalibrationStream]:
        """A :class:`CalibrationStream`; ``every`` / ``window`` 0 take the settings' values.

        At most ``calibration_max_streams`` are open at once (then
        :class:`ServiceUnavailableError`); the window is capped at ``calibration_window``.
        """
        s = self.settings
        if self.active_streams >= s.calibration_max_streams:
            raise ServiceUnavailableError(
                f"{self.active_streams} calibration streams are open (the most allowed)",
                retry_after_s=1.0,
            )
        size = s.calibration_window if window <= 0 else min(window, s.calibration_window)
        stream = CalibrationStream(
            settings,
            every if every > 0 else s.calibration_every,
            size,
            max_samples=s.calibration_max_stream_samples,
        )
        self.active_streams += 1
        try:
            yield stream
        finally:
            self.active_streams -= 1

    # ----------------------------------------------------------------- memory

    async def memory_stats(self) -> dict[str, Any]:
        c = self.counters
        lookups = c.hits + c.misses + c.stale + c.corrupt + c.store_errors
        return {
            "store": await self.store.stats(),
            "enabled": self.settings.memory_enabled,
            "hits": c.hits,
            "misses": c.misses,
            "stale": c.stale,
            "local_hits": c.local_hits,
            "local_answers": len(self.local),
            "corrupt": c.corrupt,
            "store_errors": c.store_errors,
            "hit_rate": (c.hits / lookups) if lookups else 0.0,
            "solver_calls": c.solver_calls,
            "singleflight_joined_local": c.joined_local,
            "singleflight_joined_remote": c.joined_remote,
            "writes": c.writes,
            "registry_cache_answers": self.registry.cache_answers,
            "pool_restarts": self.pool.restarts,
        }

    async def clear_hand(self, fingerprint_or_id: str, cell: Cell) -> tuple[str, int]:
        """Drop one hand's namespace (in ``cell``), named by its fingerprint or registered id."""
        hand_fp: str | None = None
        try:
            hand = await self.registry.get_hand(fingerprint_or_id, cell)
            hand_fp = hand_fingerprint(hand)
        except UnknownResourceError:
            pass
        if hand_fp is None:
            if not _FINGERPRINT_RE.match(fingerprint_or_id):
                raise UnknownReferenceError("hand", fingerprint_or_id, "hand")
            hand_fp = fingerprint_or_id
        namespace = cell.namespace(hand_fp)
        self.local.clear_namespace(namespace)
        try:
            removed = await self.store.clear_namespace(namespace)
        except StoreUnavailableError as exc:
            raise ServiceUnavailableError(f"the memory store is unavailable: {exc}") from exc
        return namespace, removed

    def refresh_gauges(self) -> None:
        """Bring gauges up to date before a scrape."""
        breaker = getattr(self.store, "breaker", None)
        if isinstance(breaker, CircuitBreaker):
            self.metrics.breaker_open.set(1.0 if breaker.state == "open" else 0.0)
        # A Redis Cluster store keeps one breaker per master (memory_store.redis_store).
        nodes: dict[str, CircuitBreaker] = getattr(self.store, "node_breakers", {})
        for node, node_breaker in nodes.items():
            is_open = node_breaker.state == "open"
            self.metrics.node_breaker_open.labels(node).set(1.0 if is_open else 0.0)

    async def ready(self) -> tuple[bool, dict[str, Any]]:
        reachable = await self.store.ping()
        ok = reachable or not self.settings.ready_requires_store
        return ok, {"store": self.store.kind, "store_reachable": reachable}


def _registered_object(obj: Part) -> dict[str, Any]:
    """A registered object as ``GET /v1/objects/{id}`` shows it (a mesh without its file)."""
    return registered_part_to_dict(obj) if isinstance(obj, MeshPart) else object_to_dict(obj)
