"""``uamp compile``: compile the numba kernels into numba's cache once, before the first real run."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "compile", help="compile the numba kernels ahead of first use (once per install, in parallel)",
        description="Compiles the kernels listed in uamp_drake/kernel_signatures.tsv into numba's on-disk cache, "
                    "over --workers processes. Without it the first planning run compiles them on first use, "
                    "in one process (minutes on a fresh install). --record CMD ... instead runs the uamp "
                    "command CMD in this process and rewrites the list with the kernels it compiled (run it with "
                    "an empty NUMBA_CACHE_DIR so that every kernel compiles).",
    )
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1),
                        help="worker processes (default min(2, cpus))")
    parser.add_argument("--record", nargs=argparse.REMAINDER, metavar="CMD", default=None,
                        help="run `uamp CMD ...` and write the kernels it compiled to the signature list")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from uamp_drake import kernel_warmup

    if args.workers < 1:
        print("error: --workers must be >= 1", file=sys.stderr)
        return 2
    if args.record is not None:
        return _record(args.record, kernel_warmup.SIGNATURES_FILE)
    start = time.perf_counter()

    def progress(done: int, total: int, name: str, seconds: float, error: str | None) -> None:
        note = f"skipped (stale entry: {error})" if error else f"{seconds:.1f} s"
        print(f"[uamp compile] {done}/{total} {name}: {note}  ({time.perf_counter() - start:.0f} s)",
              file=sys.stderr, flush=True)

    print(f"[uamp compile] importing the kernel modules (compiles the kernels declared with signatures), then "
          f"{args.workers} worker(s) compile the rest, longest first", file=sys.stderr, flush=True)
    compiled, skipped = kernel_warmup.compile_kernels(args.workers, progress=progress)
    print(f"uamp compile: {compiled} kernels compiled or loaded from the cache in "
          f"{time.perf_counter() - start:.0f} s ({skipped} stale entries skipped)")
    return 0


def _record(command: list[str], path: Path) -> int:
    from uamp_drake import kernel_warmup
    from uamp_drake.cli import main  # lazy: uamp_drake.cli imports the command modules

    if not command:
        print("error: --record needs a uamp command to run, e.g. --record demo --trials 1", file=sys.stderr)
        return 2
    with kernel_warmup.record_compiles() as recorded:
        rc = main(command)
    n = kernel_warmup.write_signatures(recorded, path, "uamp " + " ".join(command))
    print(f"uamp compile --record: {n} kernels written to {path}")
    return rc
