"""The self-contained HTML viewer (`plots.html_viewer`), checked in a real browser:
headless Chromium (`.ci/run` installs Debian's package where it can; the browser test
is skipped where no Chromium is found)."""

import json
import re
import shutil
import subprocess

import numpy as np
import pytest
from PIL import Image

from aspace_jax.core import body
from aspace_jax.plots import html_viewer
from tests.helpers import walker_joints

#: the canvas's top-left corner in the page: the body's 8 px margin and its 1 px border
CANVAS_AT = 9

BROWSER = next((shutil.which(b) for b in ("chromium", "chromium-browser", "google-chrome") if shutil.which(b)), None)


def _projection(points, view):
    """The viewer's orthographic view, written out: about the centre, turn by the
    azimuth a about the vertical, tilt by the elevation e, scale, image rows down."""
    X, Y, Z = (np.asarray(points, float) - view["centre"]).T
    a, e = view["azimuth"], view["elevation"]
    right = X * np.cos(a) + Z * np.sin(a)
    depth = Z * np.cos(a) - X * np.sin(a)
    up = Y * np.cos(e) - depth * np.sin(e)
    return np.stack([view["width"] / 2 + view["scale"] * right, view["height"] / 2 - view["scale"] * up], -1)


@pytest.fixture(scope="module")
def walk():
    J = walker_joints(0, 3.0, 30.0)
    return J, J + np.array([0.0, 0.0, 0.05])


def _data(text):
    return json.loads(re.search(r"const D = (\{.*?\});\n", text, re.S).group(1).replace("<\\/", "</"))


def test_page_embeds_the_motion_and_needs_no_network(walk):
    J, G = walk
    text = html_viewer.page(J, 30.0, truth=G, title="walker </script>")
    assert "http" not in text and "src=" not in text  # nothing fetched when viewed
    d = _data(text)
    np.testing.assert_allclose(np.array(d["joints"]), J, atol=5e-5)  # 0.1 mm
    np.testing.assert_allclose(np.array(d["truth"]), G, atol=5e-5)
    assert d["fps"] == 30.0 and d["limbs"] == [[int(s), int(e)] for s, e in zip(body.LIMB_START, body.LIMB_END)]
    assert text.count("</script>") == 1  # the title's cannot end the script
    P = html_viewer.project(J[5], d["view"])
    np.testing.assert_allclose(P, _projection(J[5], d["view"]), atol=1e-9)
    # the whole motion fits the canvas
    allp = html_viewer.project(J, d["view"])
    assert allp.min() > 0 and (allp.max(axis=(0, 1)) < (d["view"]["width"], d["view"]["height"])).all()
    K = J.copy()
    K[3, body.HEAD] = np.nan
    assert _data(html_viewer.page(K, 30.0))["joints"][3][body.HEAD] is None
    with pytest.raises(ValueError, match="truth"):
        html_viewer.page(J, 30.0, truth=G[:-1])
    with pytest.raises(ValueError, match="fps"):
        html_viewer.page(J, 0.0)


def _shot(url, path, budget_ms):
    r = subprocess.run(
        [
            BROWSER,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--hide-scrollbars",
            "--window-size=760,620",
            f"--virtual-time-budget={budget_ms}",
            f"--screenshot={path}",
            url,
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0 and path.is_file(), r.stderr[-2000:]
    return np.asarray(Image.open(path).convert("RGB")).astype(int)


def _blue_near(img, xy, r=2):
    """Whether the estimate's colour is within r px of each point (x, y) of the page."""
    blue = np.array([0x1F, 0x77, 0xB4])
    out = []
    for x, y in np.round(xy).astype(int):
        patch = img[y - r : y + r + 1, x - r : x + r + 1]
        out.append(bool((np.abs(patch - blue).max(-1) <= 12).any()))
    return np.array(out)


@pytest.mark.skipif(BROWSER is None, reason="no Chromium on this machine")
def test_the_page_draws_the_motion_where_it_projects_and_animates(walk, tmp_path):
    """Frames 10 and 60 (``#frame=K``): the estimate's colour lies at every joint's
    projection of that frame; played (``#play``) the page shows other pixels later."""
    J, G = walk
    html_viewer.write_html(tmp_path / "v.html", J, 30.0, truth=G, title="walker")
    view = _data((tmp_path / "v.html").read_text())["view"]
    url = (tmp_path / "v.html").as_uri()
    shots = {}
    for k in (10, 60):
        img = _shot(f"{url}#frame={k}", tmp_path / f"f{k}.png", 300)
        at = _projection(J[k], view) + CANVAS_AT
        assert _blue_near(img, at).all(), k
        shots[k] = img
    # the two frames' skeletons are apart: frame 60's joints are not all blue in frame 10's shot
    assert not _blue_near(shots[10], _projection(J[60], view) + CANVAS_AT).all()
    early = _shot(f"{url}#play", tmp_path / "p0.png", 200)
    late = _shot(f"{url}#play", tmp_path / "p1.png", 1200)
    canvas = (slice(CANVAS_AT, CANVAS_AT + view["height"]), slice(CANVAS_AT, CANVAS_AT + view["width"]))
    moved = (np.abs(early[canvas] - late[canvas]).max(-1) > 0).mean()
    assert moved > 1e-3, moved
