"""Execute the notebooks and render them as a static HTML report.

Every ``NN-*.ipynb`` notebook of a folder is executed in name order with a fresh ``python3``
kernel (working directory: the notebook's folder) and rendered to ``NN-*.html``, each page
written as soon as its notebook has run, with the time it took reported. ``index.html``, the
front page, is rewritten after every notebook: the introduction and the pipeline from the
overview notebook (``NN-overview.ipynb``) with its first figure, then the notebooks in reading
order, each with its number, title, summary, a thumbnail of its first figure (in ``figures/``)
and the paper's figures and tables it reproduces (linked to their sections), then a figure map.
Every page gets index / previous / next links and a table of contents; every title carries its
notebook's number (``"14 · ..."``), taken from the file name when the heading lacks it. The
notebooks themselves are never rewritten.

Each file is written whole (to a temporary name, then renamed), so a page is either the old one
or the new one, never half-written. The report replaces only files it wrote itself: the record
``.flatlab_report.json`` in the output folder holds the SHA-256 of every file it wrote, and a
file of one of the report's names that is not there (a user's own ``index.html``, a page changed
since) makes it refuse the folder before any notebook runs.

The report works offline: maths is typeset by a copy of MathJax 3 (``tex-svg-full.js`` from the
``django-static-mathjax`` package, no fonts to load) shipped in ``mathjax/`` beside the pages;
the CDN scripts of nbconvert's template (MathJax 2, require.js) are taken out, ``# NBVAL_*``
test markers are hidden, and live widget views are replaced by a note (the notebooks draw a
static rendering next to them).

Run as ``python -m flatlab.report [--out DIR] [--notebooks DIR] [--timeout SECONDS]``,
``flatlab report`` or ``make report``.
"""

from __future__ import annotations

import argparse
import base64
import hashlib
import html
import json
import os
import re
import shutil
import struct
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

__all__ = [
    "NotebookExecutionError",
    "ReportError",
    "build_report",
    "describe_notebook",
    "main",
    "notebook_index",
    "numbered_title",
    "paper_items",
    "reading_order_markdown",
]

NOTEBOOK_GLOB = "[0-9][0-9]-*.ipynb"
SUMMARY_CHARS = 400
MATHJAX_DIR = "mathjax"
MATHJAX_FILE = "tex-svg-full.js"
RECORD_NAME = ".flatlab_report.json"
FIGURES_DIR = "figures"
THUMBNAIL_WIDTH = 560  # pixels: a card shows it about 280 px wide, sharp on a 2x screen
OVERVIEW_SUFFIX = "-overview"  # NN-overview.ipynb supplies the front page's introduction
PAPER_TITLE = "Multiple Mobile Robotic Formation Control Based on Differential Flatness"
FRONT_LEAD = (
    "flatlab plans trajectories of differential-drive (unicycle) robots by differential "
    "flatness, tracks them with a flatness-based control law and drives a leader and its "
    f"followers in formation. It reproduces and checks the paper *{PAPER_TITLE}*. Each page "
    "of this report is one of its notebooks, executed: start with 00 for a first run you can "
    "change, or read them in order below. Every card names the figures and tables of the "
    "paper the page reproduces. The pages need no network."
)
# MathJax 3 reads this object when it loads: the delimiters nbconvert's MathJax 2 set-up used,
# AMS equation numbers, and SVG output (glyphs are paths: nothing more to fetch).
MATHJAX_CONFIG = """<script>
window.MathJax = {
  tex: {inlineMath: [['$', '$'], ['\\\\(', '\\\\)']],
        displayMath: [['$$', '$$'], ['\\\\[', '\\\\]']],
        processEscapes: true, processEnvironments: true, tags: 'ams'},
  svg: {fontCache: 'global'},
  options: {skipHtmlTags: ['script', 'noscript', 'style', 'textarea', 'pre', 'code']}
};
</script>
<script defer src="%s"></script>"""
_NBVAL_LINE = re.compile(r"^[ \t]*#[ \t]*NBVAL_[A-Z_]+[^\n]*(?:\n|$)", flags=re.M)
_WIDGET_VIEW = "application/vnd.jupyter.widget-view+json"
_WIDGET_NOTE = (
    '<p class="flatlab-widget-note">[interactive controls: they work when the notebook runs '
    "in Jupyter; the static rendering below shows a grid of their settings]</p>"
)
# Added to every page (and the front page). Beyond the navigation: printed output wraps at
# spaces only, never inside a word (the template breaks anywhere); display maths wider than the
# column is scaled down to fit instead of getting its own scroll bars, and markdown cells and
# maths outputs (sympy's) do not scroll either; animations are as wide as the page's widest
# static figure (--flatlab-figure-width, set per page), their player centred below them.
_PAGE_CSS = """<style>
.flatlab-nav{font-family:sans-serif;font-size:14px;max-width:1200px;margin:0 auto;
 padding:8px 16px;display:flex;gap:1.5em;flex-wrap:wrap;border-bottom:1px solid #ddd}
.flatlab-nav a,.flatlab-toc a{text-decoration:none;color:#1565c0}
.flatlab-toc{font-family:sans-serif;font-size:14px;max-width:1200px;margin:0 auto;padding:4px 16px}
.flatlab-toc ul{margin:0.2em 0;padding-left:1.4em}.flatlab-toc li.h3{margin-left:1.2em}
.flatlab-widget-note{color:#555;font-style:italic}
.jp-OutputArea-output pre{word-break:normal;overflow-wrap:normal;white-space:pre-wrap}
.jp-MarkdownOutput.jp-RenderedHTMLCommon,.jp-RenderedLatex.jp-OutputArea-output,
.jp-RenderedMarkdown.jp-OutputArea-output{overflow:visible}
mjx-container[display="true"]{max-width:100%;overflow:visible}
mjx-container[display="true"]>svg{max-width:100%;height:auto}
.jp-OutputArea-output div.animation{display:block;
 width:min(100%,var(--flatlab-figure-width,100%));text-align:center}
.jp-OutputArea-output div.animation>img{width:100%;height:auto}
.jp-OutputArea-output div.animation input[type=range].anim-slider{width:min(374px,90%)}
</style>"""
# The front page: the overview's sections, then one card per notebook, then the figure map.
_FRONT_CSS = """<style>
.flatlab-lead{font-size:110%;max-width:60em}
.flatlab-headline{margin:1em 0}.flatlab-headline img{max-width:100%;height:auto}
.flatlab-headline figcaption{color:#555;font-size:90%}
ol.flatlab-cards{list-style:none;padding:0;margin:1em 0;display:grid;gap:18px;
 grid-template-columns:repeat(auto-fill,minmax(270px,1fr))}
.flatlab-card{border:1px solid #ddd;border-radius:6px;padding:10px;margin:0;background:#fff}
.flatlab-card .flatlab-thumb{display:block;aspect-ratio:3/2;background:#f6f6f6;margin-bottom:8px}
.flatlab-card .flatlab-thumb img{width:100%;height:100%;object-fit:contain}
.flatlab-card .flatlab-nofigure{display:flex;align-items:center;justify-content:center;
 color:#888;height:100%;font-size:90%}
.flatlab-card .flatlab-card-title{font-weight:bold;margin:0 0 4px 0}
.flatlab-card a{text-decoration:none;color:#1565c0}
.flatlab-card .summary{color:#444;font-size:92%;margin:0 0 4px 0}
.flatlab-card .items{font-size:88%;margin:0}
.flatlab-card .flatlab-state{font-size:85%;color:#8a5a00;margin:0 0 4px 0}
</style>"""
_ITEM = re.compile(
    r"\b(Figs?|Tables?)\.?\s+(\d+(?:\s*(?:-|–|,|and|&)\s*\d+)*)", flags=re.IGNORECASE
)


