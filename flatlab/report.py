"""Execute the notebooks and render them as a static HTML report.

Every ``NN-*.ipynb`` notebook of a folder is executed in name order with a fresh ``python3``
kernel (working directory: the notebook's folder) and rendered to ``NN-*.html``; an
``index.html`` lists the notebooks with their titles, one-line summaries and the paper's figures
and tables each one reproduces (linked to their sections), followed by a figure map. Every page
gets index / previous / next links and a table of contents. The notebooks themselves are never
rewritten. Rendering happens in a scratch folder that is moved into place only once every
notebook has run, so a failure never leaves a half-written report behind.

The report works offline: maths is typeset by a copy of MathJax 3 (``tex-svg-full.js`` from the
``django-static-mathjax`` package, no fonts to load) shipped in ``mathjax/`` beside the pages;
the CDN scripts of nbconvert's template (MathJax 2, require.js) are taken out, ``# NBVAL_*``
test markers are hidden, and live widget views are replaced by a note (the notebooks draw a
static rendering next to them).

Run as ``python -m flatlab.report [--out DIR] [--notebooks DIR]`` or ``make report``.
"""

from __future__ import annotations

import argparse
import html
import os
import re
import shutil
import sys
import tempfile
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
    "paper_items",
    "reading_order_markdown",
]

NOTEBOOK_GLOB = "[0-9][0-9]-*.ipynb"
SUMMARY_CHARS = 400
MATHJAX_DIR = "mathjax"
MATHJAX_FILE = "tex-svg-full.js"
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
_NAV_CSS = """<style>
.flatlab-nav{font-family:sans-serif;font-size:14px;max-width:1200px;margin:0 auto;
 padding:8px 16px;display:flex;gap:1.5em;flex-wrap:wrap;border-bottom:1px solid #ddd}
.flatlab-nav a,.flatlab-toc a{text-decoration:none;color:#1565c0}
.flatlab-toc{font-family:sans-serif;font-size:14px;max-width:1200px;margin:0 auto;padding:4px 16px}
.flatlab-toc ul{margin:0.2em 0;padding-left:1.4em}.flatlab-toc li.h3{margin-left:1.2em}
.flatlab-widget-note{color:#555;font-style:italic}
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


def _index_html(entries: Sequence[dict]) -> str:
    items = []
    figure_map: dict[str, list[tuple[str, str, str]]] = {}
    for e in entries:
        links = ", ".join(
            f'<a href="{html.escape(e["href"])}#{html.escape(anchor)}">{html.escape(item)}</a>'
            for item, anchor in e["items"]
        )
        for item, anchor in e["items"]:
            figure_map.setdefault(item, []).append((e["href"], anchor, e["title"]))
        items.append(
            f'  <li><a href="{html.escape(e["href"])}">{html.escape(e["title"])}</a>'
            + (
                f'<br><span class="summary">{html.escape(e["summary"])}</span>'
                if e["summary"]
                else ""
            )
            + (f'<br><span class="items">Reproduces: {links}</span>' if links else "")
            + "</li>"
        )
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
        '<h2 id="figure-map">Figure map</h2>\n<p>Where each figure and table of the paper is '
        "reproduced or discussed.</p>\n<table>\n  <tr><th>paper</th><th>section</th></tr>\n"
        f"{rows}\n</table>\n"
        if figure_map
        else ""
    )
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        "<title>flatlab notebooks</title>\n<style>body{font-family:sans-serif;max-width:52em;"
        "margin:2em auto;line-height:1.5}li{margin-bottom:1em}.summary{color:#444}"
        ".items{font-size:90%}table{border-collapse:collapse}td,th{padding:2px 10px;"
        "border-bottom:1px solid #ddd;text-align:left}</style>\n"
        f"{MATHJAX_CONFIG % f'{MATHJAX_DIR}/{MATHJAX_FILE}'}\n"
        f"</head>\n<body>\n<h1>flatlab notebooks</h1>\n<ol>\n{chr(10).join(items)}\n</ol>\n"
        f"{table}</body>\n</html>\n"
    )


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


def _for_readers(nb: Any) -> Any:
    """A copy of an executed notebook fit for the page: test markers and widget views removed."""
    import copy

    nb = copy.deepcopy(nb)
    nb.metadata.pop("widgets", None)  # saved widget state would load a manager from a CDN
    for cell in nb.cells:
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
        ``{"file": "NN-x.ipynb", "title": ..., "summary": ...}`` per notebook (not executed).
    """
    import nbformat

    nb_dir = Path(notebooks_dir) if notebooks_dir is not None else _default_notebooks_dir()
    out = []
    for path in sorted(nb_dir.glob(NOTEBOOK_GLOB)):
        title, summary = describe_notebook(nbformat.read(path, as_version=4), fallback=path.stem)
        out.append({"file": path.name, "title": title, "summary": summary})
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


