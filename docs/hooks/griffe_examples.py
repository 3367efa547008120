"""A griffe extension for the API reference: the project's ``Example:`` sections.

The house style (``/work/shared/STYLE.md``: Google docstrings with a short doctested
example) writes ``Example:``; griffe's Google parser only knows ``Examples:`` and reads
the singular as an admonition, whose ``>>>`` lines then render as Markdown prose
(``d["a"]["b"]`` becomes a broken reference link). This renames the section title before
griffe parses the docstring, so every example renders as a ``pycon`` code block.
"""

from __future__ import annotations

import re
from typing import Any

import griffe

_EXAMPLE = re.compile(r"^(\s*)Example:\s*$", re.M)


class ExampleSections(griffe.Extension):
    """Rewrites ``Example:`` to ``Examples:`` in every docstring griffe loads."""

    def on_instance(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        if obj.docstring is not None:
            obj.docstring.value = _EXAMPLE.sub(r"\1Examples:", obj.docstring.value)
