"""Execute the notebooks and render them as a static HTML report.

Every ``NN-*.ipynb`` notebook of a folder is executed in name order with a fresh ``python3``
kernel (working directory: the notebook's folder) and rendered to ``NN-*.html``; an
``index.html`` lists the notebooks with their titles and one-line summaries. The notebooks
themselves are never rewritten. Rendering happens in a scratch folder that is moved into place
only once every notebook has run, so a failure never leaves a half-written report behind.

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

__all__ = ["NotebookExecutionError", "ReportError", "build_report", "describe_notebook", "main"]

NOTEBOOK_GLOB = "[0-9][0-9]-*.ipynb"
SUMMARY_CHARS = 200


class ReportError(Exception):
    """The report cannot be built from the given input (exit status 2)."""

    exit_status = 2


class NotebookExecutionError(ReportError):
    """A notebook failed while executing (exit status 1).

    Attributes
    ----------
    notebook : pathlib.Path
        The notebook that failed.
    cell_index : int or None
        0-based index of the failing cell in the notebook, if known.
    """

    exit_status = 1

    def __init__(self, notebook: Path, cell_index: int | None, reason: str) -> None:
        self.notebook, self.cell_index = notebook, cell_index
        where = f"cell {cell_index}" if cell_index is not None else "kernel start-up"
        super().__init__(f"{notebook}: {where} failed: {reason}")


def _default_notebooks_dir() -> Path:
    local = Path.cwd() / "notebooks"
    return local if local.is_dir() else Path(__file__).resolve().parents[1] / "notebooks"


def _plain(markdown: str) -> str:
    """Reduce a markdown paragraph to plain text on one line."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", markdown)  # links and images -> label
    text = re.sub(r"<[^>]+>", "", text)  # HTML tags
    text = re.sub(r"(?<!\w)(\*\*|__|\*|_)(?=\S)(.+?)(?<=\S)\1(?!\w)", r"\2", text)  # emphasis
    text = re.sub(r"^\s*(?:[-*+>]|\d+\.)\s+", "", text, flags=re.M).replace("`", "")
    text = re.sub(r"\$([^$]*)\$", lambda m: m.group(1).replace("\\", ""), text)  # inline math
    return " ".join(text.split())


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
        The first level-1 markdown heading and the first non-heading paragraph after it,
        stripped of markdown and shortened to about 200 characters (empty if there is none).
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
    summary = _plain(summary)
    if len(summary) > SUMMARY_CHARS:
        summary = summary[:SUMMARY_CHARS].rsplit(" ", 1)[0].rstrip(".,;:") + "…"
    return title or fallback, summary


def _index_html(entries: Sequence[tuple[str, str, str]]) -> str:
    items = "\n".join(
        f'  <li><a href="{html.escape(href)}">{html.escape(title)}</a>'
        + (f"<br><span>{html.escape(summary)}</span>" if summary else "")
        + "</li>"
        for href, title, summary in entries
    )
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        "<title>flatlab notebooks</title>\n<style>body{font-family:sans-serif;max-width:48em;"
        "margin:2em auto;line-height:1.5}li{margin-bottom:1em}span{color:#444}</style>\n"
        f"</head>\n<body>\n<h1>flatlab notebooks</h1>\n<ol>\n{items}\n</ol>\n</body>\n</html>\n"
    )


def _execute(path: Path, timeout: int) -> Any:
    import nbformat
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

    client = NotebookClient(
        nb,
        timeout=timeout,
        kernel_name="python3",
        resources={"metadata": {"path": str(path.parent)}},
        on_cell_start=on_cell_start,
    )
    # The kernel chooses its inline figure backend only when MPLBACKEND is unset.
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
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
        Folder receiving ``NN-*.html`` and ``index.html``; created if missing.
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

    out = Path(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix=".report-", dir=out.parent))
    try:
        exporter, entries = HTMLExporter(), []
        for path in paths:
            if progress is not None:
                progress(f"executing {path}")
            nb = _execute(path, timeout)
            body, _ = exporter.from_notebook_node(nb)
            (scratch / f"{path.stem}.html").write_text(body, encoding="utf-8")
            entries.append((f"{path.stem}.html", *describe_notebook(nb, fallback=path.stem)))
        (scratch / "index.html").write_text(_index_html(entries), encoding="utf-8")
        out.mkdir(exist_ok=True)
        names = [href for href, _, _ in entries] + ["index.html"]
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
