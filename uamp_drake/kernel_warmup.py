"""Compile the numba kernels ahead of their first use, in parallel worker processes (``uamp compile``).

The kernels are compiled with ``cache=True``, so a compiled specialisation is written to numba's on-disk cache and
every later process loads it in milliseconds. Compiling them on first use costs minutes on a fresh install
(one process, one core). :func:`compile_kernels` compiles the specialisations listed in ``kernel_signatures.tsv``
(package data: one line per kernel, its module, qualified name and argument types, recorded from a run of
``uamp demo`` by :func:`record_signatures`) over several processes, longest first, so that a fresh install pays
the compile time once, up front, on all cores, with a progress line per kernel.

Specialisations not in the list still compile on first use; a listed kernel that no longer exists or no longer
accepts its recorded types is skipped and counted (re-record the list after changing a kernel's arguments).
"""

from __future__ import annotations

import importlib
import json
import multiprocessing
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path

import numba
from numba.core import dispatcher, types

#: The recorded kernel list shipped with the package.
SIGNATURES_FILE: Path = Path(str(files("uamp_drake"))) / "kernel_signatures.tsv"


@dataclass(frozen=True)
class Kernel:
    """One numba dispatcher and the argument types to compile it for (one entry per specialisation)."""

    module: str
    qualname: str
    signatures: tuple[tuple, ...]  # each a tuple of encoded argument types (see `encode_type`)
    seconds: float  # compile time when recorded (orders the work, longest first)


def encode_type(t: types.Type) -> list | str:
    """A JSON-ready form of a numba argument type: arrays as ``["array", dtype, ndim, layout, readonly]``,
    scalars by name. Raises ``TypeError`` for other types (tuples, records, functions)."""
    if isinstance(t, types.Array):
        return ["array", str(t.dtype), t.ndim, t.layout, not t.mutable]
    if isinstance(t, types.Boolean | types.Integer | types.Float):
        return str(t)
    raise TypeError(f"cannot record argument type {t!r}")


def decode_type(code: list | str) -> types.Type:
    """Inverse of :func:`encode_type`."""
    if isinstance(code, list):
        _, dtype, ndim, layout, readonly = code
        return types.Array(decode_type(dtype), ndim, layout, readonly=readonly)
    return types.boolean if code == "bool" else getattr(types, code)


def read_signatures(path: Path = SIGNATURES_FILE) -> list[Kernel]:
    """The kernels of a signature file (tab-separated: seconds, module, qualified name, JSON list of signatures)."""
    kernels = []
    for line in path.read_text().splitlines():
        if not line or line.startswith("#"):
            continue
        seconds, module, qualname, sigs = line.split("\t")
        kernels.append(Kernel(module, qualname, tuple(tuple(s) for s in json.loads(sigs)), float(seconds)))
    return kernels


def _dispatcher(module: str, qualname: str) -> dispatcher.Dispatcher:
    obj = importlib.import_module(module)
    for name in qualname.split("."):
        obj = getattr(obj, name)
    if not isinstance(obj, dispatcher.Dispatcher):
        raise TypeError(f"{module}.{qualname} is not a numba kernel")
    return obj


def _compile_one(kernel: Kernel) -> tuple[str, float, str | None]:
    """Compile (or load from the cache) every signature of one kernel; (name, seconds, error or None)."""
    start = time.perf_counter()
    name = f"{kernel.module}.{kernel.qualname}"
    try:
        disp = _dispatcher(kernel.module, kernel.qualname)
        if not disp._can_compile:  # declared with explicit signatures: compiled (or loaded) at import already
            return name, time.perf_counter() - start, None
        for sig in kernel.signatures:
            disp.compile(tuple(decode_type(c) for c in sig))
    except Exception as exc:  # a stale entry: the kernel changed since the list was recorded
        return name, time.perf_counter() - start, f"{type(exc).__name__}: {str(exc).splitlines()[0][:120]}"
    return name, time.perf_counter() - start, None


def compile_kernels(workers: int = 2, path: Path = SIGNATURES_FILE,
                    progress: Callable[[int, int, str, float, str | None], None] | None = None) -> tuple[int, int]:
    """Compile the listed kernels in ``workers`` spawned processes, longest first; (compiled, skipped).

    The kernels' modules are imported here first, so the kernels with explicit signatures (compiled at import)
    are compiled once, not by every worker. Each kernel's signatures are compiled by one process (numba's
    per-kernel cache index is not locked). ``progress(done, total, name, seconds, error)`` follows each kernel.
    """
    kernels = sorted(read_signatures(path), key=lambda k: -k.seconds)
    for module in sorted({k.module for k in kernels}):
        try:
            importlib.import_module(module)
        except ImportError:
            pass  # a stale entry; reported by its kernel below
    if workers <= 1:
        return _report((_compile_one(k) for k in kernels), len(kernels), progress)
    # spawn, not fork: a fresh interpreter per worker (numba's threading layer must not be forked mid-use).
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = [pool.submit(_compile_one, k) for k in kernels]
        return _report((f.result() for f in as_completed(futures)), len(kernels), progress)


def _report(results: Iterator, total: int, progress) -> tuple[int, int]:
    compiled = skipped = 0
    for done, (name, seconds, error) in enumerate(results, start=1):
        compiled += error is None
        skipped += error is not None
        if progress is not None:
            progress(done, total, name, seconds, error)
    return compiled, skipped


@contextmanager
def record_compiles() -> Iterator[dict[tuple[str, str], dict]]:
    """Within the block, record every top-level kernel compile: ``{(module, qualname): {"sigs", "seconds"}}``.

    Nested compiles (a kernel compiling the kernels it calls) are folded into the outer one, which carries them.
    """
    recorded: dict[tuple[str, str], dict] = {}
    depth = [0]
    original = dispatcher.Dispatcher.compile

    def compile_and_record(self, sig):
        depth[0] += 1
        start = time.perf_counter()
        try:
            return original(self, sig)
        finally:
            depth[0] -= 1
            if depth[0] == 0 and isinstance(sig, tuple):
                key = (self.py_func.__module__, self.py_func.__qualname__)
                entry = recorded.setdefault(key, {"sigs": [], "seconds": 0.0})
                code = [encode_type(t) for t in sig]
                if code not in entry["sigs"]:
                    entry["sigs"].append(code)
                    entry["seconds"] += time.perf_counter() - start

    dispatcher.Dispatcher.compile = compile_and_record
    try:
        yield recorded
    finally:
        dispatcher.Dispatcher.compile = original


def write_signatures(recorded: dict[tuple[str, str], dict], path: Path, note: str) -> int:
    """Write a signature file from :func:`record_compiles` output (``uamp_drake`` kernels only); lines written."""
    lines = [f"# numba kernels compiled by: {note} (numba {numba.__version__}); "
             "regenerate with `uamp compile --record`", "# seconds\tmodule\tqualname\tsignatures"]
    for (module, qualname), entry in sorted(recorded.items(), key=lambda kv: -kv[1]["seconds"]):
        if module.startswith("uamp_drake."):
            lines.append(f"{entry['seconds']:.2f}\t{module}\t{qualname}\t{json.dumps(entry['sigs'])}")
    path.write_text("\n".join(lines) + "\n")
    return len(lines) - 2
