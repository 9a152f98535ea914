"""The replay page: one self-contained HTML file (meshcat's viewer inlined, the scene embedded).

The page follows ``meshcat.Visualizer.static_html()`` (meshcat's ``main.min.js`` inlined, the
scene as msgpack commands for ``viewer.handle_command_bytearray``) but needs no zmq server: the
commands are msgpack-encoded here, base64-encoded into a JSON block, and decoded synchronously
in order (meshcat's own page uses ``fetch`` on data URLs, which gives no ordering guarantee).
Once the commands are run, meshes stored without normals get them; then the page's player
starts (``_PLAYER_JS``: the controls, the overlay, the camera framing; ``window.mobmanReplay``
exposes its state) and ``window.mobmanReplayReady`` is set (the browser tests wait for it).
"""

from __future__ import annotations

import base64
import html
import json
import re
from pathlib import Path
from typing import Any

import umsgpack

__all__ = ["encode", "page"]


def encode(command: Any, *, single_precision: bool = False) -> str:
    """A meshcat command (an object with ``lower()``, or its lowered dict) as base64 msgpack.

    Args:
        command: The command.
        single_precision: Pack floats as float32 (keyframes: 4 bytes a value instead of 8).

    Returns:
        The base64 text.
    """
    data = command.lower() if hasattr(command, "lower") else command
    packed = (umsgpack.packb(data, force_float_precision="single") if single_precision
              else umsgpack.packb(data))
    return base64.b64encode(packed).decode("ascii")


def viewer_js() -> str:
    """The bundled viewer script of meshcat (``viewer/dist/main.min.js`` of the installed meshcat)."""
    from meshcat import viewer_assets_path

    from mobman_pin.replay import ReplayError

    path = Path(viewer_assets_path()) / "dist" / "main.min.js"
    if not path.is_file():  # pragma: no cover - broken meshcat install
        raise ReplayError(f"meshcat's viewer script is missing ({path}); reinstall meshcat")
    return path.read_text(encoding="utf-8")


_STYLE = """
body { margin: 0; font: 13px sans-serif; color: #222; }
#meshcat-pane { width: 100vw; height: 100vh; overflow: hidden; }
#mobman-title { position: absolute; left: 10px; top: 8px; font-size: 14px; font-weight: bold;
  pointer-events: none; text-shadow: 0 0 3px #fff; }
#mobman-panel { position: absolute; left: 8px; top: 30px; padding: 6px 8px;
  background: rgba(255, 255, 255, 0.86); border-radius: 6px; box-shadow: 0 1px 4px #0004; }
#mobman-panel canvas { display: block; }
#mobman-values { font: 12px monospace; white-space: pre; margin-top: 3px; }
#mobman-arrow-scale { font-size: 12px; margin-top: 2px; }
#mobman-arrow-scale .swatch { display: inline-block; width: 10px; height: 10px;
  border-radius: 5px; vertical-align: -1px; }
#mobman-controls { position: absolute; left: 0; right: 0; bottom: 0; display: flex;
  align-items: center; gap: 10px; padding: 6px 12px; background: rgba(255, 255, 255, 0.9);
  box-shadow: 0 -1px 4px #0003; }
#mobman-controls button { font-size: 14px; min-width: 70px; padding: 3px 8px; }
#mobman-time { flex: 1; min-width: 120px; }
#mobman-readout { font: 13px monospace; min-width: 170px; text-align: right; }
"""

_BODY = """
<div id="meshcat-pane"></div>
<div id="mobman-title">@@TITLE@@</div>
<div id="mobman-panel" title="click to hide or show the plots">
  <div id="mobman-plots"><canvas id="mobman-overlay" width="320" height="10"></canvas></div>
  <div id="mobman-values"></div>
  <div id="mobman-arrow-scale"></div>
</div>
<div id="mobman-controls">
  <button id="mobman-play" type="button" title="play / pause (space)">&#9654; play</button>
  <input id="mobman-time" type="range" min="0" max="0" step="1" value="0"
         title="time (arrow keys: one frame)">
  <span id="mobman-readout">t = 0.00 s</span>
  <label>speed <select id="mobman-speed">
    <option value="0.1">0.1&times;</option><option value="0.25">0.25&times;</option>
    <option value="0.5">0.5&times;</option><option value="1" selected>1&times;</option>
    <option value="2">2&times;</option><option value="4">4&times;</option>
  </select></label>
  <label><input id="mobman-loop" type="checkbox"> loop</label>
  <label title="move the camera with the robot"><input id="mobman-follow" type="checkbox">
    follow</label>
  <button id="mobman-frame" type="button" title="frame the robot and the contact">view</button>
</div>
"""