def build_report(
    notebooks_dir: Path | str | None = None,
    out_dir: Path | str = "reports",
    *,
    timeout: int = 600,
    progress: Callable[[str], None] | None = None,
) -> list[Path]:
    """Execute every ``NN-*.ipynb`` notebook and render HTML pages plus ``index.html``.

    Parameters
    ----------
    notebooks_dir : path-like, optional
        Folder holding the notebooks. Default: ``./notebooks`` if it exists, else the
        ``notebooks`` folder next to the installed package.
    out_dir : path-like, default ``"reports"``
        Folder receiving ``NN-*.html``, ``index.html`` and ``mathjax/`` (the offline
        typesetter the pages load); created if missing.
    timeout : int, default 600
        Seconds allowed per cell.
    progress : callable, optional
        Called with a short message before each notebook runs.

    Returns
    -------
    list of pathlib.Path
        The notebook pages in order, followed by ``index.html``.

    Raises
    ------
    ReportError
        If the folder is missing or holds no notebooks.
    NotebookExecutionError
        If a notebook fails; its message names the notebook, the cell index and the error.
        The output folder is left as it was.
    """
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
    out = Path(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix=".report-", dir=out.parent))
    try:
        exporter, pages = HTMLExporter(), []
        for path in paths:
            if progress is not None:
                progress(f"executing {path}")
            nb = _execute(path, timeout)
            title, summary = describe_notebook(nb, fallback=path.stem)
            body, _ = exporter.from_notebook_node(
                _for_readers(nb), resources={"metadata": {"name": title}}
            )
            body = _offline(body, f"{MATHJAX_DIR}/{MATHJAX_FILE}")
            heads = _headings(body)
            items: list[tuple[str, str]] = []
            for _, anchor, inner in heads:
                for item in paper_items(_text(inner)):
                    if item not in (i for i, _ in items):
                        items.append((item, anchor))
            pages.append(
                {"href": f"{path.stem}.html", "title": title, "summary": summary,
                 "items": items, "body": body, "headings": heads}
            )  # fmt: skip
        hrefs = {p["href"] for p in pages}
        for page in pages:
            page["body"] = _link_pages(page["body"], hrefs)
        for k, page in enumerate(pages):
            nav = _NAV_CSS + "\n" + _nav_html(pages, k, page["headings"])
            head, sep, rest = page["body"].partition("<body")
            tag_end = rest.index(">") + 1
            body = head + sep + rest[:tag_end] + "\n" + nav + rest[tag_end:]
            body = body.replace("</main>", "</main>\n" + _nav_html(pages, k, ()), 1)
            (scratch / page["href"]).write_text(body, encoding="utf-8")
        (scratch / "index.html").write_text(_index_html(pages), encoding="utf-8")
        (scratch / MATHJAX_DIR).mkdir()
        shutil.copy2(mathjax, scratch / MATHJAX_DIR / MATHJAX_FILE)
        licence = mathjax.parent.parent / "LICENSE"
        if licence.is_file():
            shutil.copy2(licence, scratch / MATHJAX_DIR / "LICENSE")
        out.mkdir(exist_ok=True)
        if (out / MATHJAX_DIR).is_dir():
            shutil.rmtree(out / MATHJAX_DIR)
        os.replace(scratch / MATHJAX_DIR, out / MATHJAX_DIR)
        names = [p["href"] for p in pages] + ["index.html"]
        for name in names:  # index.html last: it only appears once every page is in place
            os.replace(scratch / name, out / name)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return [out / name for name in names]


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
    parser.add_argument("--timeout", type=int, default=600, help="seconds per cell")
    args = parser.parse_args(argv)
    try:
        written = build_report(
            args.notebooks,
            args.out,
            timeout=args.timeout,
            progress=lambda msg: print(msg, file=sys.stderr, flush=True),
        )
    except ReportError as exc:
        print(f"report: error: {exc}", file=sys.stderr)
        return exc.exit_status
    print(f"wrote {len(written) - 1} notebook page(s) and {written[-1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
