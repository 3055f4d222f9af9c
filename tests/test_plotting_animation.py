"""Tests for flatlab.plotting.animation and the one-colour-per-robot rule."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.colors import to_hex
from PIL import Image

from flatlab import paper
from flatlab.plotting import plot_formation_errors, plot_paths, plot_tracking_errors
from flatlab.plotting.animation import (
    GIF_FPS,
    GIF_MAX_FRAMES,
    GIF_MAX_FRAMES_CROWD,
    MAX_LEGEND_ROBOTS,
    animate_formation,
    animation_html,
    gif_timing,
    robot_colors,
    save_gif,
)
from flatlab.simulate import simulate_formation


@pytest.fixture(scope="module")
def run():
    fm = paper.formation()
    return simulate_formation(fm, initial=paper.table2_initial_poses(), duration=4.0, dt=0.02)


def _artists(anim, k):
    anim._init_draw()
    return anim._func(k)


def test_bodies_follow_the_robots(run):
    anim = animate_formation(run, frames=5)
    k = len(run.t) - 1
    traces, *rest = _artists(anim, k)[:1], _artists(anim, k)
    bodies = next(a for a in rest[0] if hasattr(a, "get_paths"))
    outlines = [p.vertices[:5] for p in bodies.get_paths()]
    assert len(outlines) == 3
    for i, verts in enumerate(outlines):
        x, y, th = run.state[k, i, :3]
        nose = verts[3]  # the pointed front lies ahead of the robot along its heading
        ahead = np.array([np.cos(th), np.sin(th)]) @ (nose - [x, y])
        assert ahead > 0
        np.testing.assert_allclose(verts.mean(axis=0), [x, y], atol=0.2)
    # the traces end where the robots are
    line = traces[0]
    assert np.allclose(line.get_xydata()[-1], run.state[k, 0, :2])


def test_slot_links_join_parent_and_slot(run):
    anim = animate_formation(run, frames=3)
    artists = _artists(anim, 0)
    links = next(a for a in artists if getattr(a, "get_color", None) and a.get_color() == "0.45")
    xy = links.get_xydata()
    pts = xy[~np.isnan(xy).any(axis=1)]
    slots = run.reference[0, 1:, :, 0]
    leader = run.state[0, 0, :2]
    expect = np.concatenate([[leader, s] for s in slots])
    np.testing.assert_allclose(pts, expect)


def test_gif_and_html(run, tmp_path):
    anim = animate_formation(run, frames=4, fps=5)
    path = save_gif(anim, tmp_path / "f.gif")
    with Image.open(path) as im:
        assert im.n_frames == 4
    page = animation_html(anim)
    assert page.count("data:image/png;base64") == 4
    assert "font-awesome" not in page and "play_animation()" in page


def test_spread_draws_every_trial():
    fm = paper.formation()
    rng = np.random.default_rng(3)
    x0 = paper.table2_initial_poses()[None] + rng.normal(0, 0.05, (7, 3, 3))
    res = simulate_formation(fm, initial=x0, duration=2.0, dt=0.02)
    anim = animate_formation(res, frames=3, trial=2)
    artists = _artists(anim, 10)
    clouds = [a for a in artists if getattr(a, "get_marker", lambda: None)() == "."]
    assert len(clouds) == 3
    np.testing.assert_allclose(clouds[1].get_xydata(), res.state[10, :, 1, :2])
    with pytest.raises(ValueError, match="trial"):
        animate_formation(res, trial=7)
    with pytest.raises(ValueError, match="frames"):
        animate_formation(res, frames=1)


def test_one_colour_per_robot_in_every_figure(run):
    want = [to_hex(c) for c in robot_colors(3)]

    def colours(fig, labels):
        out = {}
        for ax in fig.axes:
            for line in ax.get_lines():
                if line.get_label() in labels:
                    out.setdefault(line.get_label(), set()).add(to_hex(line.get_color()))
        return out

    names = list(run.names)
    for fig in (plot_paths(run), plot_tracking_errors(run), plot_formation_errors(run)):
        for name, cols in colours(fig, names).items():
            assert cols == {want[names.index(name)]}, (fig, name)
    anim = animate_formation(run, frames=2)
    traces = [a for a in _artists(anim, 0) if getattr(a, "get_label", lambda: "")() in names]
    assert [to_hex(t.get_color()) for t in traces] == want


def test_gif_timing_is_real_time_until_its_frame_bound():
    assert gif_timing(15.0) == (int(15.0 * GIF_FPS) + 1, 1.0)
    frames, speedup = gif_timing(1000.0)
    assert frames == GIF_MAX_FRAMES
    assert speedup == pytest.approx(1000.0 * GIF_FPS / (GIF_MAX_FRAMES - 1))
    assert gif_timing(1000.0, robots=MAX_LEGEND_ROBOTS + 1)[0] == GIF_MAX_FRAMES_CROWD
    assert gif_timing(0.0) == (2, 1.0)
    with pytest.raises(ValueError, match="duration"):
        gif_timing(float("nan"))


def test_cli_animate_writes_gif(tmp_path, capsys):
    from pathlib import Path

    from flatlab.cli import main

    scenario = Path(__file__).resolve().parents[1] / "examples" / "paper.toml"
    out = tmp_path / "out"
    assert main(["simulate", str(scenario), "--out", str(out), "--animate"]) == 0
    with Image.open(out / "formation.gif") as im:
        # the 15 s run in real time at GIF_FPS (one frame more than the intervals), and at
        # the width of the other figures
        assert im.n_frames == 76 and im.size == (800, 540)
        played = 0
        for k in range(im.n_frames):
            im.seek(k)
            played += im.info["duration"]
        assert abs(played / 1000 - 15.0) <= 1 / GIF_FPS + 1e-9
    with Image.open(out / "paths.png") as png:  # the static figure it sits beside (tight box)
        assert abs(png.size[0] - 800) <= 0.1 * png.size[0]
    assert f"wrote {out / 'formation.gif'}" in capsys.readouterr().out
    assert main(["simulate", str(scenario), "--animate"]) == 2
    err = capsys.readouterr().err
    assert "--animate needs --out" in err and err.count("\n") == 1


def _first_frame_size(html: str) -> tuple[int, int]:
    """Pixel size of the first PNG frame embedded in an animation's HTML."""
    import base64
    import io
    import re

    # the player's JavaScript strings break the base64 text with a backslash and a newline
    m = re.search(r"data:image/png;base64,([A-Za-z0-9+/=\\\n]+)", html)
    assert m, "no embedded PNG frame"
    data = base64.b64decode(re.sub(r"[\\\n]", "", m.group(1)))
    return Image.open(io.BytesIO(data)).size


def test_animations_default_to_the_static_figures_width(run):
    anim = animate_formation(run, frames=2)
    # 8.0 x 5.4 in at 100 dpi: the width of --animate's GIF and about the report's figures
    assert _first_frame_size(animation_html(anim)) == (800, 540)


@pytest.mark.parametrize("page", ["00-quick-start", "07-formation-control"])
def test_the_notebooks_animations_are_800_px_wide(page):
    import json
    from pathlib import Path

    nb = json.loads((Path(__file__).resolve().parents[1] / "notebooks" / f"{page}.ipynb")
                    .read_text())
    sizes = []
    for cell in nb["cells"]:
        for out in cell.get("outputs", []):
            html = "".join(out.get("data", {}).get("text/html", ""))
            if 'class="animation"' in html or "anim-slider" in html:
                sizes.append(_first_frame_size(html))
    assert sizes, f"{page} has no animation output"
    assert all(s == (800, 540) for s in sizes), sizes
