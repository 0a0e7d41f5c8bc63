"""``delaysync examples`` and ``delaysync show``: the built-in scenarios and sweeps."""

from __future__ import annotations

import sys

from .parser import EXIT_OK


def cmd_examples(args) -> int:
    from ..io.scenario import builtin_names, builtin_text
    from ..io.toml import parse_toml
    from ..sweep.schema import builtin_sweep_names, read_sweep_text

    print("scenarios (delaysync run NAME):")
    for name in builtin_names():
        print(f"  {name:24s} {parse_toml(builtin_text(name), name).get('description', '')}")
    print("sweeps (delaysync sweep NAME):")
    for name in builtin_sweep_names():
        print(f"  {name:24s} {parse_toml(read_sweep_text(name)[0], name).get('description', '')}")
    return EXIT_OK


def cmd_show(args) -> int:
    from ..io.scenario import builtin_names, builtin_text
    from ..sweep.schema import builtin_sweep_names, read_sweep_text

    if args.name not in builtin_names() and args.name in builtin_sweep_names():
        sys.stdout.write(read_sweep_text(args.name)[0])
    else:
        sys.stdout.write(builtin_text(args.name))
    return EXIT_OK