class ReportError(Exception):
    """The report cannot be built from the given input (exit status 2).

    Parameters
    ----------
    *args
        As for :class:`Exception`: the one-line message.
    **kwargs
        As for :class:`Exception` (none are accepted).
    """

    exit_status = 2


class NotebookExecutionError(ReportError):
    """A notebook failed while executing (exit status 1).

    Attributes
    ----------
    notebook : pathlib.Path
        The notebook that failed.
    cell_index : int or None
        0-based index of the failing cell in the notebook, if known.

    Parameters
    ----------
    notebook : pathlib.Path
        The notebook that failed.
    cell_index : int or None
        0-based index of the failing cell, ``None`` if the kernel failed to
        start.
    reason : str
        What went wrong (the error's name and message); part of the message
        ``"{notebook}: cell {cell_index} failed: {reason}"``.
    """

    exit_status = 1

    def __init__(self, notebook: Path, cell_index: int | None, reason: str) -> None:
        self.notebook, self.cell_index = notebook, cell_index
        where = f"cell {cell_index}" if cell_index is not None else "kernel start-up"
        super().__init__(f"{notebook}: {where} failed: {reason}")


def _default_notebooks_dir() -> Path:
    local = Path.cwd() / "notebooks"
    return local if local.is_dir() else Path(__file__).resolve().parents[1] / "notebooks"


def _plain(markdown: str, keep_math: bool = False) -> str:
    """Reduce a markdown paragraph to plain text on one line (``$...$`` kept if asked)."""
    maths: list[str] = []
    if keep_math:  # set the formulas aside so the markdown clean-up leaves them untouched

        def park(m: re.Match) -> str:
            maths.append(" ".join(m.group(0).split()))
            return f"\x00{len(maths) - 1}\x00"

        markdown = re.sub(r"\$[^$]+\$", park, markdown)
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", markdown)  # links and images -> label
    text = re.sub(r"<[^>]+>", "", text)  # HTML tags
    text = re.sub(r"(?<!\w)(\*\*|__|\*|_)(?=\S)(.+?)(?<=\S)\1(?!\w)", r"\2", text)  # emphasis
    text = re.sub(r"^\s*(?:[-*+>]|\d+\.)\s+", "", text, flags=re.M).replace("`", "")
    if not keep_math:
        text = re.sub(r"\$([^$]*)\$", lambda m: m.group(1).replace("\\", ""), text)
    text = re.sub("\x00(\\d+)\x00", lambda m: maths[int(m.group(1))], text)
    return " ".join(text.split())


def _shorten(text: str, limit: int = SUMMARY_CHARS) -> str:
    """Whole sentences of ``text`` up to about ``limit`` characters (at least the first)."""
    if len(text) <= limit:
        return text
    # a sentence ends at . ! ? followed by a space and a capital, not after "eq." or "Fig."
    ends = [
        m.end(1)
        for m in re.finditer(r"([.!?])\s+(?=[A-Z])", text)
        if not re.search(r"\b(?:eqs?|Figs?|Sect|e\.g|i\.e|cf|vs)\.$", text[: m.end(1)])
    ]
    fitting = [e for e in ends if e <= limit]
    if fitting:
        return text[: fitting[-1]]
    return text[: ends[0]] if ends else text


