"""`uamp compile`: the recorded kernel list, type round trips, recording and compiling from a list."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from numba.core import types

from uamp_drake import kernel_warmup
from uamp_drake.actions import _geometry


def test_the_shipped_list_names_existing_kernels():
    kernels = kernel_warmup.read_signatures()
    assert len(kernels) >= 30
    for k in kernels:
        disp = kernel_warmup._dispatcher(k.module, k.qualname)
        assert k.signatures, k
        for sig in k.signatures:
            assert len(sig) == disp.py_func.__code__.co_argcount, f"{k.module}.{k.qualname}: stale signature"


@pytest.mark.parametrize("t", [types.float64, types.int64, types.boolean,
                               types.Array(types.float64, 3, "C", readonly=True),
                               types.Array(types.boolean, 1, "C")])
def test_type_round_trip(t):
    assert kernel_warmup.decode_type(kernel_warmup.encode_type(t)) == t


def test_unsupported_types_are_refused():
    with pytest.raises(TypeError, match="cannot record"):
        kernel_warmup.encode_type(types.UniTuple(types.float64, 2))


def test_record_compiles_sees_top_level_compiles_only():
    @numba.njit
    def inner(x):
        return x + 1.0

    @numba.njit
    def outer(x):
        return inner(x) * 2.0

    with kernel_warmup.record_compiles() as recorded:
        assert outer(1.0) == 4.0
        outer(np.ones(2))
    (key,) = [k for k in recorded if k[1].endswith("outer")]
    assert not [k for k in recorded if k[1].endswith("inner")]
    assert recorded[key]["sigs"] == [["float64"], [["array", "float64", 1, "C", False]]]


def test_compile_from_a_list_and_skip_stale_entries(tmp_path):
    listing = tmp_path / "kernels.tsv"
    listing.write_text(
        "# test list\n"
        '0.3\tuamp_drake.actions._geometry\t_same_row\t[[["array", "float64", 3, "C", false], "int64", "float64"]]\n'
        '9.9\tuamp_drake.actions._geometry\tno_such_kernel\t[["float64"]]\n')
    seen = []
    compiled, skipped = kernel_warmup.compile_kernels(1, listing, progress=lambda *a: seen.append(a))
    assert (compiled, skipped) == (1, 1)
    assert [s[2].rsplit(".", 1)[1] for s in seen] == ["no_such_kernel", "_same_row"]  # longest first
    assert "AttributeError" in seen[0][4]
    sig = (types.Array(types.float64, 3, "C"), types.int64, types.float64)
    assert sig in _geometry._same_row.overloads
