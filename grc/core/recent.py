"""The newest few values by key: the per-process caches of an experiment's workers
(calibrations, camera noise banks, foam lattices) reuse what equal inputs made."""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Hashable
from typing import Generic, TypeVar

V = TypeVar("V")


class Recent(Generic[V]):
    """The ``size`` most recently used values by key (least recently used goes first);
    ``size`` 0 keeps nothing. Counts its hits and misses.

    >>> r = Recent(2)
    >>> r.put("a", 1); r.put("b", 2); r.get("a"); r.put("c", 3)
    1
    >>> r.get("b") is None, r.get("a"), len(r), (r.hits, r.misses)
    (True, 1, 2, (2, 1))
    """

    def __init__(self, size: int):
        self.size = size
        self._items: OrderedDict[Hashable, V] = OrderedDict()
        self.hits = self.misses = 0

    def get(self, key: Hashable) -> V | None:
        """The value at ``key`` (now the most recent), or None."""
        found = self._items.get(key)
        if found is None:
            self.misses += 1
            return None
        self._items.move_to_end(key)
        self.hits += 1
        return found

    def put(self, key: Hashable, value: V) -> None:
        """Keep ``value`` at ``key`` as the most recent, dropping the oldest beyond ``size``."""
        if self.size <= 0:
            return
        self._items[key] = value
        self._items.move_to_end(key)
        while len(self._items) > self.size:
            self._items.popitem(last=False)

    def __len__(self) -> int:
        return len(self._items)
