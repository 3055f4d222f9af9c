"""The rendered report in a real browser, offline: maths typeset, animations playing.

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


def _dom(url: str, budget: int = 10000) -> str:
    """The page's DOM after ``budget`` ms of (virtual) time in headless Chromium."""
    cmd = [
        CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--host-resolver-rules=MAP * ~NOTFOUND", f"--virtual-time-budget={budget}", "--dump-dom",
        url,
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


def _shown_frame(dom: str, page: str) -> int:
    """Index of the animation frame the page's player shows in ``dom``."""
    import base64

    def png(b64: str) -> bytes:
        return base64.b64decode(re.sub(r"\\n|[^A-Za-z0-9+/=]", "", b64))

    shown = re.search(r'id="_anim_img[0-9a-f]+" src="data:image/png;base64,([^"]+)"', dom)
    frames = re.findall(r'frames\[(\d+)\] = "data:image/png;base64,([^"]*)"', page)
    assert shown and frames
    hits = [int(k) for k, f in frames if png(f) == png(shown.group(1))]
    assert len(hits) == 1
    return hits[0]


def test_animation_plays_offline(tmp_path):
    code = (
        "from IPython.display import HTML, display\n"
        "from flatlab import paper\n"
        "from flatlab.plotting.animation import animate_formation, animation_html\n"
        "from flatlab.simulate import simulate_formation\n"
        "res = simulate_formation(paper.formation(), initial=paper.table2_initial_poses(),\n"
        "                         duration=3.0, dt=0.05)\n"
        "display(HTML(animation_html(animate_formation(res, frames=20, fps=10, dpi=40))))"
    )
    nb_dir = tmp_path / "nbs"
    nb_dir.mkdir()
    cells = [nbformat.v4.new_markdown_cell("# Moving"), nbformat.v4.new_code_cell(code)]
    nbformat.write(nbformat.v4.new_notebook(cells=cells), nb_dir / "01-moving.ipynb")
    out = tmp_path / "site"
    build_report(nb_dir, out, timeout=120)
    page_file = out / "01-moving.html"
    page = page_file.read_text(encoding="utf-8")
    # 20 frames at 10 frames/s, looping, started by the page itself: a few frames on after
    # 1 s, about five more half a second later (never the first frame standing still; the
    # browser's clock is loose on a loaded machine, so "later" is 2 to 14 frames on)
    early = _shown_frame(_dom(page_file.as_uri(), budget=1000), page)
    late = _shown_frame(_dom(page_file.as_uri(), budget=1500), page)
    assert early > 0 and (late - early) % 20 in range(2, 15), (early, late)
