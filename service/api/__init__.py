"""The HTTP/WebSocket API: ``create_app(hub, history, config)`` and ``server.ApiServer`` to run it.

Reads the hub (live state) and the history store; never imports the pipeline or the sources.
"""

from __future__ import annotations

from service.api.app import create_app

__all__ = ["create_app"]
