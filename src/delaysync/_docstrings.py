"""Docstring sections that several functions share, written once.

``@shared_sections(SECTIONS)`` replaces every docstring line that reads ``{NAME}`` (alone, after
its indentation) by the lines of ``SECTIONS[NAME]``, each indented as that line was; a section may
itself hold ``{NAME}`` lines. The text users see (``help``, the API pages) is the whole section.
"""

from __future__ import annotations


def shared_sections(sections: dict[str, str]):
    """A decorator filling the ``{NAME}`` lines of a function's docstring from ``sections``."""

    def fill(fn):
        lines = fn.__doc__.split("\n")
        done = False
        while not done:
            done, out = True, []
            for line in lines:
                key = line.strip()
                if key.startswith("{") and key.endswith("}") and key[1:-1] in sections:
                    pad = line[: len(line) - len(line.lstrip())]
                    out += [pad + s if s else s for s in sections[key[1:-1]].split("\n")]
                    done = False
                else:
                    out.append(line)
            lines = out
        fn.__doc__ = "\n".join(lines)
        return fn

    return fill
