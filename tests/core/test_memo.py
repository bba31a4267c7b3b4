"""The core's one identity memo (``graspose.core.memo``)."""

from __future__ import annotations

import gc

from graspose.core.memo import IdentityMemo


def test_it_answers_for_the_same_objects_and_extra_only() -> None:
    memo: IdentityMemo[str] = IdentityMemo(4)
    a, b = (1.0, 2.0), (3.0,)
    memo.put((a, b), 0.1, "ab")
    assert memo.get((a, b), 0.1) == "ab"
    assert memo.get((a, b), 0.2) is None  # another extra
    assert memo.get((tuple([1.0, 2.0]), b), 0.1) is None  # equal, not the same object
    assert memo.get((b, a), 0.1) is None


def test_it_keeps_its_objects_alive_so_an_id_is_never_reused() -> None:
    memo: IdentityMemo[int] = IdentityMemo(4)
    memo.put((tuple([0.5] * 3),), None, 1)
    gc.collect()
    fresh = tuple([0.5] * 3)  # would often take the freed id if the memo let it go
    assert memo.get((fresh,)) is None


def test_it_holds_at_most_size_entries_oldest_out_first() -> None:
    memo: IdentityMemo[int] = IdentityMemo(2)
    objs = [(float(i),) for i in range(3)]
    for i, o in enumerate(objs):
        memo.put((o,), None, i)
    assert memo.get((objs[0],)) is None
    assert memo.get((objs[1],)) == 1 and memo.get((objs[2],)) == 2
