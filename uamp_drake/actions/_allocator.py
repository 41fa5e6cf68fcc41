"""Keep freed heap memory for the next batch instead of giving it back to the OS (glibc only).

A particle update allocates megabytes of padded batch arrays and frees them when it returns: for the CAD output
pulley's grasp, the cut points (100 particles × 1076 candidates × 3 floats, 2.6 MB) and their transform. glibc
returns free memory at the top of a heap to the OS once it exceeds its trim threshold, which it adjusts from the
history of the process (128 KiB to 64 MiB). Depending on that history the next update page-faults the same
megabytes in again: 1500 minor faults and about +2.5 ms on that 3.5 ms update.

:func:`keep_freed_memory` fixes both thresholds at the top of glibc's own dynamic range, so that allocations
below 32 MiB come from the heap and up to 64 MiB of free heap is kept. A process then holds at most that much
freed memory more than before. It is applied when :mod:`uamp_drake.actions` is imported, except when the
environment sets ``UAMP_DRAKE_MALLOC=system`` or any of glibc's own ``MALLOC_MMAP_THRESHOLD_``,
``MALLOC_TRIM_THRESHOLD_`` or ``MALLOC_TOP_PAD_`` (the user's choice wins); elsewhere than on glibc it does nothing.
"""

from __future__ import annotations

import ctypes
import os
import platform
import sys

#: glibc's mallopt parameter numbers (malloc.h).
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
#: The largest values glibc's dynamic adjustment would reach on a 64-bit system.
MMAP_THRESHOLD = 32 << 20
TRIM_THRESHOLD = 64 << 20
_USER_SETTINGS = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_")

applied = False  #: whether this process runs with the thresholds of :func:`keep_freed_memory`


def keep_freed_memory() -> bool:
    """Fix glibc's mmap and trim thresholds at :data:`MMAP_THRESHOLD` and :data:`TRIM_THRESHOLD`; returns whether
    they are set (False off glibc, or when the environment asks otherwise, see the module docstring)."""
    global applied
    if applied:
        return True
    if os.environ.get("UAMP_DRAKE_MALLOC") == "system" or any(k in os.environ for k in _USER_SETTINGS):
        return False
    if not sys.platform.startswith("linux") or platform.libc_ver()[0] != "glibc":
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    applied = bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD))
    return applied