# The player: meshcat's animator stays paused and is seeked to the page's own clock, so the
# controls, the overlay's cursor and the camera (when following) move together.
_PLAYER_JS = r"""
(function () {
  var meta = JSON.parse(document.getElementById("mobman-replay-meta").textContent);
  var anim = viewer.animator;
  anim.pause();
  var fps = meta.fps, nFrames = meta.n_frames, T = meta.duration, t0 = meta.t0;
  var cam = meta.camera, ov = meta.overlay || {};
  function el(id) { return document.getElementById(id); }
  var playBtn = el("mobman-play"), slider = el("mobman-time"), readout = el("mobman-readout"),
      speedSel = el("mobman-speed"), loopBox = el("mobman-loop"), followBox = el("mobman-follow"),
      values = el("mobman-values"), canvas = el("mobman-overlay");
  slider.max = String(nFrames - 1);
  var state = {time: 0, frame: 0, playing: false, speed: 1, loop: meta.start !== "once",
               follow: !!cam.follow, userMoved: false, wraps: 0};
  loopBox.checked = state.loop;
  followBox.checked = state.follow;
  var camNode = viewer.scene_tree.find(["Cameras", "default"]);

  function trackCentre(time) {
    var f = cam.track_frames, tr = cam.track, k = time * fps;
    if (f.length === 1 || k <= f[0]) return tr[0];
    for (var i = 1; i < f.length; i++) {
      if (k <= f[i]) {
        var a = (k - f[i - 1]) / (f[i] - f[i - 1]), p = tr[i - 1], q = tr[i];
        return [p[0] + a * (q[0] - p[0]), p[1] + a * (q[1] - p[1]), p[2] + a * (q[2] - p[2])];
      }
    }
    return tr[tr.length - 1];
  }
  // The camera and the orbit controls' target are in three.js' world frame (y up): meshcat's
  // /Cameras/default/rotated node undoes the scene's rotation, and /Cameras/default stays at
  // the identity, so meshcat's world (x, y, z) is (x, z, -y) here.
  function three(p) { return [p[0], p[2], -p[1]]; }
  function target() { return three(state.follow ? trackCentre(state.time) : cam.center); }
  // Following: move the camera and its target with the robot, keeping the user's orbit.
  function placeTarget() {
    var c = target(), t = viewer.controls.target, p = viewer.camera.position;
    p.set(p.x + c[0] - t.x, p.y + c[1] - t.y, p.z + c[2] - t.z);
    t.set(c[0], c[1], c[2]);
    viewer.controls.update();
  }
  // The distance along the view direction at which every corner of the sampled boxes is in
  // the field of view (about the run's centre, or about each box's centre when following).
  function fitDistance(camera) {
    var u = cam.direction, up = Math.abs(u[2]) > 0.99 ? [0, 1, 0] : [0, 0, 1];
    function cross(a, b) {
      return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
    }
    function unit(a) { var n = Math.hypot(a[0], a[1], a[2]); return [a[0] / n, a[1] / n, a[2] / n]; }
    function dot(a, b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
    var f = [-u[0], -u[1], -u[2]], r = unit(cross(f, up)), v = cross(r, f);
    var tv = Math.tan(camera.fov * Math.PI / 360), th = tv * camera.aspect, d = 0;
    tv *= usableFraction();  // the control bar covers the bottom of the canvas
    cam.boxes.forEach(function (b, i) {
      var c = state.follow ? cam.track[i] : cam.center;
      for (var m = 0; m < 8; m++) {
        var p = [b[(m & 4) ? 3 : 0] - c[0], b[(m & 2) ? 4 : 1] - c[1], b[(m & 1) ? 5 : 2] - c[2]];
        var z = dot(p, u);
        d = Math.max(d, z + Math.abs(dot(p, r)) / th, z + Math.abs(dot(p, v)) / tv);
      }
    });
    return 1.08 * d + 0.02 * (state.follow ? cam.track_radius : cam.radius);
  }
  // The canvas height above the control bar, as a fraction of the canvas height; the view's
  // centre is moved up by half the bar so that the fit uses exactly that part.
  function usableFraction() {
    var h = viewer.renderer.domElement.clientHeight || window.innerHeight;
    var bar = el("mobman-controls").getBoundingClientRect().height;
    return h > 2 * bar ? (h - bar) / h : 1;
  }
  function offsetView() {
    var c = viewer.renderer.domElement, w = c.clientWidth || window.innerWidth,
        h = c.clientHeight || window.innerHeight;
    viewer.camera.setViewOffset(w, h, 0, 0.5 * (1 - usableFraction()) * h, w, h);
  }
  function frameCamera() {
    var camera = viewer.camera, r = state.follow ? cam.track_radius : cam.radius;
    offsetView();
    var d = fitDistance(camera), u = cam.direction;
    camNode.object.position.set(0, 0, 0);
    camNode.object.quaternion.set(0, 0, 0, 1);
    camNode.object.scale.set(1, 1, 1);
    var c = target(), w = three(u);
    camera.position.set(c[0] + d * w[0], c[1] + d * w[1], c[2] + d * w[2]);
    viewer.controls.target.set(c[0], c[1], c[2]);
    camera.near = Math.max(0.01, 0.005 * d);
    camera.far = Math.max(100, 10 * (d + r));
    camera.updateProjectionMatrix();
    viewer.controls.update();
    state.userMoved = false;
    viewer.set_dirty();
  }

  // -- overlay ------------------------------------------------------------------------------
  var panels = [];
  if (ov.lambda_h) panels.push({kind: "force", y: ov.lambda_h, yd: ov.lambda_d,
                                lo: ov.lambda_range.lo, hi: ov.lambda_range.hi,
                                clipped: ov.lambda_range.clipped, label: "\u03bb_h [N]"});
  if (ov.tracking_error) panels.push({kind: "log", y: ov.tracking_error,
                                      lo: ov.tracking_log_range[0], hi: ov.tracking_log_range[1],
                                      label: "\u2016\u03b6 \u2212 \u03b6_d\u2016"});
  var PW = 320, PH = 84, ML = 52, MR = 8, MT = 14, MB = 14;
  var dpr = window.devicePixelRatio || 1;
  canvas.style.width = PW + "px";
  canvas.style.height = (panels.length * PH) + "px";
  canvas.width = Math.round(PW * dpr);
  canvas.height = Math.round(panels.length * PH * dpr);
  if (!panels.length) el("mobman-panel").style.display = "none";
  function fmt(x) {
    var a = Math.abs(x);
    return (a !== 0 && (a < 1e-3 || a >= 1e5)) ? x.toExponential(2) : x.toPrecision(4);
  }
  function tx(k) { return ML + (nFrames > 1 ? k / (nFrames - 1) : 0) * (PW - ML - MR); }
  function drawOverlay() {
    var ctx = canvas.getContext("2d");
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, PW, panels.length * PH);
    ctx.font = "11px sans-serif";
    panels.forEach(function (p, i) {
      var top = i * PH + MT, bottom = (i + 1) * PH - MB;
      function ty(v) {
        if (p.kind === "log") v = Math.log10(Math.max(v, Math.pow(10, p.lo)));
        return bottom - (v - p.lo) / (p.hi - p.lo) * (bottom - top);
      }
      ctx.strokeStyle = "#999"; ctx.lineWidth = 1; ctx.setLineDash([]);
      ctx.strokeRect(ML, top, PW - ML - MR, bottom - top);
      ctx.fillStyle = "#333"; ctx.textAlign = "right";
      var lab = p.kind === "log" ? function (v) { return "1e" + Math.round(v); } : fmt;
      var ticks = p.kind === "log" ? [Math.ceil(p.lo), Math.floor(p.hi)] : [p.lo, p.hi];
      ticks.forEach(function (v) {
        var y = bottom - (v - p.lo) / (p.hi - p.lo) * (bottom - top);
        ctx.fillText(lab(v), ML - 3, y + 4);
      });
      ctx.textAlign = "left";
      ctx.fillText(p.label + (p.clipped ? "  (start-up peak off scale)" : ""), ML + 2, top - 3);
      ctx.textAlign = "center";
      ctx.fillText("t [s]", (ML + PW - MR) / 2, bottom + 12);
      ctx.textAlign = "left";
      ctx.fillText((t0).toFixed(0), ML, bottom + 12);
      ctx.textAlign = "right";
      ctx.fillText((t0 + T).toFixed(T < 10 ? 1 : 0), PW - MR, bottom + 12);
      ctx.save();
      ctx.beginPath(); ctx.rect(ML, top, PW - ML - MR, bottom - top); ctx.clip();
      function line(ys, color, dash) {
        ctx.strokeStyle = color; ctx.lineWidth = 1.5; ctx.setLineDash(dash);
        ctx.beginPath();
        for (var k = 0; k < ys.length; k++) {
          if (k === 0) ctx.moveTo(tx(k), ty(ys[k])); else ctx.lineTo(tx(k), ty(ys[k]));
        }
        ctx.stroke();
      }
      if (p.yd) line(p.yd, "#000", [5, 3]);
      line(p.y, "#1f77b4", []);
      ctx.restore();
      var x = tx(state.frame);
      ctx.strokeStyle = "#d62728"; ctx.lineWidth = 1.5; ctx.setLineDash([]);
      ctx.beginPath(); ctx.moveTo(x, top); ctx.lineTo(x, bottom); ctx.stroke();
      var yc = Math.min(bottom, Math.max(top, ty(p.y[state.frame])));
      ctx.fillStyle = "#d62728"; ctx.beginPath(); ctx.arc(x, yc, 3, 0, 2 * Math.PI); ctx.fill();
    });
    var k = state.frame, text = [];
    if (ov.lambda_h) text.push("\u03bb_h = " + fmt(ov.lambda_h[k]) + " N" +
                               (ov.lambda_d ? "   \u03bb_d = " + fmt(ov.lambda_d[k]) + " N" : ""));
    if (ov.tracking_error) text.push("\u2016\u03b6 \u2212 \u03b6_d\u2016 = " +
                                     fmt(ov.tracking_error[k]) + " [m, rad]");
    values.textContent = text.join("\n");
  }
  if (meta.arrow) {
    el("mobman-arrow-scale").innerHTML =
      '<span class="swatch" style="background:#e61a0d"></span> force arrow: ' +
      fmt(meta.arrow.reference_force) + " N \u21a6 " + fmt(meta.arrow.reference_length) +
      " m (" + fmt(meta.arrow.force_scale) + ' m/N) &nbsp; <span class="swatch" ' +
      'style="background:#ffcc00"></span> contact point';
  } else if (meta.overlay && meta.overlay.lambda_h === undefined) {
    el("mobman-arrow-scale").style.display = "none";
  }

  // -- time -----------------------------------------------------------------------------------
  function setTime(time) {
    time = Math.max(0, Math.min(T, Number(time) || 0));
    state.time = time;
    state.frame = Math.max(0, Math.min(nFrames - 1, Math.round(time * fps)));
    anim.seek(time);
    if (state.follow) placeTarget();
    slider.value = String(state.frame);
    readout.textContent = "t = " + (t0 + time).toFixed(2) + " s / " + (t0 + T).toFixed(2) + " s";
    drawOverlay();
    viewer.set_dirty();
  }
  function setPlaying(on) {
    if (on && T <= 0) on = false;
    if (on && state.time >= T && !state.loop) setTime(0);
    state.playing = on;
    playBtn.innerHTML = on ? "&#10074;&#10074; pause" : "&#9654; play";
  }
  var last = null;
  function tick(now) {
    requestAnimationFrame(tick);
    if (!state.playing) { last = null; return; }
    if (last === null) { last = now; return; }
    var time = state.time + Math.min(0.25, (now - last) / 1000) * state.speed;
    last = now;
    if (time >= T) {
      if (state.loop) { time -= T * Math.floor(time / T); state.wraps++; }
      else { time = T; setPlaying(false); }
    }
    setTime(time);
  }
  playBtn.addEventListener("click", function () { setPlaying(!state.playing); });
  slider.addEventListener("input", function () { setTime(Number(slider.value) / fps); });
  speedSel.addEventListener("change", function () { state.speed = Number(speedSel.value); });
  loopBox.addEventListener("change", function () { state.loop = loopBox.checked; });
  followBox.addEventListener("change", function () {
    state.follow = followBox.checked; frameCamera();
  });
  el("mobman-frame").addEventListener("click", frameCamera);
  viewer.controls.addEventListener("start", function () { state.userMoved = true; });
  window.addEventListener("resize", function () {
    requestAnimationFrame(function () {
      if (state.userMoved) { offsetView(); viewer.set_dirty(); } else frameCamera();
    });
  });
  el("mobman-panel").addEventListener("click", function () {
    var c = el("mobman-plots");
    c.style.display = c.style.display === "none" ? "" : "none";
  });
  document.addEventListener("keydown", function (e) {
    // the controls handle their own keys (a focused button is clicked by space already)
    if (e.target && /^(SELECT|INPUT|BUTTON)$/.test(e.target.tagName)) return;
    if (e.key === " ") { setPlaying(!state.playing); e.preventDefault(); }
    else if (e.key === "ArrowRight") setTime((state.frame + 1) / fps);
    else if (e.key === "ArrowLeft") setTime((state.frame - 1) / fps);
  });
  viewer.set_3d_pane_size();
  frameCamera();
  setTime(0);
  setPlaying(meta.start !== "paused");
  requestAnimationFrame(tick);
  window.mobmanReplay = {state: state, meta: meta, setTime: setTime, setPlaying: setPlaying,
                         frameCamera: frameCamera};
})();
"""

_PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><meta name="generator" content="mobman-pin replay"><title>@@TITLE@@</title>
<style>@@STYLE@@</style></head>
<body>
@@BODY@@
<script type="application/json" id="mobman-replay-meta">@@META@@</script>
<script type="application/json" id="mobman-replay-commands">@@COMMANDS@@</script>
<script>
@@VIEWER_JS@@
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
(function () {
  function bytes(b64) {
    var s = atob(b64), a = new Uint8Array(s.length);
    for (var i = 0; i < s.length; i++) a[i] = s.charCodeAt(i);
    return a;
  }
  var cmds = JSON.parse(document.getElementById("mobman-replay-commands").textContent);
  for (var i = 0; i < cmds.length; i++) viewer.handle_command_bytearray(bytes(cmds[i]));
  // meshes are shipped without normals: compute them once, here (shared geometries once)
  viewer.scene.traverse(function (o) {
    if (o.isMesh && o.geometry && o.geometry.isBufferGeometry &&
        !o.geometry.attributes.normal) o.geometry.computeVertexNormals();
  });
  viewer.set_dirty();
})();
</script>
<script>
@@PLAYER_JS@@
window.mobmanReplayReady = true;
</script>
</body>
</html>
"""


def page(title: str, meta: dict[str, Any], encoded: list[str]) -> str:
    """The HTML page.

    Args:
        title: The page title (escaped here).
        meta: JSON-able facts about the replay, embedded in ``#mobman-replay-meta``.
        encoded: The commands from :func:`encode`, run in order.

    Returns:
        The HTML text.
    """
    meta_json = json.dumps(meta).replace("</", "<\\/")
    title = html.escape(title or "mobman-pin replay")
    parts = {"TITLE": title, "STYLE": _STYLE, "BODY": _BODY.replace("@@TITLE@@", title),
             "META": meta_json, "COMMANDS": json.dumps(encoded), "VIEWER_JS": viewer_js(),
             "PLAYER_JS": _PLAYER_JS}
    # one pass: the inserted texts (the viewer script above all) are not scanned again
    return re.sub(r"@@([A-Z_]+)@@", lambda m: parts[m.group(1)], _PAGE)
