"""The ``uamp`` dispatcher: one sub-command per module, only the command being run is imported."""

from __future__ import annotations

import subprocess
import sys

from uamp_drake import commands
from uamp_drake._discovery import submodule_names
from uamp_drake.cli import build_parser, main

COMMANDS = ["bench", "compile", "demo", "parts", "plan", "simulate", "table1"]


def test_every_command_module_is_a_sub_command():
    assert submodule_names(commands) == COMMANDS
    choices = build_parser()._subparsers._group_actions[0].choices
    assert sorted(choices) == COMMANDS


def test_a_named_command_registers_only_itself():
    choices = build_parser("plan")._subparsers._group_actions[0].choices
    assert list(choices) == ["plan"]


def test_running_a_command_does_not_import_the_others():
    code = ("import sys; from uamp_drake.cli import main; main(['parts', '--json']); "
            "print(sorted(m for m in sys.modules if m.startswith('uamp_drake.commands.') and '._' not in m))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "['uamp_drake.commands.parts']"


def test_unknown_command_and_no_command():
    assert main(["nonsense"]) == 2
    assert main([]) == 2