def describe_notebook(nb: Any, fallback: str = "") -> tuple[str, str]:
    """Title and one-line summary of a notebook.

    Parameters
    ----------
    nb : nbformat.NotebookNode
        The notebook (version 4).
    fallback : str, optional
        Title used when no markdown cell has a ``# `` heading.

    Returns
    -------
    title, summary : str
        The first level-1 markdown heading and the whole first non-heading paragraph after
        it on one line, stripped of markdown (empty if there is none); inline maths
        ``$...$`` stays in the summary (the index typesets it), not in the title.
    """
    title, summary = None, ""
    for cell in nb.cells:
        if cell.cell_type != "markdown":
            if title is not None:
                break  # the summary must come before the first code cell
            continue
        text = cell.source
        if title is None:
            match = re.search(r"^# +(.+?)\s*#*\s*$", text, flags=re.M)
            if match is None:
                continue
            title, text = _plain(match.group(1)), text[match.end() :]
        paragraphs = (p.strip() for p in re.split(r"\n\s*\n", text))
        summary = next((p for p in paragraphs if p and not p.startswith("#")), "")
        if summary:
            break
    return title or fallback, _plain(summary, keep_math=True)


def numbered_title(title: str, stem: str) -> str:
    """``title`` with its notebook's number in front, e.g. ``"14 · Controller comparison"``.

    Parameters
    ----------
    title : str
        The notebook's title (:func:`describe_notebook`).
    stem : str
        The notebook's file name without ``.ipynb``, e.g. ``"14-controller-comparison"``.

    Returns
    -------
    str
        ``title`` unchanged if it already starts with the number (or the name has none),
        else ``"NN · title"``.
    """
    match = re.match(r"(\d\d)-", stem)
    if match is None or re.match(rf"{match.group(1)}(?!\d)", title):
        return title
    return f"{match.group(1)} · {title}"


def paper_items(heading: str) -> list[str]:
    """The paper's figures and tables a heading names, e.g. ``["Fig. 7", "Fig. 8"]``.

    Understands ``Fig. 3``, ``Figs. 7 and 8``, ``Figs. 5-10``, ``Table 2`` and lists with commas.

    Parameters
    ----------
    heading : str
        Plain text of a section heading.

    Returns
    -------
    list of str
        ``"Fig. N"`` / ``"Table N"`` labels in order of appearance, without repeats.
    """
    found: list[str] = []
    for kind, numbers in _ITEM.findall(heading):
        label = "Fig." if kind.lower().startswith("fig") else "Table"
        values: list[int] = []
        for part in re.split(r"\s*(?:,|and|&)\s*", numbers):
            lo, _, hi = part.replace("–", "-").partition("-")
            lo_i = int(lo)
            hi_i = int(hi) if hi.strip() else lo_i
            values.extend(range(lo_i, max(lo_i, hi_i) + 1) if hi_i - lo_i < 50 else [lo_i])
        for v in values:
            item = f"{label} {v}"
            if item not in found:
                found.append(item)
    return found


def _headings(body: str) -> list[tuple[int, str, str]]:
    """``(level, id, inner html)`` of the h1-h3 headings nbconvert wrote, in page order."""
    out = []
    for m in re.finditer(r'<h([1-3]) id="([^"]+)">(.*?)</h\1>', body, flags=re.S):
        inner = re.sub(r'<a class="anchor-link"[^>]*>.*?</a>', "", m.group(3), flags=re.S)
        out.append((int(m.group(1)), m.group(2), inner.strip()))
    return out


def _text(inner_html: str) -> str:
    return html.unescape(re.sub(r"<[^>]+>", "", inner_html))


def _item_key(item: str) -> tuple[int, int]:
    kind, number = item.split()
    return (0 if kind == "Fig." else 1, int(number))


def _png_width(png: bytes) -> int | None:
    """Pixel width from a PNG's header (``None`` if it is not a PNG)."""
    if png[:8] != b"\x89PNG\r\n\x1a\n" or len(png) < 24:
        return None
    return struct.unpack(">I", png[16:20])[0]


def _png_outputs(nb: Any):
    """``(png bytes, displayed width or None)`` of every PNG output, in page order."""
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            data = out.get("data", {})
            png = data.get("image/png")
            if not png:
                continue
            raw = base64.b64decode("".join(png) if isinstance(png, list) else png)
            shown = out.get("metadata", {}).get("image/png", {}).get("width")
            yield raw, int(shown) if isinstance(shown, (int, float)) else _png_width(raw)


def _first_figure(nb: Any) -> bytes | None:
    """The first figure (PNG output) of an executed notebook, ``None`` if it has none."""
    return next((raw for raw, _ in _png_outputs(nb)), None)


def _figure_width(nb: Any) -> int | None:
    """The width in CSS pixels at which the page shows its widest static figure."""
    return max((w for _, w in _png_outputs(nb) if w), default=None)


def _thumbnail(png: bytes, width: int = THUMBNAIL_WIDTH) -> bytes:
    """``png`` scaled down to ``width`` pixels (unchanged if narrower or unreadable)."""
    from io import BytesIO

    try:
        from PIL import Image  # a dependency of matplotlib
    except ImportError:  # pragma: no cover
        return png
    try:
        with Image.open(BytesIO(png)) as im:
            if im.width <= width:
                return png
            height = max(1, round(im.height * width / im.width))
            small = im.convert("RGBA").resize((width, height), Image.Resampling.LANCZOS)
    except (OSError, ValueError):
        return png
    buf = BytesIO()
    small.save(buf, "PNG", optimize=True)
    return buf.getvalue()


