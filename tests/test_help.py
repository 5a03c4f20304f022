"""Every subcommand's ``--help``: text for every option and argument, units for every number, the defaults shown.

``tests/test_errors.py::test_every_option_has_help_with_its_default`` checks text and defaults; this
file walks the same parsers for what a user reads next: the unit of every numeric option, and help
text on positional arguments and on options that take no value.
"""

from __future__ import annotations

import argparse
import re

from graphbounce.cli import _subcommands, build_parser
from graphbounce.commands.argtypes import non_negative_float, positive_float

# A unit (or a unitless kind of number) named in the help text: m, s, rad, Hz, m/s, ..., or a
# (m, m, rad) tuple, or "speed factor", "per second", "seconds".
UNIT = re.compile(r"\b(m|s|rad|Hz|deg|m/s|m/sqrt\(m\)|seconds?|metres?|meters?|per second|factor)\b")


def _numeric(action: argparse.Action) -> bool:
    return action.type in (float, positive_float, non_negative_float)


def test_every_numeric_option_names_its_unit() -> None:
    missing = []
    for name, p in _subcommands(build_parser()).items():
        for a in p._actions:
            if _numeric(a) and not UNIT.search(a.help or ""):
                missing.append(f"{name} {'/'.join(a.option_strings) or a.dest}: {a.help!r}")
    assert not missing, "numeric options whose --help names no unit: " + "; ".join(missing)


def test_every_argument_and_flag_has_help() -> None:
    missing = []
    for name, p in _subcommands(build_parser()).items():
        for a in p._actions:
            if a.dest == "help" or isinstance(a, argparse._SubParsersAction):
                continue
            if not (a.help and len(a.help.split()) >= 2):
                missing.append(f"{name} {'/'.join(a.option_strings) or a.dest}")
    assert not missing, "arguments without a help sentence: " + ", ".join(missing)


def test_the_unit_check_catches_an_option_without_one() -> None:
    """The check is not vacuous: an option documented without a unit fails it, one with a unit passes."""
    p = argparse.ArgumentParser()
    bad = p.add_argument("--speed", type=float, help="how fast the robot drives")
    good = p.add_argument("--speed2", type=positive_float, help="how fast the robot drives in m/s")
    assert _numeric(bad) and not UNIT.search(bad.help)
    assert _numeric(good) and UNIT.search(good.help)


def test_numeric_options_exist_in_every_command_that_takes_numbers() -> None:
    """The walk above sees the numeric options (a parser refactor that hides them would make it vacuous)."""
    commands = _subcommands(build_parser())
    seen = {name for name, p in commands.items() for a in p._actions if _numeric(a)}
    assert {"localize", "evaluate", "plan", "navigate", "map-info", "simulate", "batch", "calibrate"} <= seen
