"""The replay page: one self-contained HTML file (meshcat's viewer inlined, the scene embedded).

The page follows ``meshcat.Visualizer.static_html()`` (meshcat's ``main.min.js`` inlined, the
scene as msgpack commands for ``viewer.handle_command_bytearray``) but needs no zmq server: the
commands are msgpack-encoded here, base64-encoded into a JSON block, and decoded synchronously
in order (meshcat's own page uses ``fetch`` on data URLs, which gives no ordering guarantee).
Once the commands are run, meshes stored without normals get them, and
``window.mobmanReplayReady`` is set (the browser tests wait for it).
"""

from __future__ import annotations

import base64
import html
import json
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

    from . import ReplayError

    path = Path(viewer_assets_path()) / "dist" / "main.min.js"
    if not path.is_file():  # pragma: no cover - broken meshcat install
        raise ReplayError(f"meshcat's viewer script is missing ({path}); reinstall meshcat")
    return path.read_text(encoding="utf-8")


_PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{title}</title>
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#mobman-title {{ position: absolute; left: 10px; top: 8px; font: 14px sans-serif;
  color: #222; pointer-events: none; }}
</style></head>
<body>
<div id="meshcat-pane"></div>
<div id="mobman-title">{title}</div>
<script type="application/json" id="mobman-replay-meta">{meta}</script>
<script type="application/json" id="mobman-replay-commands">{commands}</script>
<script>
{viewer_js}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
(function () {{
  function bytes(b64) {{
    var s = atob(b64), a = new Uint8Array(s.length);
    for (var i = 0; i < s.length; i++) a[i] = s.charCodeAt(i);
    return a;
  }}
  var cmds = JSON.parse(document.getElementById("mobman-replay-commands").textContent);
  for (var i = 0; i < cmds.length; i++) viewer.handle_command_bytearray(bytes(cmds[i]));
  // meshes are shipped without normals: compute them once, here (shared geometries once)
  viewer.scene.traverse(function (o) {{
    if (o.isMesh && o.geometry && o.geometry.isBufferGeometry &&
        !o.geometry.attributes.normal) o.geometry.computeVertexNormals();
  }});
  viewer.set_dirty();
  window.mobmanReplayReady = true;
}})();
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
    return _PAGE.format(title=html.escape(title or "mobman-pin replay"), meta=meta_json,
                        commands=json.dumps(encoded), viewer_js=viewer_js())