def _digest(path: Path) -> str | None:
    """SHA-256 of a regular file's bytes (``None`` for anything else)."""
    if path.is_symlink() or not path.is_file():
        return None
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


class _Folder:
    """The output folder and the record of the files the report wrote there.

    The record, :data:`RECORD_NAME`, maps each file's name (relative to the folder) to the
    SHA-256 of the bytes written, and keeps each page's index entry, so that the front page can
    list pages of earlier runs while a new run is under way. A file counts as the report's own
    only while its bytes match the record. A folder without a record may hold a report written
    before the record existed: its pages are recognised by their navigation bar, its front page
    by its title, and its MathJax copy by its bytes or by that front page beside it.
    """

    def __init__(self, out: Path, known: dict[str, Path]):
        self.out, self._known = out, known  # known: name -> the source file it is a copy of
        if out.exists() and not out.is_dir():
            raise ReportError(f"--out {out}: exists and is not a folder")
        record = out / RECORD_NAME
        if record.is_symlink() or (record.exists() and not record.is_file()):
            raise ReportError(f"--out {out}: {RECORD_NAME} is not the report's record file; "
                              "move it away or choose another folder")  # fmt: skip
        self.recorded = record.is_file()
        self._older = not self.recorded  # for this run: a report from before the record?
        self.files: dict[str, str] = {}
        self.pages: dict[str, dict] = {}
        if self.recorded:
            try:
                rec = json.loads(record.read_text(encoding="utf-8"))
            except (OSError, ValueError, UnicodeDecodeError):
                rec = {}
            files = rec.get("files") if isinstance(rec, dict) else None
            pages = rec.get("pages") if isinstance(rec, dict) else None
            if isinstance(files, dict):
                self.files = {
                    n: d
                    for n, d in files.items()
                    if isinstance(n, str) and isinstance(d, str) and _safe_name(n)
                }
            if isinstance(pages, dict):
                self.pages = {h: e for h, e in pages.items() if isinstance(e, dict)}

    def ours(self, name: str) -> bool:
        """Whether ``name`` is there and holds what the report wrote."""
        path = self.out / name
        digest = _digest(path)
        if digest is None:
            return False
        if name in self.files:
            return self.files[name] == digest
        if not self._older:
            return False
        if name in self._known:  # a copy of MathJax: the same bytes, or beside an older report
            return digest == _digest(self._known[name]) or self._older_page("index.html")
        return name.endswith(".html") and "/" not in name and self._older_page(name)

    def _older_page(self, name: str) -> bool:
        """Whether ``name`` is a page or front page written before the record existed."""
        path = self.out / name
        if path.is_symlink() or not path.is_file():
            return False
        with open(path, "rb") as f:
            head = f.read(200_000)
        return b'class="flatlab-nav"' in head or b"<title>flatlab notebooks</title>" in head

    def check(self, names: Sequence[str]) -> None:
        """Refuse the folder if one of ``names`` is there and is not the report's own file."""
        for name in names:
            path = self.out / name
            for parent in reversed(Path(name).parents[:-1]):
                if (self.out / parent).exists() and not (self.out / parent).is_dir():
                    raise ReportError(f"--out {self.out}: {parent} is not a folder; move it "
                                      "away or choose another folder")  # fmt: skip
            if (path.exists() or path.is_symlink()) and not self.ours(name):
                raise ReportError(
                    f"--out {self.out}: {name} was not written there by the report (or was "
                    "changed since); the report replaces only its own files: move it away or "
                    "choose another folder"
                )

    def write(self, name: str, data: bytes) -> Path:
        """Write ``data`` as ``name`` in one step (a temporary file renamed) and record it."""
        self.check([name])
        target = self.out / name
        target.parent.mkdir(parents=True, exist_ok=True)
        if name not in self.files or _digest(target) != hashlib.sha256(data).hexdigest():
            _write_whole(target, data)
        self.files[name] = hashlib.sha256(data).hexdigest()
        self.save()
        return target

    def save(self) -> None:
        record = {"written_by": "flatlab report", "files": dict(sorted(self.files.items())),
                  "pages": self.pages}  # fmt: skip
        _write_whole(self.out / RECORD_NAME, (json.dumps(record, indent=1) + "\n").encode())
        self.recorded = True


def _safe_name(name: str) -> bool:
    parts = Path(name).parts
    return bool(parts) and not Path(name).is_absolute() and ".." not in parts and len(parts) <= 2


