"""Benchmarks behind ``uamp bench <name>``; each module defines ``register(subparsers)``."""
