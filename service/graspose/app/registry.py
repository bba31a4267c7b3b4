"""Registered hands and objects, kept in the memory's store.

Reads go to the store; every resource read or written is also kept in a small
in-process LRU, which answers when the store is unreachable.
"""

from __future__ import annotations

import asyncio
import logging
from collections import OrderedDict
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from graspose.app.access import Cell
from graspose.app.errors import RegistryLimitError, ServiceUnavailableError
from graspose.app.memory import hand_fingerprint
from graspose.core.errors import InvalidInputError, UnknownResourceError
from graspose.core.model import Hand, ObjectModel, check_resource_id
from graspose.core.solid.mesh import MeshPart
from graspose.wire_json import (
    Part,
    hand_from_dict,
    hand_to_dict,
    mesh_part_to_dict,
    object_to_dict,
    part_from_dict,
)
from memory_store import PoseMemory, RegistryFullError, StoreUnavailableError, fingerprint
from memory_store.base import ResourceKind

log = logging.getLogger("graspose.registry")

Parsed = Hand | ObjectModel | MeshPart


@contextmanager
def _body_fields(kind: ResourceKind) -> Iterator[None]:
    """Errors inside name the field as a registry body spells it (``vertices``).

    The domain validators name fields from a request's point of view (``hand.fingers[0]``,
    ``object.vertices``); in ``PUT /v1/hands/{id}`` the body *is* the hand.
    """
    try:
        yield
    except InvalidInputError as exc:
        if exc.field.startswith(f"{kind}."):
            field = exc.field.removeprefix(f"{kind}.")
        elif exc.field.startswith(f"{kind}["):
            field = exc.field.removeprefix(kind)
        else:
            raise
        raise InvalidInputError(field, exc.message, exc.value) from None


def _parse_object(body: Any) -> Part:
    with _body_fields("object"):
        return part_from_dict(body, "object")


class Registry:
    """Hands and objects by id, with a fallback cache for store outages.

    Every method takes the caller's :class:`~graspose.app.access.Cell`: a cell's ids are
    stored under its own prefix, so cells never see (or replace) each other's resources.
    """

    def __init__(self, store: PoseMemory, cache_size: int = 1024) -> None:
        self.store = store
        self.cache_size = cache_size
        self._cache: OrderedDict[tuple[str, str], tuple[dict[str, Any], Parsed]] = OrderedDict()
        self.cache_answers = 0
        self.corrupt = 0

    def _remember(self, kind: str, resource_id: str, data: dict[str, Any], parsed: Parsed) -> None:
        if self.cache_size <= 0:
            return
        key = (kind, resource_id)
        self._cache[key] = (data, parsed)
        self._cache.move_to_end(key)
        while len(self._cache) > self.cache_size:
            self._cache.popitem(last=False)

    async def _put(self, kind: ResourceKind, resource_id: str, data: dict[str, Any]) -> None:
        try:
            await self.store.put_resource(kind, resource_id, data)
        except RegistryFullError as exc:
            raise RegistryLimitError(str(exc)) from exc
        except StoreUnavailableError as exc:
            raise ServiceUnavailableError(
                f"the registry store is unavailable: {exc}", retry_after_s=1.0
            ) from exc

    async def put_hand(self, resource_id: str, raw: Any, cell: Cell) -> tuple[Hand, str]:
        check_resource_id(resource_id, "id")
        with _body_fields("hand"):
            hand = hand_from_dict(raw, "hand")
        data = hand_to_dict(hand)
        stored_id = cell.resource_id(resource_id)
        await self._put("hand", stored_id, data)
        self._remember("hand", stored_id, data, hand)
        return hand, hand_fingerprint(hand)

    async def put_object(self, resource_id: str, raw: Any, cell: Cell) -> tuple[Part, str]:
        check_resource_id(resource_id, "id")
        if isinstance(raw, dict) and raw.get("id") not in (None, resource_id):
            raise InvalidInputError("id", "must match the id in the path", raw.get("id"))
        body = dict(raw) if isinstance(raw, dict) else raw
        if isinstance(body, dict):
            body["id"] = resource_id
        if isinstance(body, dict) and "mesh" in body:  # loading a mesh takes milliseconds
            obj = await asyncio.to_thread(_parse_object, body)
        else:
            obj = _parse_object(body)
        data = mesh_part_to_dict(obj) if isinstance(obj, MeshPart) else object_to_dict(obj)
        stored_id = cell.resource_id(resource_id)
        await self._put("object", stored_id, data)
        self._remember("object", stored_id, data, obj)
        return obj, fingerprint(data)

    async def _get(self, kind: ResourceKind, resource_id: str, cell: Cell) -> Parsed:
        stored_id = cell.resource_id(resource_id)
        key = (kind, stored_id)
        try:
            data = await self.store.get_resource(kind, stored_id)
        except StoreUnavailableError as exc:
            cached = self._cache.get(key)
            if cached is not None:
                self.cache_answers += 1
                return cached[1]
            raise ServiceUnavailableError(
                f"the registry store is unavailable and {kind} {resource_id!r} is not cached",
                retry_after_s=1.0,
            ) from exc
        if data is None:
            self._cache.pop(key, None)
            raise UnknownResourceError(kind, resource_id)
        cached = self._cache.get(key)
        if cached is not None and cached[0] == data:
            self._cache.move_to_end(key)
            return cached[1]
        try:
            if kind == "hand":
                parsed: Parsed = hand_from_dict(data, "hand")
            elif "mesh" in data:  # a 3-D part: loading its mesh takes milliseconds
                parsed = await asyncio.to_thread(part_from_dict, data, "object")
            else:
                parsed = part_from_dict(data, "object")
        except InvalidInputError:
            self.corrupt += 1
            log.warning("ignoring an invalid stored %s %r", kind, resource_id)
            raise UnknownResourceError(kind, resource_id) from None
        self._remember(kind, stored_id, data, parsed)
        return parsed

    async def get_hand(self, resource_id: str, cell: Cell) -> Hand:
        hand = await self._get("hand", resource_id, cell)
        assert isinstance(hand, Hand)
        return hand

    async def get_object(self, resource_id: str, cell: Cell) -> Part:
        obj = await self._get("object", resource_id, cell)
        assert isinstance(obj, (ObjectModel, MeshPart))
        return obj

    async def delete(self, kind: ResourceKind, resource_id: str, cell: Cell) -> None:
        stored_id = cell.resource_id(resource_id)
        self._cache.pop((kind, stored_id), None)
        try:
            found = await self.store.delete_resource(kind, stored_id)
        except StoreUnavailableError as exc:
            raise ServiceUnavailableError(
                f"the registry store is unavailable: {exc}", retry_after_s=1.0
            ) from exc
        if not found:
            raise UnknownResourceError(kind, resource_id)
