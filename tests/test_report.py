"""Tests for flatlab.report: executing notebooks and rendering the HTML report."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
pytest.importorskip("nbclient")
pytest.importorskip("nbconvert")

from flatlab.report import (  # noqa: E402
    NotebookExecutionError,
    ReportError,
    build_report,
    describe_notebook,
    main,
    paper_items,
)

new_md, new_code = nbformat.v4.new_markdown_cell, nbformat.v4.new_code_cell


def _write(path: Path, *cells) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(nbformat.v4.new_notebook(cells=list(cells)), path)
    return path


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """Two small notebooks rendered once for all the success-path tests."""
    root = tmp_path_factory.mktemp("report")
    nb_dir = root / "nbdir-cwd-check"
    first = _write(
        nb_dir / "01-a.ipynb",
        new_md("# Alpha *notebook*\n\nFirst [summary](https://example.org) with `code`.\n\nMore."),
        new_code("print(sum(range(1000)))"),
        new_md("See [the second](02-b.ipynb#Setup) and [elsewhere](99-missing.ipynb)."),
    )
    _write(
        nb_dir / "02-b.ipynb",
        new_md("# Beta\n\n## Setup"),
        new_md("Second summary."),
        new_code("# NBVAL_IGNORE_OUTPUT\nfrom pathlib import Path\nprint(Path.cwd().name.upper())"),
        new_md("## Figs. 7 and 8 (reproduced): errors\n\n$$x = 1$$"),
        new_md("### Table 2"),
    )
    _write(nb_dir / "scratch.ipynb", new_code("raise RuntimeError('not a numbered notebook')"))
    before = first.read_bytes()
    written = build_report(nb_dir, root / "out", timeout=120)
    return root / "out", written, first, before


def test_pages_and_index_in_order(built):
    out, written, _, _ = built
    assert [p.name for p in written] == ["01-a.html", "02-b.html", "index.html"]
    assert sorted(p.name for p in out.iterdir()) == [
        "01-a.html",
        "02-b.html",
        "index.html",
        "mathjax",
    ]
    assert (out / "mathjax" / "tex-svg-full.js").stat().st_size > 100_000
    index = (out / "index.html").read_text(encoding="utf-8")
    links = re.findall(r'<li><a href="([^"]+)">([^<]+)</a>', index)
    assert links == [("01-a.html", "Alpha notebook"), ("02-b.html", "Beta")]
    assert "First summary with code." in index
    assert "Second summary." in index
    assert index.index("First summary") < index.index("Second summary")
    assert "More." not in index  # only the first paragraph


def test_pages_contain_executed_output(built):
    out, _, _, _ = built
    assert "499500" in (out / "01-a.html").read_text(encoding="utf-8")
    # cells run with the notebook's folder as working directory
    assert "NBDIR-CWD-CHECK" in (out / "02-b.html").read_text(encoding="utf-8")


def test_source_notebook_not_rewritten(built):
    _, _, first, before = built
    assert first.read_bytes() == before
    assert all(not c.get("outputs") for c in nbformat.read(first, as_version=4).cells)


def test_describe_notebook_without_kernel():
    long = " ".join(["word"] * 100)
    nb = nbformat.v4.new_notebook(
        cells=[new_code("x = 1"), new_md(f"Intro\n\n# The **Title**\n\n> {long}")]
    )
    title, summary = describe_notebook(nb)
    assert title == "The Title"
    assert summary == long  # one long sentence is kept whole, never cut


def test_summary_is_the_whole_paragraph_and_shortening_keeps_sentences():
    from flatlab.report import _shorten

    first = "The first sentence cites eqs. 8-12 and Fig. 5 of Sect. 3 without ending. "
    body = first + " ".join(f"Sentence {i} has some words in it." for i in range(40))
    nb = nbformat.v4.new_notebook(cells=[new_md(f"# T\n\n{body[:500]}\nwrapped.\n\nNext.")])
    assert describe_notebook(nb)[1] == " ".join((body[:500] + " wrapped.").split())
    summary = _shorten(body, 400)
    assert summary.startswith(first.strip())
    assert summary.endswith(".") and len(summary) <= 400
    assert summary in body and len(summary) < len(body)
    # every kept sentence is complete: the next character in the source starts a sentence
    assert body[len(summary) :].lstrip()[0].isupper()


def test_paper_items():
    assert paper_items("Fig. 3 (reproduced): open loop") == ["Fig. 3"]
    assert paper_items("Figs. 7 and 8 (reproduced): errors") == ["Fig. 7", "Fig. 8"]
    assert paper_items("Figs. 5-10 and Table 2") == [f"Fig. {i}" for i in range(5, 11)] + [
        "Table 2"
    ]
    assert paper_items("Tables 1, 2: rows") == ["Table 1", "Table 2"]
    assert paper_items("The heading at rest") == []
    untitled = nbformat.v4.new_notebook(cells=[new_md("no heading here")])
    assert describe_notebook(untitled, fallback="03-x") == ("03-x", "")


def test_failing_notebook_fails_without_partial_report(tmp_path, capsys):
    nb_dir = tmp_path / "nbs"
    _write(nb_dir / "01-ok.ipynb", new_md("# Ok"), new_code("print('fine')"))
    bad = _write(
        nb_dir / "02-bad.ipynb",
        new_md("# Bad"),
        new_code("x = 1"),
        new_code("raise ValueError('boom 17')"),
        new_code("print('never')"),
    )
    out = tmp_path / "out"
    with pytest.raises(NotebookExecutionError) as info:
        build_report(nb_dir, out, timeout=120)
    message = str(info.value)
    assert "02-bad.ipynb" in message
    assert "cell 2" in message
    assert "ValueError: boom 17" in message
    assert info.value.notebook == bad and info.value.cell_index == 2
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["nbs"]  # scratch folder removed

    (bad.parent / "01-ok.ipynb").unlink()
    assert main(["--notebooks", str(nb_dir), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "02-bad.ipynb" in err and "cell 2" in err and "ValueError: boom 17" in err
    assert "Traceback" not in err
    assert not (out / "index.html").exists()


def test_missing_or_empty_notebooks_dir_exits_2(tmp_path, capsys):
    out = tmp_path / "out"
    missing = tmp_path / "nope"
    assert main(["--notebooks", str(missing), "--out", str(out)]) == 2
    assert str(missing) in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "notes.ipynb").write_text("{}")  # not an NN-*.ipynb notebook
    assert main(["--notebooks", str(empty), "--out", str(out)]) == 2
    assert "no notebooks" in capsys.readouterr().err
    assert not out.exists()
    with pytest.raises(ReportError):
        build_report(missing, out)


def test_pages_link_index_neighbours_and_sections(built):
    out, _, _, _ = built
    first = (out / "01-a.html").read_text(encoding="utf-8")
    second = (out / "02-b.html").read_text(encoding="utf-8")
    assert 'rel="index" href="index.html"' in first
    assert 'rel="next" href="02-b.html"' in first and 'rel="previous"' not in first
    assert 'rel="previous" href="01-a.html"' in second and 'rel="next"' not in second
    toc = re.search(r'<details class="flatlab-toc".*?</details>', second, flags=re.S).group(0)
    anchors = re.findall(r'href="#([^"]+)"', toc)
    assert len(anchors) == 3  # Setup, the figure section, Table 2 (the title is not listed)
    for anchor in anchors:
        assert f'id="{anchor}"' in second
    index = (out / "index.html").read_text(encoding="utf-8")
    figs = re.findall(r'<a href="02-b.html#([^"]+)">((?:Fig|Table)[^<]*)</a>', index)
    assert {label for _, label in figs} == {"Fig. 7", "Fig. 8", "Table 2"}
    for anchor, _ in figs:
        assert f'id="{anchor}"' in second
    assert 'id="figure-map"' in index


def test_pages_are_offline_and_hide_test_markers(built):
    out, _, _, _ = built
    for name in ("01-a.html", "02-b.html"):
        page = (out / name).read_text(encoding="utf-8")
        scripts = re.findall(r"<script[^>]*\bsrc=\"([^\"]*)\"", page)
        assert scripts == ["mathjax/tex-svg-full.js"], scripts
        assert "MathJax.Hub" not in page  # the template's MathJax 2 block is gone
        assert not re.search(r'<link[^>]*href="https?:', page)
    assert "NBVAL" not in (out / "02-b.html").read_text(encoding="utf-8")
    index = (out / "index.html").read_text(encoding="utf-8")
    assert re.findall(r"<script[^>]*\bsrc=\"([^\"]*)\"", index) == ["mathjax/tex-svg-full.js"]


def test_summary_keeps_inline_maths_title_does_not():
    nb = nbformat.v4.new_notebook(
        cells=[
            new_md("# Gains $\\rho_0$\n\nThe error obeys $\\ddot e + \\rho_1 \\dot e = 0$, *so*.")
        ]
    )
    title, summary = describe_notebook(nb)
    assert title == "Gains rho_0"
    assert summary == "The error obeys $\\ddot e + \\rho_1 \\dot e = 0$, so."


def test_notebook_links_point_at_pages(built):
    out, _, _, _ = built
    page = (out / "01-a.html").read_text(encoding="utf-8")
    assert 'href="02-b.html#Setup"' in page
    assert 'href="99-missing.ipynb"' in page  # not a page of this report: left alone


def test_reading_order_markdown(built):
    from flatlab.report import reading_order_markdown

    _, _, first, _ = built
    table = reading_order_markdown(first.parent).splitlines()
    assert table[2].startswith("| [Alpha notebook](01-a.ipynb) | First summary with code.")
    assert table[3].startswith("| [Beta](02-b.ipynb) | Second summary.")
    assert len(table) == 4


def test_widget_views_and_state_left_out_of_pages():
    from flatlab.report import _for_readers

    cell = new_code("# NBVAL_IGNORE_OUTPUT\ndisplay(slider)\n#   NBVAL_SKIP extra words")
    view = {"model_id": "abc", "version_major": 2, "version_minor": 0}
    cell.outputs = [
        nbformat.v4.new_output(
            "display_data",
            data={"application/vnd.jupyter.widget-view+json": view, "text/plain": "IntSlider()"},
        )
    ]
    nb = nbformat.v4.new_notebook(cells=[cell])
    nb.metadata["widgets"] = {"application/vnd.jupyter.widget-state+json": {"state": {}}}
    page = _for_readers(nb)
    assert "widgets" not in page.metadata and "widgets" in nb.metadata  # a copy is changed
    assert page.cells[0].source == "display(slider)\n"
    (out,) = page.cells[0].outputs
    assert list(out["data"]) == ["text/html"] and "Jupyter" in out["data"]["text/html"]


def test_kernels_are_shut_down(built):
    psutil = pytest.importorskip("psutil")
    kernels = [
        p
        for p in psutil.Process().children(recursive=True)
        if any("ipykernel" in part for part in p.cmdline())
    ]
    assert kernels == []  # each notebook's kernel stops when its notebook is done
