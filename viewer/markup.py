"""Everything the panel shows as markdown is built here, and names in it are always data.

viser renders markdown with raw HTML enabled (script included), so every string that comes from
outside the code (operator, scene, model names, notes, a guideline file) passes through
:func:`text` (shown literally) or :func:`markdown_without_html` (markdown kept, HTML shown as
text) before it reaches a markdown or HTML element. Plain-text elements (dropdown options, text
fields, notifications, button labels) show their strings as text and need no escaping.
"""

from __future__ import annotations

from annotator.progress import Progress
from annotator.session import RATE_MIN_LABELS, RATE_MIN_SPAN_S

_HTML = {"<": "&lt;", ">": "&gt;", "&": "&amp;", '"': "&quot;", "'": "&#39;"}
_PUNCTUATION = set("!#$%()*+,-./:;=?@[\\]^_`{|}~")


def text(value: object) -> str:
    """``str(value)`` as markdown that renders as exactly that text: HTML characters become
    entities, markdown punctuation is backslash-escaped, line breaks become spaces."""
    out = []
    for ch in str(value):
        if ch in _HTML:
            out.append(_HTML[ch])
        elif ch in _PUNCTUATION:
            out.append("\\" + ch)
        elif ch in "\r\n\t":
            out.append(" ")
        else:
            out.append(ch)
    return "".join(out)


def markdown_without_html(source: str) -> str:
    """Markdown kept as markdown, but any raw HTML in it shown as text (a guideline file)."""
    return source.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def headline(p: Progress, operator: str, scene: int | None = None) -> str:
    """Progress against the target, this scene, and this session's decisions and rate (the rate
    once it is known: ``annotator.session.RATE_MIN_LABELS`` labels over ``RATE_MIN_SPAN_S``)."""
    left = p.hours_left()
    if p.rate_per_hour > 0:
        rate = f"{p.rate_per_hour:.0f} / h" + (f" · {left:.1f} h to go at this rate" if left is not None else "")
    else:
        rate = f"rate after {RATE_MIN_LABELS} labels, {RATE_MIN_SPAN_S / 60:.0f} min"
    skips = f" + {_count(p.session_skips, 'skip')}" if p.session_skips else ""
    here = ""
    if scene is not None and p.scenes[scene].candidates is not None:
        s = p.scenes[scene]
        here = f" · this scene {s.labelled} / {s.candidates}"
    who = text(operator) if operator else "*no operator*"
    share = 100 * p.total_labelled / max(p.target, 1)
    return (
        f"**{p.total_labelled:,} / {p.target:,}** labelled ({share:.1f} %){here}  \n"
        f"{who}: {_count(p.session_labels, 'label')}{skips} this session · {rate}"
    )


def _count(n: int, noun: str) -> str:
    """``1 label``, ``2 labels``."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def scenes_table(p: Progress, current: int | None = None) -> str:
    rows = ["| | scene | labelled |", "|---|---|---|"]
    for i, s in enumerate(p.scenes):
        mark = "▶" if i == current else ""
        if s.error is not None:
            done = "⚠ cannot load"
        elif s.candidates is None:
            done = "not sampled yet"
        else:
            done = f"{s.labelled} / {s.candidates}"
        rows.append(f"| {mark} | {text(s.name)} | {done} |")
    return "\n".join(rows)


def operators_table(p: Progress) -> str:
    if not p.operators and not p.skips:
        return "*no labels yet*"
    rows = ["| operator | labels | skips |", "|---|---|---|"]
    names = sorted(set(p.operators) | set(p.skips), key=lambda name: (-p.operators.get(name, 0), name))
    rows += [f"| {text(name)} | {p.operators.get(name, 0)} | {p.skips.get(name, 0)} |" for name in names]
    return "\n".join(rows)
