"""A self-contained HTML viewer of a 3D motion: one file, the motion embedded as JSON
and drawn on a canvas by a short inline script (no network access when it is viewed).
It plays and pauses, scrubs, orbits (drag) and zooms (wheel), and toggles the joints
and the ground trajectory; a ground truth is drawn beside the estimate.

The page's view is an orthographic projection (`project`): the motion centred on the
middle of its bounding box, turned by the azimuth about the vertical, then tilted by
the elevation.  The script computes the same projection, so a test can say where a
joint must appear in a screenshot.  ``#frame=K`` in the address shows frame K,
``#play`` starts playing.
"""

from __future__ import annotations

import html
import json

import numpy as np

from aspace_jax.core import body
from aspace_jax.core.files import atomic_write

#: the canvas size (px) and the view the page opens with (radians)
WIDTH, HEIGHT = 720, 540
AZIMUTH, ELEVATION = 0.6, 0.35

#: colours of the estimate and the truth (matplotlib's tab:blue and tab:orange)
COLOURS = ("#1f77b4", "#ff7f0e")


def default_view(joints, truth=None, width: int = WIDTH, height: int = HEIGHT) -> dict:
    """The view the page opens with: centre (3,) m, the middle of the motion's bounding
    box (and the truth's); scale (px per metre) fitting its largest side (at least 2 m)
    into 85 % of the canvas's smaller side; azimuth and elevation (rad); width and
    height (px)."""
    pts = np.asarray(joints, float).reshape(-1, 3)
    if truth is not None:
        pts = np.concatenate([pts, np.asarray(truth, float).reshape(-1, 3)])
    pts = pts[np.isfinite(pts).all(-1)]
    lo, hi = pts.min(0), pts.max(0)
    extent = max(float((hi - lo).max()), 2.0)
    return dict(
        centre=(0.5 * (lo + hi)).tolist(),
        scale=0.85 * min(width, height) / extent,
        azimuth=AZIMUTH,
        elevation=ELEVATION,
        width=int(width),
        height=int(height),
    )


def project(points, view: dict) -> np.ndarray:
    """The page's projection of world points (…,3) (Y up) to canvas pixels (…,2):
    X, Y, Z about the view's centre; u = cos a·X + sin a·Z, w = −sin a·X + cos a·Z
    (depth), v = cos e·Y − sin e·w; pixel (W/2 + s·u, H/2 − s·v)."""
    p = np.asarray(points, float) - np.asarray(view["centre"])
    a, e, s = view["azimuth"], view["elevation"], view["scale"]
    u = np.cos(a) * p[..., 0] + np.sin(a) * p[..., 2]
    w = -np.sin(a) * p[..., 0] + np.cos(a) * p[..., 2]
    v = np.cos(e) * p[..., 1] - np.sin(e) * w
    return np.stack([view["width"] / 2 + s * u, view["height"] / 2 - s * v], axis=-1)


def _rounded(a):
    """(T,15,3) metres to lists rounded to 0.1 mm, None for a missing joint."""
    return [[None if not np.isfinite(j).all() else [round(float(x), 4) for x in j] for j in f] for f in a]


def page(joints, fps: float, truth=None, title: str = "motion") -> str:
    """The viewer's HTML of a motion: joints (T,15,3) world metres Y up at ``fps``,
    truth likewise (or None).  -> the page's text."""
    J = np.asarray(joints, float)
    if J.ndim != 3 or J.shape[1:] != (body.N_JOINTS, 3) or J.shape[0] < 1:
        raise ValueError(f"joints: expected (T,15,3) metres, got shape {J.shape}")
    if not fps > 0:
        raise ValueError(f"fps: expected a positive frame rate, got {fps}")
    G = None if truth is None else np.asarray(truth, float)
    if G is not None and G.shape != J.shape:
        raise ValueError(f"truth: expected the motion's shape {J.shape}, got {G.shape}")
    data = {
        "title": title,
        "fps": float(fps),
        "limbs": [[int(s), int(e)] for s, e in zip(body.LIMB_START, body.LIMB_END)],
        "pelvis": body.PELVIS,
        "joints": _rounded(J),
        "truth": None if G is None else _rounded(G),
        "view": default_view(J, G),
        "colours": COLOURS,
    }
    # "</" inside the JSON would end the script element
    blob = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    return _TEMPLATE.replace("__TITLE__", html.escape(title)).replace("__DATA__", blob)


def write_html(path, joints, fps: float, truth=None, title: str = "motion") -> None:
    """`page` written to ``path`` whole (`core.files.atomic_write`)."""
    text = page(joints, fps, truth, title)
    atomic_write(path, lambda fh: fh.write(text), binary=False)


