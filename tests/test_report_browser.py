"""The rendered report in a real browser, offline: maths typeset, animations playing, the
front page's thumbnails shown and its pages numbered.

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


def _dom(url: str, budget: int = 10000, extra: tuple[str, ...] = ()) -> str:
    """The page's DOM after ``budget`` ms of (virtual) time in headless Chromium."""
    cmd = [
        CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--host-resolver-rules=MAP * ~NOTFOUND", f"--virtual-time-budget={budget}", *extra,
        "--dump-dom", url,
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


# A page in the report's folder that opens one of its pages in a frame and writes what the
# browser made of it into its own DOM as JSON (file pages may read each other with
# --allow-file-access-from-files). ``look`` is the body of a function of the frame's document.
_PROBE = """<!DOCTYPE html><html><body><pre id="probe">not loaded</pre>
<iframe id="page" src="%s" style="width:1280px;height:4000px;border:0"></iframe>
<script>
document.getElementById("page").addEventListener("load", function () {
  var d = this.contentDocument;
  setTimeout(function () {
    var look = function (d) { %s };
    document.getElementById("probe").textContent = JSON.stringify(look(d));
  }, 1500);
});
</script></body></html>"""


def _probe(out, page: str, look: str):
    import html
    import json

    (out / "probe.html").write_text(_PROBE % (page, look), encoding="utf-8")
    dom = _dom((out / "probe.html").as_uri(), budget=8000,
               extra=("--allow-file-access-from-files",))  # fmt: skip
    found = re.search(r'<pre id="probe">(.*?)</pre>', dom, flags=re.S)
    assert found, dom[-2000:]
    return json.loads(html.unescape(found.group(1)))


_CARDS = """
  var cards = Array.from(d.querySelectorAll("li.flatlab-card")).map(function (li) {
    var img = li.querySelector("img");
    return {title: li.querySelector(".flatlab-card-title").textContent,
            img: img ? [img.getAttribute("src"), img.complete, img.naturalWidth,
                        Math.round(img.getBoundingClientRect().width)] : null};
  });
  var head = d.querySelector(".flatlab-headline img");
  return {cards: cards, headline: head ? head.naturalWidth : null,
          maths: d.querySelectorAll("mjx-container").length};
"""


def _stored(monkeypatch):
    """Let the report take the notebooks' stored outputs instead of executing them."""
    import flatlab.report as report

    monkeypatch.setattr(report, "_execute", lambda path, timeout: nbformat.read(path, 4))


def test_front_page_thumbnails_and_numbers(tmp_path, monkeypatch):
    import base64
    import io

    from PIL import Image

    def png(colour: str) -> str:
        buf = io.BytesIO()
        Image.new("RGB", (800, 400), colour).save(buf, "PNG")
        return base64.b64encode(buf.getvalue()).decode()

    def figure(colour: str):
        cell = nbformat.v4.new_code_cell("plt.show()")
        cell.outputs = [nbformat.v4.new_output("display_data", data={"image/png": png(colour)})]
        return cell

    md = nbformat.v4.new_markdown_cell
    nb_dir = tmp_path / "nbs"
    nb_dir.mkdir()
    notebooks = {
        "00-start": [md("# 00 · Start\n\nA first run."), figure("red")],
        "01-overview": [md("# 01 · Overview\n\nThe index."),
                        md("## The problem\n\nA unicycle, $\\dot\\theta = \\omega$."),
                        md("## The notebooks, in reading order"), figure("green")],
        "14-compare": [md("# Controller comparison\n\nNo number in its heading."), figure("blue")],
        "15-last": [md("# 15 · Last\n\nNo figure.")],
    }  # fmt: skip
    for stem, cells in notebooks.items():
        nbformat.write(nbformat.v4.new_notebook(cells=cells), nb_dir / f"{stem}.ipynb")
    _stored(monkeypatch)  # the stored outputs stand in for execution: this is about the view
    out = tmp_path / "site"
    build_report(nb_dir, out)
    seen = _probe(out, "index.html", _CARDS)
    titles = [c["title"] for c in seen["cards"]]
    assert titles == ["00 · Start", "01 · Overview", "14 · Controller comparison", "15 · Last"]
    thumbs = [c["img"] for c in seen["cards"]]
    assert thumbs[3] is None  # no figure, no image
    for (src, complete, natural, shown), stem in zip(thumbs[:3], notebooks, strict=False):
        assert src == f"figures/{stem}.png"
        assert complete and natural == 560  # decoded from the file beside the page, offline
        assert 200 <= shown <= 560  # shown at card size, inside its card
    assert seen["headline"] == 800
    assert seen["maths"] >= 1  # the overview's formula, typeset on the front page


_LAYOUT = """
  var scrolling = [];
  d.querySelectorAll(".jp-OutputArea-output, .jp-MarkdownOutput, mjx-container").forEach(
    function (el) {
      var st = d.defaultView.getComputedStyle(el);
      var y = (st.overflowY == "auto" || st.overflowY == "scroll") &&
              el.scrollHeight > el.clientHeight + 1;
      var x = (st.overflowX == "auto" || st.overflowX == "scroll") &&
              el.scrollWidth > el.clientWidth + 1;
      if (x || y) { scrolling.push(el.className || el.tagName); }
    });
  var broken = [];
  d.querySelectorAll(".jp-OutputArea-output pre").forEach(function (pre) {
    var text = pre.firstChild, re = /\\S+/g, m;
    if (!text || text.nodeType != 3) { return; }
    while ((m = re.exec(text.data)) !== null) {
      var r = d.createRange();
      r.setStart(text, m.index);
      r.setEnd(text, m.index + m[0].length);
      var tops = Array.from(r.getClientRects()).map(function (q) { return Math.round(q.top); });
      if (new Set(tops).size > 1) { broken.push(m[0]); }
    }
  });
  var maths = Array.from(d.querySelectorAll('mjx-container[display="true"]')).map(
    function (m) { return Math.round(m.getBoundingClientRect().width); });
  var anim = d.querySelector(".animation img"), fig = d.querySelector(".jp-RenderedImage img");
  return {scrolling: scrolling, broken: broken, maths: maths,
          column: Math.round(d.querySelector(".jp-OutputArea-output").clientWidth),
          anim: anim ? Math.round(anim.getBoundingClientRect().width) : null,
          fig: fig ? Math.round(fig.getBoundingClientRect().width) : null};
"""


def test_pages_without_scroll_bars_or_broken_words(tmp_path, monkeypatch):
    import base64
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.new("RGB", (700, 300), "gray").save(buf, "PNG")
    figure = nbformat.v4.new_code_cell("plt.show()")
    figure.outputs = [nbformat.v4.new_output(
        "display_data", data={"image/png": base64.b64encode(buf.getvalue()).decode()})]
    frame = base64.b64encode(buf.getvalue()).decode()
    player = ('<div class="animation"><img id="_anim_img1" src="data:image/png;base64,'
              f'{frame}"><div class="anim-controls">controls</div></div>')
    words = " ".join(f"word{i:03d}withalongtail" for i in range(60))
    wide = "+".join(f"x_{{{i}}}" for i in range(120))
    code = nbformat.v4.new_code_cell("show()")
    code.outputs = [
        nbformat.v4.new_output("stream", name="stdout", text=words + "\n"),
        nbformat.v4.new_output("display_data", data={"text/latex": (
            "$$\\begin{bmatrix}\\cos\\theta & -v\\sin\\theta \\\\ \\sin\\theta & "
            "v\\cos\\theta\\end{bmatrix}$$")}),
        nbformat.v4.new_output("display_data", data={"text/latex": f"$${wide}$$"}),
        nbformat.v4.new_output("display_data", data={"text/html": player}),
    ]  # fmt: skip
    md = nbformat.v4.new_markdown_cell(f"# 01 · Layout\n\n$${wide}$$\n\n$$\\sum_{{k=0}}^n k$$")
    nb_dir = tmp_path / "nbs"
    nb_dir.mkdir()
    nbformat.write(nbformat.v4.new_notebook(cells=[md, figure, code]), nb_dir / "01-layout.ipynb")
    _stored(monkeypatch)
    out = tmp_path / "site"
    build_report(nb_dir, out)
    seen = _probe(out, "01-layout.html", _LAYOUT)
    assert seen["scrolling"] == []  # no maths or output with a scroll bar of its own
    assert seen["broken"] == []  # the long printed line wraps between words only
    assert len(seen["maths"]) == 4 and max(seen["maths"]) <= seen["column"]  # wide ones shrunk
    assert seen["fig"] == 700 and seen["anim"] == 700  # the animation as wide as the figure
