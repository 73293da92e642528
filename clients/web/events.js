// Live counts and states of one camera: the events WebSocket, with polling while it is down.
//
// Callbacks: onCount({count, smoothed, timestamp, frame}), onStatus({state, detail}), onLink(state)
// where state is "live" (WebSocket open), "polling" (WebSocket down, HTTP answers) or "offline";
// onZones(doc) and onLines(doc) with the `zones` and `lines` messages of a camera that has zones or
// counting lines (the documents of GET .../zones and .../lines; the WebSocket only).

import {
  CLOSE_TRY_AGAIN,
  CLOSE_UNAUTHORIZED,
  CLOSE_UNKNOWN_CAMERA,
  askToken,
  backoff,
  cameraPath,
  getJson,
  wsUrl,
} from "./api.js";

const POLL_MS = 2000;

export class CameraFeed {
  constructor(
    id,
    { onCount = () => {}, onStatus = () => {}, onLink = () => {}, onZones = () => {}, onLines = () => {} } = {},
  ) {
    this.id = id;
    this.onCount = onCount;
    this.onZones = onZones;
    this.onLines = onLines;
    this.onStatus = onStatus;
    this.onLink = onLink;
    this.ws = null;
    this.pollTimer = 0;
    this.retryTimer = 0;
    this.delays = backoff();
    this.stopped = true;
    this.link = "";
    this._visibility = () => (document.hidden ? this._pause() : this._resume());
  }

  start() {
    if (!this.stopped) return;
    this.stopped = false;
    document.addEventListener("visibilitychange", this._visibility);
    window.addEventListener("occupancy-token", () => this._reconnectNow());
    if (!document.hidden) this._connect();
  }

  stop() {
    this.stopped = true;
    document.removeEventListener("visibilitychange", this._visibility);
    this._pause();
  }

  _setLink(link) {
    if (link !== this.link) {
      this.link = link;
      this.onLink(link);
    }
  }

  _pause() {
    clearTimeout(this.retryTimer);
    clearTimeout(this.pollTimer);
    this.pollTimer = 0;
    if (this.ws) {
      const ws = this.ws;
      this.ws = null;
      ws.onclose = null;
      ws.close();
    }
  }

  _resume() {
    if (!this.stopped && !this.ws) this._connect();
  }

  _reconnectNow() {
    if (this.stopped) return;
    this._pause();
    this.delays = backoff();
    if (!document.hidden) this._connect();
  }

  _connect() {
    if (!("WebSocket" in window)) {
      this._poll();
      return;
    }
    const ws = new WebSocket(wsUrl(cameraPath(this.id, "events"), { detections: "false" }));
    this.ws = ws;
    ws.onopen = () => {
      this.delays = backoff();
      clearTimeout(this.pollTimer);
      this.pollTimer = 0;
      this._setLink("live");
    };
    ws.onmessage = (event) => {
      let msg;
      try {
        msg = JSON.parse(event.data);
      } catch {
        return;
      }
      if (msg.type === "count") this.onCount(msg);
      else if (msg.type === "status") this.onStatus(msg);
      else if (msg.type === "zones") this.onZones(msg);
      else if (msg.type === "lines") this.onLines(msg);
    };
    ws.onclose = (event) => {
      if (this.ws !== ws) return;
      this.ws = null;
      if (this.stopped) return;
      if (event.code === CLOSE_UNAUTHORIZED) {
        askToken("This daemon needs its API token:"); // the occupancy-token event reconnects
        return;
      }
      if (event.code === CLOSE_UNKNOWN_CAMERA) {
        this.onStatus({ state: "unknown", detail: event.reason });
        return;
      }
      this._poll(); // keep the numbers fresh while the socket is down
      // Too many clients (1013): the open just before it reset the backoff, so wait 3-5 s instead.
      const delay = event.code === CLOSE_TRY_AGAIN ? 3000 + Math.random() * 2000 : this.delays.next().value;
      this.retryTimer = setTimeout(() => {
        if (!this.stopped && !document.hidden && !this.ws) this._connect();
      }, delay);
    };
  }

  async _poll() {
    if (this.stopped || this.ws?.readyState === WebSocket.OPEN || this.pollTimer) return;
    this.pollTimer = -1; // one poll chain at a time
    try {
      const cam = await getJson(cameraPath(this.id));
      if (this.ws?.readyState === WebSocket.OPEN) return;
      this._setLink("polling");
      this.onStatus({ state: cam.state, detail: "" });
      if (cam.count !== null && cam.count !== undefined) {
        this.onCount({ count: cam.count, smoothed: cam.smoothed, timestamp: cam.timestamp, frame: cam.frame });
      }
    } catch {
      this._setLink("offline");
    } finally {
      if (this.pollTimer === -1) this.pollTimer = 0;
    }
    if (this.stopped || document.hidden || this.ws?.readyState === WebSocket.OPEN) return;
    this.pollTimer = setTimeout(() => {
      this.pollTimer = 0;
      this._poll();
    }, POLL_MS);
  }
}
