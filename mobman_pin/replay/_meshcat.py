"""Imports meshcat without its import-time DeprecationWarning.

``import meshcat`` always imports ``meshcat.servers.zmqserver``, which imports pyzmq's deprecated
``zmq.eventloop.ioloop`` (a DeprecationWarning that pytest and ``python -W default`` show). The
replay uses none of the servers, so that one warning is silenced here, for this import only.
The replay modules import this module before any ``meshcat`` submodule.
"""

from __future__ import annotations

import warnings

with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message=r"zmq\.eventloop\.ioloop is deprecated",
                            category=DeprecationWarning)
    import meshcat  # noqa: F401
