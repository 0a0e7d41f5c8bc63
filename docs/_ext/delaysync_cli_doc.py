"""Hand the ``delaysync`` command-line parser to sphinx-argparse.

The CLI reference is rendered from the very parser that ``delaysync`` runs, so it cannot drift.
It relies on one documented function of :mod:`delaysync.cli`:

``build_parser() -> argparse.ArgumentParser``
    the parser of the ``delaysync`` command with all its subcommands.

(``_parser``, its name in delaysync 0.1, is accepted too). Anything else is a build error that
says what is missing (a silently empty CLI page would be worse).
"""

from __future__ import annotations

import argparse

PARSER_FUNCTIONS = ("build_parser", "_parser")


def parser() -> argparse.ArgumentParser:
    import delaysync.cli as cli

    for name in PARSER_FUNCTIONS:
        fn = getattr(cli, name, None)
        if callable(fn):
            p = fn()
            if not isinstance(p, argparse.ArgumentParser):
                raise TypeError(
                    f"delaysync.cli.{name}() must return an argparse.ArgumentParser, got {type(p)!r}"
                )
            p.prog = "delaysync"
            return p
    raise AttributeError(
        f"delaysync.cli has none of {PARSER_FUNCTIONS}: the CLI reference needs "
        "delaysync.cli.build_parser() -> argparse.ArgumentParser"
    )
