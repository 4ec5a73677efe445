"""mkdocs hook: ``<!-- docstring: package.attr -->`` in a page becomes that object's docstring.

mkdocstrings reads sources statically, and there ``quad_formation_env.parallel_env`` is the
submodule, not the factory function that shadows it at import time; this hook renders what
``help(quad_formation_env.parallel_env)`` prints, as markdown.
"""

from __future__ import annotations

import importlib
import inspect
import re

MARKER = re.compile(r"<!--\s*docstring:\s*([\w.]+)\s*-->")


def _docstring(dotted: str) -> str:
    module, _, attr = dotted.rpartition(".")
    obj = getattr(importlib.import_module(module), attr)
    doc = inspect.getdoc(obj)
    if not doc:
        raise ValueError(f"{dotted} has no docstring")
    return doc


def on_page_markdown(markdown: str, **_kwargs) -> str:
    return MARKER.sub(lambda m: _docstring(m.group(1)), markdown)
