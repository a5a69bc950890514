"""Names in the panel's markdown are text: HTML and markdown in them are shown, never interpreted."""

from __future__ import annotations

from annotator.progress import Progress, SceneProgress
from viewer import markup

EVIL = '<iframe srcdoc="<script>alert(1)</script>">.tif'


def test_text_leaves_no_markup():
    out = markup.text(EVIL + " **bold** [x](javascript:1) | a\nb")
    assert "<" not in out and ">" not in out and '"' not in out
    assert "**" not in out and "](" not in out and "\n" not in out
    assert "&lt;iframe" in out and "\\|" in out


def test_tables_and_headline_escape_names():
    p = Progress(target=10, scenes=[SceneProgress(EVIL, 1, 4)], operators={"<b>x</b>": 1})
    for md in (markup.scenes_table(p, 0), markup.operators_table(p), markup.headline(p, "<b>x</b>", 0)):
        assert "<iframe" not in md and "<b>" not in md
    assert "&lt;iframe" in markup.scenes_table(p)


def test_a_guide_keeps_markdown_but_not_html():
    out = markup.markdown_without_html("# Rules\n\n**feasible**: <script>x</script>")
    assert out.startswith("# Rules") and "**feasible**" in out
    assert "<script>" not in out and "&lt;script&gt;" in out
