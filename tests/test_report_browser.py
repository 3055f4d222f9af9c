"""The rendered report in a real browser, offline: the maths must be typeset.

Uses headless Chromium (Debian package ``chromium``; ``make test`` installs it when missing and
it can). Every host name resolves to nothing, so a page that needed the network would fail.
"""

from __future__ import annotations

import re
import shutil
import subprocess

import pytest

nbformat = pytest.importorskip("nbformat")
pytest.importorskip("nbclient")
pytest.importorskip("nbconvert")

from flatlab.report import build_report  # noqa: E402

CHROMIUM = next(
    (shutil.which(n) for n in ("chromium", "chromium-browser") if shutil.which(n)), None
)
pytestmark = pytest.mark.skipif(
    CHROMIUM is None,
    reason="headless browser test skipped: chromium is not installed "
    "(apt-get install chromium, or run `make test` as root)",
)

MATHS = [
    r"Inline $\dot x = v \cos\theta$ and $\omega$.",
    r"$$\ddot F = \begin{bmatrix}\cos\theta & -v\sin\theta \\ \sin\theta & v\cos\theta"
    r"\end{bmatrix} \begin{bmatrix}\bar u \\ \omega\end{bmatrix}$$",
    r"\begin{align} e_1 &= x^d - x \\ \ddot e_1 + k_1 \dot e_1 + k_0 e_1 &= 0 \end{align}",
]


def _dom(url: str) -> str:
    cmd = [
        CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--host-resolver-rules=MAP * ~NOTFOUND", "--virtual-time-budget=10000", "--dump-dom", url,
    ]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=90)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


def test_maths_typeset_offline(tmp_path):
    nb_dir = tmp_path / "nbs"
    nb_dir.mkdir()
    cells = [nbformat.v4.new_markdown_cell("# Maths\n\n" + "\n\n".join(MATHS))]
    cells.append(nbformat.v4.new_code_cell("print('done')"))
    nbformat.write(nbformat.v4.new_notebook(cells=cells), nb_dir / "01-maths.ipynb")
    out = tmp_path / "site"
    build_report(nb_dir, out, timeout=120)
    dom = _dom((out / "01-maths.html").as_uri())
    containers = re.findall(r"<mjx-container[^>]*>", dom)
    # two inline formulas, the display matrix and the align environment
    assert len(containers) == 4, containers
    assert sum('display="true"' in c for c in containers) == 2
    assert '<g data-mml-node="merror"' not in dom  # no TeX error boxes
    assert 'data-mml-node="mtable"' in dom  # the matrix was laid out
    text = re.sub(r"<[^>]+>", " ", re.sub(r"<(script|style)[^>]*>.*?</\1>", "", dom, flags=re.S))
    assert "\\begin{bmatrix}" not in text and "$$" not in text  # no raw LaTeX left
