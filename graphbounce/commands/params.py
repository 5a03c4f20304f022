"""``graphbounce params [--params FILE|NAME] [--set SECTION.KEY=VALUE ...] [--json]``: print the effective profile.

Without ``--json`` the output is a params YAML with each key's meaning and unit as a comment, which
``--params`` reads back to the same profile; with ``--json`` it is one JSON object with the same
sections and keys (non-finite numbers as the strings "inf"/"-inf"). ``--list`` prints the names of
the shipped profiles.
"""

from __future__ import annotations

import argparse
import sys

from graphbounce.io.atomic import dumps


def run(args: argparse.Namespace) -> int:
    """Print the profile of ``args.params`` with ``args.set`` applied."""
    from graphbounce.commands.io_args import profile_from_args
    from graphbounce.params import dump_yaml, shipped_profiles, to_dict

    if args.list:
        for name in shipped_profiles():
            print(name)
        return 0
    profile = profile_from_args(args)
    if args.json:
        print(dumps(to_dict(profile)))
    else:
        sys.stdout.write(dump_yaml(profile))
    return 0
