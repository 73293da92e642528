"""The one place the MQTT publisher writes the daemon's health: ``hub.outputs["mqtt"]`` (what it
publishes to, and whether it is connected) and ``hub.degraded["mqtt"]`` (why not, while it is not).

Imports nothing of paho: the wiring module reports MQTT off without loading the client.
"""

from __future__ import annotations

from service.hub import Hub

OFF = "off: not enabled (mqtt.enabled, or occupancy serve --mqtt HOST:PORT)"


def report_mqtt(
    hub: Hub, broker_url: str | None, *, connected: bool = False, problem: str | None = None
) -> None:
    """Show the MQTT link in health: off (``broker_url`` None), connected, or not connected with its
    ``problem`` (which degrades health until the link is up)."""
    if broker_url is None:
        hub.outputs["mqtt"] = OFF
        hub.degraded.pop("mqtt", None)
        return
    hub.outputs["mqtt"] = f"on: {broker_url} ({'connected' if connected else 'not connected'})"
    if connected or problem is None:
        hub.degraded.pop("mqtt", None)
    else:
        hub.degraded["mqtt"] = problem