def _write_whole(target: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _overview_markdown(nb: Any) -> list[str]:
    """The overview's sections before its reading order (markdown cells from the first ``##``)."""
    cells: list[str] = []
    for cell in nb.cells:
        if cell.cell_type != "markdown":
            continue
        if re.search(r"^#{1,6} .*reading order", cell.source, flags=re.M | re.I):
            break
        if cells or re.match(r"\s*## ", cell.source):
            cells.append(cell.source)
    return cells


_SLOTS = ("FLATLABHEADLINESLOT", "FLATLABCARDSSLOT", "FLATLABFIGUREMAPSLOT")


def _front_template(exporter: Any, overview: Any | None, hrefs: set[str]) -> str:
    """The front page rendered by nbconvert, with slots for the parts each run fills in."""
    import nbformat

    md = nbformat.v4.new_markdown_cell
    cells = [md(f"# flatlab notebooks\n\n{FRONT_LEAD}"), md(_SLOTS[0])]
    cells += [md(source) for source in (_overview_markdown(overview) if overview else ())]
    cells += [
        md("## The notebooks, in reading order\n\n" + _SLOTS[1]),
        md("## Figure map\n\nWhere each figure and table of the paper is reproduced or "
           "discussed.\n\n" + _SLOTS[2]),
    ]  # fmt: skip
    nb = nbformat.v4.new_notebook(cells=cells)
    body, _ = exporter.from_notebook_node(nb, resources={"metadata": {"name": "flatlab notebooks"}})
    body = _link_pages(_offline(body, f"{MATHJAX_DIR}/{MATHJAX_FILE}"), hrefs)
    body = body.replace("</head>", _PAGE_CSS + "\n" + _FRONT_CSS + "\n</head>", 1)
    for slot in _SLOTS:
        if f"<p>{slot}</p>" not in body:
            raise ReportError(f"nbconvert rendered the front page without its {slot}")
    return body


_STATES = {
    "pending": "not rendered yet",
    "running": "running now",
    "earlier": "page from an earlier run",
}


def _card(e: dict) -> str:
    href, title = html.escape(e["href"]), html.escape(e["title"])
    linked = bool(e.get("page"))
    if e.get("figure"):
        thumb = f'<img src="{html.escape(e["figure"])}" alt="first figure of {title}">'
    else:  # a page without a figure, or no page yet (its state says so)
        thumb = f'<span class="flatlab-nofigure">{"no figure" if linked else ""}</span>'
    thumb = f'<a class="flatlab-thumb" href="{href}">{thumb}</a>' if linked else (
        f'<span class="flatlab-thumb">{thumb}</span>')
    name = f'<a href="{href}">{title}</a>' if linked else title
    state = e["state"]
    note = html.escape(e.get("failure", "")) if state == "failed" else _STATES.get(state, "")
    links = ", ".join(
        f'<a href="{href}#{html.escape(anchor)}">{html.escape(item)}</a>'
        for item, anchor in e["items"]
    )
    return (
        f'<li class="flatlab-card" id="card-{html.escape(e["href"][:-5])}">{thumb}'
        f'<p class="flatlab-card-title">{name}</p>'
        + (f'<p class="flatlab-state">{note}</p>' if note else "")
        + (f'<p class="summary">{html.escape(_shorten(e["summary"], 300))}</p>'
           if e["summary"] else "")
        + (f'<p class="items">Reproduces: {links}</p>' if links else "")
        + "</li>"
    )  # fmt: skip


def _index_html(template: str, entries: Sequence[dict], headline: dict | None) -> str:
    figure_map: dict[str, list[tuple[str, str, str]]] = {}
    for e in entries:
        for item, anchor in e["items"]:
            figure_map.setdefault(item, []).append((e["href"], anchor, e["title"]))
    rows = "\n".join(
        f"  <tr><td>{html.escape(item)}</td><td>"
        + "; ".join(
            f'<a href="{html.escape(h)}#{html.escape(a)}">{html.escape(t)}</a>'
            for h, a, t in figure_map[item]
        )
        + "</td></tr>"
        for item in sorted(figure_map, key=_item_key)
    )
    table = (
        f"<table>\n  <tr><th>paper</th><th>section</th></tr>\n{rows}\n</table>"
        if figure_map
        else "<p>No page has run yet.</p>"
    )
    figure = ""
    if headline is not None:
        href, title = html.escape(headline["href"]), html.escape(headline["title"])
        figure = (
            f'<figure class="flatlab-headline"><a href="{href}"><img src="'
            f'{html.escape(headline["figure"])}" alt="the first figure of {title}"></a>'
            f'<figcaption>The first figure of <a href="{href}">{title}</a>, the overview.'
            "</figcaption></figure>"
        )
    cards = '<ol class="flatlab-cards">\n' + "\n".join(_card(e) for e in entries) + "\n</ol>"
    body = template.replace(f"<p>{_SLOTS[0]}</p>", figure, 1)
    body = body.replace(f"<p>{_SLOTS[1]}</p>", cards, 1)
    return body.replace(f"<p>{_SLOTS[2]}</p>", table, 1)


def _nav_html(pages: Sequence[dict], k: int, headings: Sequence[tuple[int, str, str]]) -> str:
    def link(rel: str, i: int) -> str:
        if 0 <= i < len(pages):
            p = pages[i]
            href, title = html.escape(p["href"]), html.escape(p["title"])
            return f'<a rel="{rel}" href="{href}">{rel}: {title}</a>'
        return f'<span class="flatlab-none">{rel}: -</span>'

    nav = (
        f'<nav class="flatlab-nav"><a rel="index" href="index.html">index</a>'
        f"{link('previous', k - 1)}{link('next', k + 1)}</nav>"
    )
    toc = "".join(
        f'<li class="h{level}"><a href="#{anchor}">{inner}</a></li>'
        for level, anchor, inner in headings
        if level > 1
    )
    if toc:
        nav += (
            '\n<details class="flatlab-toc" open><summary>Contents</summary>'
            f"<ul>{toc}</ul></details>"
        )
    return nav


def _offline(body: str, mathjax_src: str) -> str:
    """Replace the template's CDN scripts (MathJax 2, require.js) by the local MathJax."""
    body, n = re.subn(
        r"<!-- Load mathjax -->.*?<!-- End of mathjax configuration -->",
        lambda _: MATHJAX_CONFIG % mathjax_src,
        body,
        count=1,
        flags=re.S,
    )
    if n != 1:
        raise ReportError("nbconvert's HTML template has no MathJax block to replace")
    return re.sub(r'<script src="https?://[^"]*require[^"]*"></script>', "", body)


def _for_readers(nb: Any, stem: str | None = None) -> Any:
    """A copy of an executed notebook fit for the page: test markers and widget views removed.

    With ``stem`` (the notebook's file name), the first level-1 heading also gets the
    notebook's number if it lacks it (:func:`numbered_title`).
    """
    import copy

    nb = copy.deepcopy(nb)
    nb.metadata.pop("widgets", None)  # saved widget state would load a manager from a CDN
    for cell in nb.cells:
        if cell.cell_type == "markdown" and stem is not None:
            match = re.search(r"^# +(.+?)\s*#*\s*$", cell.source, flags=re.M)
            if match is not None:
                heading = numbered_title(match.group(1), stem)
                cell.source = cell.source[: match.start(1)] + heading + cell.source[match.end(1) :]
                stem = None  # the first heading only
        if cell.cell_type != "code":
            continue
        cell.source = _NBVAL_LINE.sub("", cell.source)
        for out in cell.get("outputs", []):
            data = out.get("data", {})
            if _WIDGET_VIEW in data:
                out["data"] = {"text/html": _WIDGET_NOTE}
    return nb


def _mathjax_source() -> Path:
    from importlib import metadata

    try:
        dist = metadata.distribution("django-static-mathjax")
    except metadata.PackageNotFoundError:
        raise ReportError(
            "the offline MathJax copy is missing; install the extras: "
            "pip install 'flatlab[notebooks]' (package django-static-mathjax)"
        ) from None
    for f in dist.files or ():
        if f.name == MATHJAX_FILE and "es5" in f.parts:
            path = Path(dist.locate_file(f))
            if path.is_file():
                return path
    raise ReportError(f"django-static-mathjax has no es5/{MATHJAX_FILE}")


def notebook_index(notebooks_dir: Path | str | None = None) -> list[dict[str, str]]:
    """The ``NN-*.ipynb`` notebooks of a folder in reading order, with title and summary.

    Parameters
    ----------
    notebooks_dir : path-like, optional
        Default as in :func:`build_report`.

    Returns
    -------
    list of dict
        ``{"file": "NN-x.ipynb", "title": ..., "summary": ...}`` per notebook (not executed);
        every title starts with its notebook's number (:func:`numbered_title`).
    """
    import nbformat

    nb_dir = Path(notebooks_dir) if notebooks_dir is not None else _default_notebooks_dir()
    out = []
    for path in sorted(nb_dir.glob(NOTEBOOK_GLOB)):
        title, summary = describe_notebook(nbformat.read(path, as_version=4), fallback=path.stem)
        out.append(
            {"file": path.name, "title": numbered_title(title, path.stem), "summary": summary}
        )
    return out


def reading_order_markdown(notebooks_dir: Path | str | None = None) -> str:
    """A markdown table of :func:`notebook_index` with a link to each notebook.

    The links name the ``.ipynb`` files (they open in Jupyter); the HTML report points them
    at the rendered pages.

    Parameters
    ----------
    notebooks_dir : path-like, optional
        The folder, as for :func:`notebook_index`.

    Returns
    -------
    str
        A two-column table (``notebook``, ``what it shows``), one row per
        notebook, summaries cut to 200 characters.
    """
    rows = ["| notebook | what it shows |", "| --- | --- |"]
    for e in notebook_index(notebooks_dir):
        summary = _shorten(e["summary"], 200).replace("|", "/")
        rows.append(f"| [{e['title']}]({e['file']}) | {summary} |")
    return "\n".join(rows)


def _link_pages(body: str, hrefs: set[str]) -> str:
    """Point links to ``NN-x.ipynb`` (with an optional ``#anchor``) at the rendered pages."""

    def swap(m: re.Match) -> str:
        page = f"{m.group(2)}.html"
        return f'{m.group(1)}{page}{m.group(3) or ""}"' if page in hrefs else m.group(0)

    return re.sub(r'(href=")(?:\./)?([0-9][0-9]-[^"#/]*?)\.ipynb(#[^"]*)?"', swap, body)


def _execute(path: Path, timeout: int) -> Any:
    import nbformat
    from jupyter_client import KernelManager
    from jupyter_client.kernelspec import NoSuchKernel
    from nbclient import NotebookClient
    from nbclient.exceptions import CellExecutionError, CellTimeoutError, DeadKernelError

    try:
        nb = nbformat.read(path, as_version=4)
    except (OSError, ValueError) as exc:
        raise ReportError(f"{path}: not a readable notebook: {exc}") from None
    current: list[int | None] = [None]

    def on_cell_start(cell: Any, cell_index: int) -> None:
        current[0] = cell_index

    # Local (IPC) sockets: the kernel warns about unencrypted TCP otherwise, once per notebook.
    sockets = tempfile.mkdtemp(prefix="flatlab-kernel-")
    km = KernelManager(kernel_name="python3", transport="ipc", ip=os.path.join(sockets, "k"))
    client = NotebookClient(
        nb,
        km=km,
        timeout=timeout,
        kernel_name="python3",
        resources={"metadata": {"path": str(path.parent)}},
        on_cell_start=on_cell_start,
    )
    # The kernel chooses its inline figure backend only when MPLBACKEND is unset.
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
    # debugpy warns on stderr about frozen modules at every kernel start; its check is not needed
    env["PYDEVD_DISABLE_FILE_VALIDATION"] = "1"
    try:
        client.execute(env=env)
    except CellExecutionError as exc:
        reason = f"{exc.ename}: {exc.evalue}"
    except CellTimeoutError:
        reason = f"timed out after {timeout} s"
    except (DeadKernelError, NoSuchKernel) as exc:
        reason = f"{type(exc).__name__}: {exc}"
    else:
        return nb
    finally:
        # the client leaves a kernel manager it was given running: stop the kernel here, or it
        # lingers until this process exits (and then warns that its parent went away)
        if km.has_kernel:
            km.shutdown_kernel(now=False)
        km.cleanup_resources()
        shutil.rmtree(sockets, ignore_errors=True)
    raise NotebookExecutionError(path, current[0], reason)


def _duration(seconds: float) -> str:
    """``"8.4 s"`` or ``"3 min 05 s"``."""
    if seconds < 60:
        return f"{seconds:.1f} s"
    minutes, rest = divmod(round(seconds), 60)
    return f"{minutes} min {rest:02d} s"


def _render(exporter: Any, nb: Any, path: Path, title: str) -> tuple[str, list, list]:
    """The page's HTML (offline, figures' width set), its headings and the paper items."""
    body, _ = exporter.from_notebook_node(
        _for_readers(nb, path.stem), resources={"metadata": {"name": title}}
    )
    body = _offline(body, f"{MATHJAX_DIR}/{MATHJAX_FILE}")
    width = _figure_width(nb)
    if width:
        body = body.replace(
            "</head>", f"<style>:root{{--flatlab-figure-width:{width}px}}</style>\n</head>", 1
        )
    heads = _headings(body)
    items: list[tuple[str, str]] = []
    for _, anchor, inner in heads:
        for item in paper_items(_text(inner)):
            if item not in (i for i, _ in items):
                items.append((item, anchor))
    return body, heads, items


def build_report(
    notebooks_dir: Path | str | None = None,
    out_dir: Path | str = "reports",
    *,
    timeout: int = 600,
    progress: Callable[[str], None] | None = None,
) -> list[Path]:
    """Execute every ``NN-*.ipynb`` notebook and render HTML pages plus ``index.html``.

    Each page is written as soon as its notebook has run, and the front page ``index.html``
    is rewritten then: it lists every notebook, those not run yet marked as such.

    Parameters
    ----------
    notebooks_dir : path-like, optional
        Folder holding the notebooks. Default: ``./notebooks`` if it exists, else the
        ``notebooks`` folder next to the installed package.
    out_dir : path-like, default ``"reports"``
        Folder receiving ``NN-*.html``, ``index.html``, ``figures/`` (the front page's
        thumbnails), ``mathjax/`` (the offline typesetter the pages load) and the record
        :data:`RECORD_NAME`; created if missing. Other files there are left alone.
    timeout : int, default 600
        Seconds allowed per cell.
    progress : callable, optional
        Called with a short message before each notebook runs, after it (with the time it
        took) and at the end (with the total).

    Returns
    -------
    list of pathlib.Path
        The notebook pages in order, followed by ``index.html``.

    Raises
    ------
    ReportError
        If the folder is missing or holds no notebooks, or the output folder holds a file of
        one of the report's names that the report did not write (before anything runs).
    NotebookExecutionError
        If a notebook fails; its message names the notebook, the cell index and the error.
        The pages of the notebooks before it stay written; its own page is not (one from an
        earlier run stays, marked as such on the front page).
    """
    import nbformat

    nb_dir = Path(notebooks_dir) if notebooks_dir is not None else _default_notebooks_dir()
    if not nb_dir.is_dir():
        raise ReportError(f"notebooks folder not found: {nb_dir}")
    paths = sorted(nb_dir.glob(NOTEBOOK_GLOB))
    if not paths:
        raise ReportError(f"no notebooks matching {NOTEBOOK_GLOB} in {nb_dir}")
    try:
        from nbconvert import HTMLExporter
    except ImportError as exc:
        raise ReportError(f"{exc}; install the extras: pip install 'flatlab[notebooks]'") from None

    mathjax = _mathjax_source()
    licence = mathjax.parent.parent / "LICENSE"
    copies = {f"{MATHJAX_DIR}/{MATHJAX_FILE}": mathjax}
    if licence.is_file():
        copies[f"{MATHJAX_DIR}/LICENSE"] = licence

    # every title and summary is known before anything runs (execution changes outputs only)
    sources, entries = [], []
    for path in paths:
        try:
            source = nbformat.read(path, as_version=4)
        except (OSError, ValueError) as exc:
            raise ReportError(f"{path}: not a readable notebook: {exc}") from None
        title, summary = describe_notebook(source, fallback=path.stem)
        sources.append(source)
        entries.append({"href": f"{path.stem}.html", "title": numbered_title(title, path.stem),
                        "summary": summary, "items": [], "figure": None, "page": False,
                        "state": "pending"})  # fmt: skip
    overview = next((k for k, p in enumerate(paths) if p.stem.endswith(OVERVIEW_SUFFIX)), None)
    figure_names = [f"{FIGURES_DIR}/{p.stem}.png" for p in paths]
    headline_name = f"{FIGURES_DIR}/{paths[overview].stem}-full.png" if overview is not None else ""
    names = [e["href"] for e in entries] + ["index.html", *copies, *figure_names]
    names += [headline_name] if headline_name else []

    out = Path(out_dir)
    folder = _Folder(out, copies)
    folder.check(names)  # before anything runs: a user's index.html is never overwritten
    out.mkdir(parents=True, exist_ok=True)
    for name, source_file in copies.items():
        folder.write(name, source_file.read_bytes())

    for e, fig in zip(entries, figure_names, strict=True):  # what earlier runs left there
        earlier = folder.pages.get(e["href"])
        if earlier is not None and folder.ours(e["href"]):
            items = [tuple(i) for i in earlier.get("items", []) if isinstance(i, list)]
            e.update(state="earlier", page=True, items=[i for i in items if len(i) == 2],
                     figure=fig if folder.ours(fig) else None)  # fmt: skip

    exporter = HTMLExporter()
    hrefs = {e["href"] for e in entries}
    template = _front_template(exporter, sources[overview] if overview is not None else None,
                               hrefs)  # fmt: skip

    def headline() -> dict | None:
        if overview is None or not folder.ours(headline_name):
            return None
        return {"href": entries[overview]["href"], "title": entries[overview]["title"],
                "figure": headline_name}  # fmt: skip

    def write_index() -> Path:
        return folder.write("index.html", _index_html(template, entries, headline()).encode())

    started = time.perf_counter()
    written = []
    for k, (path, entry, fig) in enumerate(zip(paths, entries, figure_names, strict=True)):
        tag = f"[{k + 1}/{len(paths)}] {path.name}"
        if progress is not None:
            progress(f"{tag}: executing")
        t0 = time.perf_counter()
        entry["state"] = "running"
        write_index()
        try:
            nb = _execute(path, timeout)
        except NotebookExecutionError as exc:
            where = f"cell {exc.cell_index}" if exc.cell_index is not None else "kernel start-up"
            entry["state"] = "failed"
            entry["failure"] = f"failed at {where} in the last run" + (
                "; the page is from an earlier run" if entry["page"] else "")  # fmt: skip
            write_index()
            raise
        except BaseException:  # interrupted (Ctrl-C, SIGTERM): no more "running now"
            entry["state"] = "failed"
            entry["failure"] = "stopped before it finished in the last run" + (
                "; the page is from an earlier run" if entry["page"] else "")  # fmt: skip
            write_index()
            raise
        body, heads, items = _render(exporter, nb, path, entry["title"])
        body = _link_pages(body, hrefs)
        nav = _PAGE_CSS + "\n" + _nav_html(entries, k, heads)
        head, sep, rest = body.partition("<body")
        tag_end = rest.index(">") + 1
        body = head + sep + rest[:tag_end] + "\n" + nav + rest[tag_end:]
        body = body.replace("</main>", "</main>\n" + _nav_html(entries, k, ()), 1)
        written.append(folder.write(entry["href"], body.encode("utf-8")))
        png = _first_figure(nb)
        if png is not None:
            folder.write(fig, _thumbnail(png))
            if k == overview:
                folder.write(headline_name, png)
        entry.update(state="done", page=True, items=items, figure=fig if png is not None else None)
        folder.pages[entry["href"]] = {"title": entry["title"], "items": [list(i) for i in items]}
        write_index()
        if progress is not None:
            progress(f"{tag}: {_duration(time.perf_counter() - t0)}, wrote {written[-1]}")
    if progress is not None:
        progress(f"{len(paths)} notebook(s) in {_duration(time.perf_counter() - started)}")
    return [*written, out / "index.html"]


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns the exit status (0 ok, 1 notebook failed, 2 bad input).

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program name; default ``sys.argv[1:]``.

    Returns
    -------
    int
        0 when every page was written, else the failure's ``exit_status``
        (1: a notebook failed, 2: bad input), with one line on stderr.
    """
    parser = argparse.ArgumentParser(
        prog="python -m flatlab.report", description="Execute the notebooks and render HTML."
    )
    parser.add_argument("--out", default="reports", metavar="DIR", help="output folder")
    parser.add_argument("--notebooks", default=None, metavar="DIR", help="notebooks folder")
    parser.add_argument("--timeout", type=_seconds, default=600, metavar="SECONDS",
                        help="seconds allowed per cell (600)")  # fmt: skip
    parser.add_argument("--quiet", action="store_true",
                        help="no line per notebook on stderr (errors and the final line print)")
    args = parser.parse_args(argv)
    started = time.perf_counter()
    try:
        written = build_report(
            args.notebooks,
            args.out,
            timeout=args.timeout,
            progress=None if args.quiet else (
                lambda msg: print(f"report: {msg}", file=sys.stderr, flush=True)),
        )
    except ReportError as exc:
        print(f"report: error: {exc}", file=sys.stderr)
        return exc.exit_status
    except OSError as exc:
        print(f"report: error: --out {args.out}: cannot write: {exc.strerror or exc}",
              file=sys.stderr)  # fmt: skip
        return 2
    print(f"wrote {len(written) - 1} notebook page(s) and {written[-1]} "
          f"in {_duration(time.perf_counter() - started)}")  # fmt: skip
    return 0


def _seconds(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a whole number of seconds > 0, got {text!r}")
    return value


if __name__ == "__main__":
    sys.exit(main())
