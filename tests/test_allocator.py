"""The heap thresholds that :mod:`uamp_drake.actions` sets on glibc (:mod:`uamp_drake.actions._allocator`)."""

import os
import platform
import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.skipif(
    not sys.platform.startswith("linux") or platform.libc_ver()[0] != "glibc", reason="glibc only"
)

# Allocate and free an 8 MB array three times; print whether the thresholds are set and the page faults per round.
_PROBE = textwrap.dedent(
    """
    import resource
    import numpy as np
    import uamp_drake.actions._allocator as allocator  # importing uamp_drake.actions sets the thresholds
    faults = []
    for _ in range(3):
        f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        a = np.ones(1 << 20)
        del a
        faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
    print(allocator.applied, *faults)
    """
)


def _probe(**env: str) -> tuple[bool, list[int]]:
    clean = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_") and k != "UAMP_DRAKE_MALLOC"}
    out = subprocess.run([sys.executable, "-c", _PROBE], env=clean | env, capture_output=True, text=True, check=True)
    applied, *faults = out.stdout.split()
    return applied == "True", [int(f) for f in faults]


def test_freed_memory_is_reused_without_new_page_faults():
    # With glibc's defaults the first 8 MB block is mapped and unmapped, and the second one grows the heap, whose
    # new pages fault in again (about 500 faults here). With the thresholds set, it reuses the first one's heap.
    applied, faults = _probe()
    assert applied
    assert faults[1] < 50 < faults[0]
    applied, faults = _probe(UAMP_DRAKE_MALLOC="system")
    assert not applied
    assert faults[1] > 400


@pytest.mark.parametrize("setting", ["MALLOC_TOP_PAD_", "MALLOC_TRIM_THRESHOLD_", "MALLOC_MMAP_THRESHOLD_"])
def test_the_users_own_malloc_settings_win(setting):
    applied, _ = _probe(**{setting: "1048576"})
    assert not applied