_TEMPLATE = """<!doctype html>
<html><head><meta charset="utf-8"><title>__TITLE__</title>
<style>
body { font: 13px sans-serif; margin: 8px; background: #fff; }
canvas { border: 1px solid #ccc; cursor: grab; display: block; }
#bar { margin-top: 6px; display: flex; gap: 10px; align-items: center; }
#scrub { width: 360px; }
</style></head>
<body>
<canvas id="view"></canvas>
<div id="bar">
<button id="play">play</button>
<input id="scrub" type="range" min="0" value="0">
<span id="label"></span>
<label><input id="showJoints" type="checkbox" checked> joints</label>
<label><input id="showPath" type="checkbox" checked> trajectory</label>
</div>
<script>
"use strict";
const D = __DATA__;
const T = D.joints.length, V = Object.assign({}, D.view);
const canvas = document.getElementById("view"), ctx = canvas.getContext("2d");
canvas.width = V.width; canvas.height = V.height;
const scrub = document.getElementById("scrub"), label = document.getElementById("label");
const playBtn = document.getElementById("play");
scrub.max = T - 1;
let frame = 0, playing = false, t0 = 0, f0 = 0;

// the projection of html_viewer.project
function proj(p) {
  const X = p[0] - V.centre[0], Y = p[1] - V.centre[1], Z = p[2] - V.centre[2];
  const a = V.azimuth, e = V.elevation;
  const u = Math.cos(a) * X + Math.sin(a) * Z, w = -Math.sin(a) * X + Math.cos(a) * Z;
  const v = Math.cos(e) * Y - Math.sin(e) * w;
  return [V.width / 2 + V.scale * u, V.height / 2 - V.scale * v];
}

function skeleton(J, colour) {
  ctx.strokeStyle = colour; ctx.fillStyle = colour; ctx.lineWidth = 3;
  for (const [s, e] of D.limbs) {
    if (!J[s] || !J[e]) continue;
    const a = proj(J[s]), b = proj(J[e]);
    ctx.beginPath(); ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); ctx.stroke();
  }
  if (document.getElementById("showJoints").checked) {
    for (const j of J) {
      if (!j) continue;
      const q = proj(j);
      ctx.beginPath(); ctx.arc(q[0], q[1], 4, 0, 2 * Math.PI); ctx.fill();
    }
  }
}

function draw() {
  ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, V.width, V.height);
  if (document.getElementById("showPath").checked) {
    // the pelvis path on the floor (the motion's lowest point)
    let low = Infinity;
    for (const J of D.joints) for (const j of J) if (j) low = Math.min(low, j[1]);
    ctx.strokeStyle = "#999"; ctx.lineWidth = 1; ctx.beginPath();
    let first = true;
    for (const J of D.joints) {
      const p = J[D.pelvis];
      if (!p) continue;
      const q = proj([p[0], low, p[2]]);
      if (first) ctx.moveTo(q[0], q[1]); else ctx.lineTo(q[0], q[1]);
      first = false;
    }
    ctx.stroke();
  }
  if (D.truth) skeleton(D.truth[frame], D.colours[1]);
  skeleton(D.joints[frame], D.colours[0]);
  scrub.value = frame;
  label.textContent = D.title + ": frame " + frame + " of " + T + ", " + (frame / D.fps).toFixed(2) + " s";
}

// playback by timers, one a frame (timers, unlike animation frames, also run in a
// headless browser's virtual time, which the tests use)
let timer = null;
function tick() {
  if (!playing) return;
  frame = (f0 + Math.floor((performance.now() - t0) * D.fps / 1000)) % T;
  draw();
  timer = setTimeout(tick, 1000 / D.fps);
}

function setPlaying(on) {
  playing = on; playBtn.textContent = on ? "pause" : "play";
  clearTimeout(timer);
  if (on) { t0 = performance.now(); f0 = frame; tick(); }
}

playBtn.onclick = () => setPlaying(!playing);
scrub.oninput = () => { setPlaying(false); frame = +scrub.value; draw(); };
document.getElementById("showJoints").onchange = draw;
document.getElementById("showPath").onchange = draw;
let drag = null;
canvas.onmousedown = (ev) => { drag = [ev.clientX, ev.clientY, V.azimuth, V.elevation]; };
window.onmouseup = () => { drag = null; };
window.onmousemove = (ev) => {
  if (!drag) return;
  V.azimuth = drag[2] + (ev.clientX - drag[0]) * 0.01;
  V.elevation = Math.max(-1.5, Math.min(1.5, drag[3] + (ev.clientY - drag[1]) * 0.01));
  draw();
};
canvas.onwheel = (ev) => { ev.preventDefault(); V.scale *= Math.exp(-ev.deltaY * 0.001); draw(); };

const hash = new URLSearchParams(location.hash.slice(1));
if (hash.has("frame")) frame = Math.max(0, Math.min(T - 1, parseInt(hash.get("frame"), 10) || 0));
draw();
if (hash.has("play")) setPlaying(true);
</script>
</body></html>
"""
