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


CARD = re.compile(r'<p class="flatlab-card-title"><a href="([^"]+)">([^<]+)</a></p>')


def test_pages_and_index_in_order(built):
    out, written, _, _ = built
    assert [p.name for p in written] == ["01-a.html", "02-b.html", "index.html"]
    assert sorted(p.name for p in out.iterdir()) == [
        ".flatlab_report.json",
        "01-a.html",
        "02-b.html",
        "index.html",
        "mathjax",
    ]  # no figures/: neither notebook draws one
    assert (out / "mathjax" / "tex-svg-full.js").stat().st_size > 100_000
    index = (out / "index.html").read_text(encoding="utf-8")
    links = CARD.findall(index)
    assert links == [("01-a.html", "01 · Alpha notebook"), ("02-b.html", "02 · Beta")]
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


def test_failing_notebook_keeps_the_pages_before_it(tmp_path, capsys):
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
    # the page of the notebook that ran is there, whole; the failing one has none
    assert "fine" in (out / "01-ok.html").read_text(encoding="utf-8")
    assert not (out / "02-bad.html").exists()
    index = (out / "index.html").read_text(encoding="utf-8")
    assert CARD.findall(index) == [("01-ok.html", "01 · Ok")]
    assert "failed at cell 2 in the last run" in index
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]  # nothing half-written
    assert sorted(p.name for p in tmp_path.iterdir()) == ["nbs", "out"]

    (bad.parent / "01-ok.ipynb").unlink()
    out2 = tmp_path / "out2"
    assert main(["--notebooks", str(nb_dir), "--out", str(out2)]) == 1
    err = capsys.readouterr().err
    assert "02-bad.ipynb" in err and "cell 2" in err and "ValueError: boom 17" in err
    assert "Traceback" not in err
    assert not (out2 / "02-bad.html").exists()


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
    assert 'id="Figure-map"' in index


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
    assert table[2].startswith("| [01 · Alpha notebook](01-a.ipynb) | First summary with code.")
    assert table[3].startswith("| [02 · Beta](02-b.ipynb) | Second summary.")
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


# --- the front page, thumbnails, numbering, pages as they go, the record --------------------
# These run the report with the notebooks' stored outputs instead of a kernel (``_execute``
# replaced), so each takes a fraction of a second; the tests above execute for real.


def _png(colour: str, width: int, height: int) -> str:
    import base64
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.new("RGB", (width, height), colour).save(buf, "PNG")
    return base64.b64encode(buf.getvalue()).decode()


def _figure_cell(*images):
    cell = new_code("plt.show()")
    cell.outputs = [
        nbformat.v4.new_output("display_data", data={"image/png": img, "text/plain": "<Figure>"})
        for img in images
    ]
    return cell


@pytest.fixture
def stored(monkeypatch):
    """Run the report on the notebooks as stored; returns the (path, timeout) of each run."""
    import flatlab.report as report

    calls = []

    def fake(path, timeout):
        calls.append((Path(path), timeout))
        return nbformat.read(path, as_version=4)

    monkeypatch.setattr(report, "_execute", fake)
    return calls


def _site(nb_dir: Path) -> None:
    red, blue, green = _png("red", 800, 400), _png("blue", 800, 400), _png("#00c000", 900, 300)
    _write(nb_dir / "00-start.ipynb", new_md("# 00 · Start\n\nRun me first."),
           _figure_cell(red, blue))  # fmt: skip
    _write(
        nb_dir / "01-overview.ipynb",
        new_md("# 01 · Overview\n\nThe index of the notebooks."),
        new_md("## The problem\n\nThree robots, $\\dot x = v\\cos\\theta$."),
        new_md("## The pipeline\n\n| step | module |\n| --- | --- |\n| plan | `trajectory` |"),
        new_md("## The notebooks, in reading order\n\nA table."),
        _figure_cell(green),
        new_md("## Later on\n\nNot for the front page."),
    )
    _write(nb_dir / "14-compare.ipynb", new_md("# Controller comparison\n\nNo number here."),
           new_md("## Fig. 3 again"), new_code("x = 1"))  # fmt: skip
    _write(nb_dir / "15-next.ipynb", new_md("# 15 · Next\n\nThe last one."))


def test_numbered_title():
    from flatlab.report import numbered_title

    assert numbered_title("Controller comparison", "14-controller-comparison") == (
        "14 · Controller comparison"
    )
    assert numbered_title("14 · Controller comparison", "14-x") == "14 · Controller comparison"
    assert numbered_title("140 things", "14-x") == "14 · 140 things"
    assert numbered_title("Notes", "notes") == "Notes"


