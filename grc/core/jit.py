"""Numba kernels compiled on first use, so that importing grc stays light.

The planner's search and the pymunk foam's glue are plain-Python functions that numba
compiles; numba itself (0.3 s to import) and the compile (seconds when cold, then cached
on disk next to the module or in ``NUMBA_CACHE_DIR``) wait until a kernel is first called.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


def compiled(function: Callable[..., Any]) -> Callable[[], Callable[..., Any]]:
    """A getter of ``function`` compiled with numba (``njit``, cached, GIL released).

    Parameters
    ----------
    function : callable
        Plain Python that numba can compile; it stays callable as it is.

    Returns
    -------
    callable
        ``get()`` returns the compiled dispatcher, built at the first call.
    """
    dispatcher = None

    def get() -> Callable[..., Any]:
        nonlocal dispatcher
        if dispatcher is None:
            from numba import njit

            dispatcher = njit(cache=True, nogil=True)(function)
        return dispatcher

    return get
