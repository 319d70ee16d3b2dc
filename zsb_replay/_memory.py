"""Freed memory handed back to the system between a replay's stages (glibc; else nothing).

glibc returns a freed block to the system only when it was mapped on its own (above the
mmap threshold) or sits at the top of its heap. The blocks freed below a block still in
use stay in the process: after reading a 100-hour MCAP (3.6 M baro messages decoded in
slices) about 100 MB of freed decode buffers stayed resident beneath the log's arrays,
and the next stages allocate on top of them. :func:`release_freed_memory` asks glibc to
give back every whole free page (``malloc_trim(0)``, a few milliseconds); a replay calls
it once each large stage has dropped what it no longer needs.
"""

from __future__ import annotations

import ctypes
import sys
from collections.abc import Callable

__all__ = ["release_freed_memory"]


def _trim_function() -> Callable[[int], int] | None:
    """The C library's ``malloc_trim`` (glibc), or None (another C library or system)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        trim: Callable[[int], int] = ctypes.CDLL("libc.so.6").malloc_trim
    except (OSError, AttributeError):  # not glibc (musl): its free returns memory anyway
        return None
    return trim


_TRIM = _trim_function()


def release_freed_memory() -> None:
    """Return the free pages of the C heap to the system (glibc only; else nothing)."""
    if _TRIM is not None:
        _TRIM(0)