def test_front_page_overview_thumbnails_and_numbers(tmp_path, stored):
    from PIL import Image

    from flatlab.report import PAPER_TITLE

    nb_dir, out = tmp_path / "nbs", tmp_path / "site"
    _site(nb_dir)
    build_report(nb_dir, out)
    index = (out / "index.html").read_text(encoding="utf-8")
    assert CARD.findall(index) == [
        ("00-start.html", "00 · Start"),
        ("01-overview.html", "01 · Overview"),
        ("14-compare.html", "14 · Controller comparison"),
        ("15-next.html", "15 · Next"),
    ]
    # the overview's sections up to its reading order, not after it; the paper by its title
    assert 'id="The-problem"' in index and 'id="The-pipeline"' in index
    assert "<td><code>trajectory</code></td>" in index  # its table rendered as HTML
    assert "Not for the front page" not in index and "A table." not in index
    assert PAPER_TITLE in index
    # one thumbnail per page that has a figure: its first one, scaled to 560 px
    thumbs = re.findall(r'<li class="flatlab-card" id="card-([^"]+)">(.*?)</li>', index, re.S)
    srcs = {stem: re.findall(r'<img src="([^"]+)"', card) for stem, card in thumbs}
    assert srcs == {
        "00-start": ["figures/00-start.png"],
        "01-overview": ["figures/01-overview.png"],
        "14-compare": [],
        "15-next": [],
    }
    assert "no figure" in dict(thumbs)["14-compare"]
    with Image.open(out / "figures/00-start.png") as im:
        assert im.size == (560, 280)
        assert im.convert("RGB").getpixel((280, 140)) == (255, 0, 0)  # the red one, not blue
    with Image.open(out / "figures/01-overview.png") as im:
        assert im.convert("RGB").getpixel((100, 50)) == (0, 192, 0)
    # the overview's first figure, whole, heads the page
    assert '<img src="figures/01-overview-full.png"' in index
    with Image.open(out / "figures/01-overview-full.png") as im:
        assert im.size == (900, 300)
    # the number is everywhere a title is: the page's heading and title, its neighbours' links
    page14 = (out / "14-compare.html").read_text(encoding="utf-8")
    assert "<title>14 · Controller comparison</title>" in page14
    assert re.search(r"<h1 [^>]*>14 · Controller comparison", page14)
    assert "previous: 14 · Controller comparison" in (out / "15-next.html").read_text("utf-8")
    assert '<a href="14-compare.html#Fig.-3-again">Fig. 3</a>' in index
    # nothing on the front page points outside the folder, and every local file it names exists
    for ref in re.findall(r'(?:src|href)="([^"#]+)', index):
        assert not re.match(r"[a-z]+:|/", ref), ref
        assert (out / ref).is_file(), ref


def test_pages_are_written_as_each_notebook_finishes(tmp_path, monkeypatch):
    import flatlab.report as report

    nb_dir, out = tmp_path / "nbs", tmp_path / "site"
    _site(nb_dir)
    seen = {}

    def fake(path, timeout):  # what a reader of the folder sees while each notebook runs
        index = (out / "index.html").read_text(encoding="utf-8")
        seen[Path(path).stem] = (sorted(p.name for p in out.glob("*.html")), index)
        return nbformat.read(path, as_version=4)

    monkeypatch.setattr(report, "_execute", fake)
    messages = []
    build_report(nb_dir, out, progress=messages.append)
    pages, index = seen["14-compare"]
    assert pages == ["00-start.html", "01-overview.html", "index.html"]
    assert CARD.findall(index) == [("00-start.html", "00 · Start"),
                                   ("01-overview.html", "01 · Overview")]  # fmt: skip
    card14 = re.search(r'id="card-14-compare">.*?</li>', index, re.S).group(0)
    assert "running now" in card14
    assert "not rendered yet" in re.search(r'id="card-15-next">.*?</li>', index, re.S).group(0)
    assert seen["00-start"][0] == ["index.html"]
    # a line before and after each notebook (with its time), and the total
    assert len(messages) == 2 * 4 + 1
    assert messages[0] == "[1/4] 00-start.ipynb: executing"
    assert re.fullmatch(r"\[1/4\] 00-start\.ipynb: \d+\.\d s, wrote .*00-start\.html", messages[1])
    assert re.fullmatch(r"4 notebook\(s\) in \d+\.\d s", messages[-1])


def test_main_prints_the_total_time(tmp_path, stored, capsys):
    nb_dir = tmp_path / "nbs"
    _write(nb_dir / "01-a.ipynb", new_md("# A"))
    assert main(["--notebooks", str(nb_dir), "--out", str(tmp_path / "site")]) == 0
    out, err = capsys.readouterr()
    assert re.fullmatch(r"wrote 1 notebook page\(s\) and .*index\.html in \d+\.\d s\n", out)
    assert re.search(r"report: \[1/1\] 01-a\.ipynb: \d+\.\d s", err)


