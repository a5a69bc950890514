"""mkdocs hook: reference pages generated at build time from the code that owns them.

``reference/evaluate-rows.md`` is :func:`sim.evaluate.rows.schema_markdown`: the rows schema of
``binpick evaluate-sim --rows`` written once, in the row records' field docstrings. Nothing is
written into ``docs/``.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def evaluate_rows_page() -> str:
    """The markdown of ``reference/evaluate-rows.md``."""
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    from sim.evaluate.rows import schema_markdown

    note = "*Generated when the site is built, from the row records in `sim/evaluate/rows.py`.*\n\n"
    title, _, rest = schema_markdown().partition("\n")
    return f"{title}\n\n{note}{rest.lstrip()}"


def on_files(files, config):
    """Add the generated reference pages."""
    from mkdocs.structure.files import File

    files.append(File.generated(config, "reference/evaluate-rows.md", content=evaluate_rows_page()))
    return files
