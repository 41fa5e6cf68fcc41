"""Belief updates of the five actions (Touch, Look, Place, Grasp, Push) and their compiled kernels."""

from uamp_drake.actions._allocator import keep_freed_memory

keep_freed_memory()