def test_quiet_report_prints_only_the_final_line(tmp_path, stored, capsys):
    from flatlab.cli import main as cli_main

    nb_dir = tmp_path / "nbs"
    _write(nb_dir / "01-a.ipynb", new_md("# A"))
    _write(nb_dir / "02-b.ipynb", new_md("# B"))
    argv = ["report", "--notebooks", str(nb_dir), "--out", str(tmp_path / "site")]
    assert cli_main([*argv, "--quiet"]) == 0
    out, err = capsys.readouterr()
    assert err == ""  # no line per notebook
    assert re.fullmatch(r"wrote 2 notebook page\(s\) and .*index\.html in \d+\.\d s\n", out)
    assert cli_main(argv) == 0  # without --quiet: a line per notebook and the total
    err = capsys.readouterr().err
    assert len(re.findall(r"^report: \[\d/2\] .*: \d+\.\d s", err, re.M)) == 2


def test_report_replaces_only_its_own_files(tmp_path, stored, capsys):
    nb_dir, out = tmp_path / "nbs", tmp_path / "site"
    _site(nb_dir)
    out.mkdir()
    (out / "index.html").write_text("my own front page")
    with pytest.raises(ReportError, match="index.html was not written there by the report"):
        build_report(nb_dir, out)
    assert stored == []  # refused before anything ran
    assert (out / "index.html").read_text() == "my own front page"
    assert main(["--notebooks", str(nb_dir), "--out", str(out)]) == 2
    assert "index.html" in capsys.readouterr().err

    (out / "index.html").unlink()
    (out / "notes.txt").write_text("keep me")
    build_report(nb_dir, out)
    build_report(nb_dir, out)  # its own files from the last run are replaced
    assert (out / "notes.txt").read_text() == "keep me"
    assert len(stored) == 8
    page = out / "01-overview.html"
    page.write_text(page.read_text(encoding="utf-8") + "<!-- my edit -->", encoding="utf-8")
    with pytest.raises(ReportError, match="01-overview.html was not written there"):
        build_report(nb_dir, out)  # changed since: no longer the report's file
    assert len(stored) == 8 and page.read_text(encoding="utf-8").endswith("<!-- my edit -->")


def test_folder_of_an_older_report_is_taken_over(tmp_path, stored):
    nb_dir, out = tmp_path / "nbs", tmp_path / "site"
    _write(nb_dir / "01-a.ipynb", new_md("# A"))
    out.mkdir()  # pages written before the record existed: recognised by their navigation bar
    (out / "01-a.html").write_text('<nav class="flatlab-nav"><a rel="index" href="index.html">')
    (out / "index.html").write_text("<title>flatlab notebooks</title><h1>flatlab notebooks</h1>")
    (out / "mathjax").mkdir()
    (out / "mathjax" / "tex-svg-full.js").write_text("an older MathJax")
    build_report(nb_dir, out)
    assert (out / "mathjax" / "tex-svg-full.js").stat().st_size > 100_000
    assert CARD.findall((out / "index.html").read_text("utf-8")) == [("01-a.html", "01 · A")]
    (out / "02-b.html").write_text("<html>a page of mine</html>")
    _write(nb_dir / "02-b.ipynb", new_md("# B"))
    with pytest.raises(ReportError, match="02-b.html"):
        build_report(nb_dir, out)  # with a record, only recorded files are the report's
    other = tmp_path / "other"  # without a record, a MathJax of unknown origin is not taken
    (other / "mathjax").mkdir(parents=True)
    (other / "mathjax" / "tex-svg-full.js").write_text("someone's MathJax")
    with pytest.raises(ReportError, match="tex-svg-full.js"):
        build_report(nb_dir, other)


def test_cli_report_timeout(tmp_path, stored, capsys):
    from flatlab.cli import main as cli_main

    nb_dir = tmp_path / "nbs"
    _write(nb_dir / "01-a.ipynb", new_md("# A"))
    argv = ["report", "--notebooks", str(nb_dir), "--out", str(tmp_path / "site")]
    assert cli_main([*argv, "--timeout", "7"]) == 0
    assert stored == [(nb_dir / "01-a.ipynb", 7)]
    capsys.readouterr()
    assert cli_main([*argv, "--timeout", "0"]) == 2
    err = capsys.readouterr().err
    assert err == "flatlab: error: --timeout: must be a whole number of seconds > 0, got 0\n"
    assert len(stored) == 1


def test_an_interrupted_run_says_so_on_the_front_page(tmp_path, monkeypatch):
    import flatlab.report as report

    nb_dir, out = tmp_path / "nbs", tmp_path / "site"
    _site(nb_dir)

    def fake(path, timeout):
        if Path(path).stem == "14-compare":
            raise KeyboardInterrupt
        return nbformat.read(path, as_version=4)

    monkeypatch.setattr(report, "_execute", fake)
    with pytest.raises(KeyboardInterrupt):
        build_report(nb_dir, out)
    index = (out / "index.html").read_text(encoding="utf-8")
    card = re.search(r'id="card-14-compare">.*?</li>', index, re.S).group(0)
    assert "stopped before it finished" in card and "running now" not in index
    assert (out / "01-overview.html").is_file() and not (out / "14-compare.html").exists()
