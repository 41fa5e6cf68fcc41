"""Sub-commands of ``uamp``; each module defines ``register(subparsers)``."""
