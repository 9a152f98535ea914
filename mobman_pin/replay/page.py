"""The replay page: one self-contained HTML file (meshcat's viewer inlined, the scene embedded).

The page follows ``meshcat.Visualizer.static_html()`` (meshcat's ``main.min.js`` inlined, the
scene as msgpack commands for ``viewer.handle_command_bytearray``) but needs no zmq server: the
commands are msgpack-encoded here, base64-encoded into a JSON block, and decoded synchronously
in order (meshcat's own page uses ``fetch`` on data URLs, which gives no ordering guarantee).
Once the commands are run, meshes stored without normals get them; then the page's player
starts (its script is in the template, page.html: the controls, the overlay, the camera
framing; ``window.mobmanReplay`` exposes its state) and ``window.mobmanReplayReady`` is set (the
browser tests wait for it).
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


#: The page template (the style, the controls and the player's script; ``@@NAME@@`` marks what
#: :func:`page` fills in).
_TEMPLATE = Path(__file__).with_name("page.html")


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
    parts = {"TITLE": title, "META": meta_json, "COMMANDS": json.dumps(encoded),
             "VIEWER_JS": viewer_js()}
    # one pass: the inserted texts (the viewer script above all) are not scanned again
    return re.sub(r"@@([A-Z_]+)@@", lambda m: parts[m.group(1)],
                  _TEMPLATE.read_text(encoding="utf-8"))
