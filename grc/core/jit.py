"""Numba kernels compiled on first use, so that importing grc stays light.

The planner's search and the pymunk foam's glue are plain-Python functions that numba
compiles; numba itself (0.3 s to import) and the compile (seconds when cold, then cached
on disk next to the module or in ``NUMBA_CACHE_DIR``) wait until a kernel is first called.
Where there is nowhere to cache (an install and a HOME both read-only, no
``NUMBA_CACHE_DIR``), numba refuses ``cache=True`` outright; the kernel is then compiled
in each process, uncached: slower to start, the same results.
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
            dispatcher = cached_njit(nogil=True)(function)
        return dispatcher

    return get


def cached_njit(**options: Any) -> Callable[[Callable[..., Any]], Any]:
    """``numba.njit(cache=True, **options)``, or uncached where numba has nowhere to
    write its cache (it raises ``RuntimeError: no locator available`` at decoration).

    Parameters
    ----------
    **options
        Passed to ``numba.njit`` (``nogil``, ``fastmath``, ...).

    Returns
    -------
    callable
        A decorator, used as ``@cached_njit()``.
    """
    from numba import njit

    def decorate(function: Callable[..., Any]) -> Any:
        try:
            return njit(cache=True, **options)(function)
        except RuntimeError:  # a read-only install and HOME, no NUMBA_CACHE_DIR: compile per process
            return njit(**options)(function)

    return decorate
