"""Closed-loop simulations behind ``uamp simulate <name>``: one module per sub-command, each with
``register(subparsers)`` (see :mod:`uamp_drake.commands.simulate`)."""
