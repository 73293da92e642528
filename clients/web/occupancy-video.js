/**
 * <occupancy-video src="ws://host/api/v1/cameras/cam0/video?token=…" hls="http://…/hls/index.m3u8?token=…"
 *                  fallback="http://…/stream.mjpeg">
 *
 * A live player for the daemon's annotated H.264 stream, as one dependency-free custom element.
 *
 * Wire format (docs/API.md, WS /api/v1/cameras/{id}/video): a text frame {"type": "init", "mime", …},
 * then a binary init segment (ftyp+moov), then one binary media fragment (moof+mdat) per frame, the
 * first one a keyframe. A later "init" text means the next binary frame is a new init segment.
 *
 * - Media Source Extensions: ManagedMediaSource where it exists (iPhone Safari 17.1+, with
 *   video.disableRemotePlayback = true), MediaSource elsewhere; SourceBuffer mode "segments".
 * - Bounded: at most `keepSeconds` of played video stay buffered (older ranges are removed), and
 *   bytes waiting for a busy SourceBuffer are capped (past the cap the socket is reopened, which
 *   restarts at the next keyframe instead of growing memory).
 * - Live edge: more than `jumpLag` s behind the newest frame -> jump to it; more than
 *   `catchUpLag` s -> play at `catchUpRate` until close again.
 * - Reconnects by itself with capped, jittered backoff (daemon restart: close 1012 or a dropped
 *   socket), and when no media came for `stallTimeoutMs`; every connection gets a fresh MediaSource
 *   (a restarted daemon's timestamps start again).
 * - Pauses (closes the socket) while the page is hidden; resumes when it is visible again.
 * - Where MSE is missing or cannot play the codec: native HLS (the `hls` attribute, a playlist URL)
 *   where the <video> can play it (`canPlayType("application/vnd.apple.mpegurl")`: Safari before
 *   iOS 17.1, smart TVs), else the MJPEG stream (`fallback` attribute). `mode="hls"` or
 *   `mode="mjpeg"` asks for one of them. An HLS error falls back to MJPEG.
 * - Close 1008 (unauthorized): stops and fires an "unauthorized" event; the page asks for the token
 *   and sets `src` again. Close 4404 (unknown camera): stops.
 *
 * Info: `.state` (idle, connecting, playing, reconnecting, paused, hls, mjpeg, unauthorized, error), also
 * as the `state` attribute and a "statechange" event; `.video` (the <video>); `.stats`.
 */

const CLOSE_UNAUTHORIZED = 1008;
const CLOSE_UNKNOWN_CAMERA = 4404;
const CLOSE_TRY_AGAIN = 1013;
const HLS_TYPE = "application/vnd.apple.mpegurl";

const TEMPLATE = `
<style>
  :host { display: block; position: relative; background: #000; overflow: hidden; contain: strict; }
  video, img { position: absolute; inset: 0; width: 100%; height: 100%; object-fit: contain; display: block; }
  img[hidden], video[hidden] { display: none; }
</style>
<video muted playsinline autoplay disablepictureinpicture></video>
<img alt="live camera view" hidden>`;

function mediaSourceClass() {
  if ("ManagedMediaSource" in window) return { Source: window.ManagedMediaSource, managed: true };
  if ("MediaSource" in window) return { Source: window.MediaSource, managed: false };
  return null;
}

export class OccupancyVideo extends HTMLElement {
  static observedAttributes = ["src", "fallback", "mode", "hls"];

  constructor() {
    super();
    // [config] live edge and buffering, seconds
    this.liveMargin = 0.25;
    this.catchUpLag = 0.8;
    this.jumpLag = 2.0;
    this.catchUpRate = 1.1;
    this.keepSeconds = 6;
    // [config] robustness
    this.maxPendingBytes = 8 * 1024 * 1024;
    this.stallTimeoutMs = 6000;
    this.hiddenDelayMs = 1500;
    this.reconnectMinMs = 500;
    this.reconnectMaxMs = 8000;

    // [info]
    this.state = "idle";
    this.detail = "";
    this.stats = { connects: 0, fragments: 0, bytes: 0, jumps: 0, gaps: 0, trims: 0, reconnects: 0, inits: 0 };

    const root = this.attachShadow({ mode: "open" });
    root.innerHTML = TEMPLATE;
    /** @type {HTMLVideoElement} */
    this.video = root.querySelector("video");
    this.video.muted = true; // autoplay needs it
    /** @type {HTMLImageElement} */
    this.image = root.querySelector("img");

    this._session = null;
    this._retryTimer = 0;
    this._hiddenTimer = 0;
    this._tick = 0;
    this._delay = this.reconnectMinMs;
    this._onVisibility = () => this._visibilityChanged();
    this.image.addEventListener("error", () => this._mjpegError());
    this.video.addEventListener("error", () => {
      if (this.state === "hls") this._startMjpeg("HLS playback failed");
    });
    this.video.addEventListener("waiting", () => this._catchUp());
  }

  get src() {
    return this.getAttribute("src") || "";
  }

  set src(value) {
    this.setAttribute("src", value);
  }

  connectedCallback() {
    document.addEventListener("visibilitychange", this._onVisibility);
    this._tick = setInterval(() => this._watch(), 250);
    this._start();
  }

  disconnectedCallback() {
    document.removeEventListener("visibilitychange", this._onVisibility);
    clearInterval(this._tick);
    this._stop("idle");
  }

  attributeChangedCallback(name, before, after) {
    if (before === after || !this.isConnected) return;
    this._delay = this.reconnectMinMs;
    this._stop("idle");
    this._start();
  }

  /** Full screen for the given container (default: this element); iPhone: the video's own. */
  enterFullscreen(container = this) {
    if (document.fullscreenElement) return document.exitFullscreen();
    if (container.requestFullscreen && document.fullscreenEnabled) {
      return container.requestFullscreen({ navigationUI: "hide" }).catch(() => {});
    }
    if (this.video.webkitEnterFullscreen) this.video.webkitEnterFullscreen();
    return Promise.resolve();
  }

  // -- life cycle ------------------------------------------------------------------------------
  _setState(state, detail = "") {
    if (state === this.state && detail === this.detail) return;
    this.state = state;
    this.detail = detail;
    this.setAttribute("state", state);
    this.dispatchEvent(new CustomEvent("statechange", { detail: { state, detail } }));
  }

  _start() {
    clearTimeout(this._retryTimer);
    this._retryTimer = 0;
    if (document.hidden) {
      this._setState("paused");
      return;
    }
    const mse = mediaSourceClass();
    const mode = this.getAttribute("mode");
    if (mode === "hls" && this.getAttribute("hls")) {
      this._startHls("");
      return;
    }
    if (mode === "mjpeg" || !mse || !this.src) {
      this._fallback(mode === "mjpeg" ? "" : mse ? "no stream URL" : "no Media Source Extensions", mode !== "mjpeg");
      return;
    }
    this._open(mse);
  }

  _stop(state) {
    clearTimeout(this._retryTimer);
    this._retryTimer = 0;
    this._closeSession();
    if (this.state === "hls") {
      this.video.removeAttribute("src");
      this.video.load();
    }
    if (this.image.getAttribute("src")) this.image.removeAttribute("src");
    if (state) this._setState(state);
  }

  _closeSession() {
    const s = this._session;
    if (!s) return;
    this._session = null;
    s.closed = true;
    if (s.ws) {
      s.ws.onclose = s.ws.onmessage = s.ws.onopen = null;
      try {
        s.ws.close();
      } catch {
        /* already closed */
      }
    }
    try {
      if (s.ms.readyState === "open") s.ms.endOfStream();
    } catch {
      /* detached */
    }
    URL.revokeObjectURL(s.url);
  }

  _retry(delayMs) {
    this._closeSession();
    clearTimeout(this._retryTimer);
    const delay = delayMs ?? this._delay * (0.8 + 0.4 * Math.random());
    this._delay = Math.min(this.reconnectMaxMs, this._delay * 2);
    this.stats.reconnects += 1;
    this._setState("reconnecting", this.detail);
    this._retryTimer = setTimeout(() => {
      this._retryTimer = 0;
      this._start();
    }, delay);
  }

  _visibilityChanged() {
    clearTimeout(this._hiddenTimer);
    if (document.hidden) {
      this._hiddenTimer = setTimeout(() => {
        if (document.hidden && this.state !== "unauthorized" && this.state !== "error") this._stop("paused");
      }, this.hiddenDelayMs);
    } else if (this.state === "paused") {
      this._start();
    }
  }

  // -- MSE over the WebSocket ------------------------------------------------------------------
  _open({ Source, managed }) {
    this._setState(this.stats.connects ? "reconnecting" : "connecting", this.detail);
    this.image.hidden = true;
    this.video.hidden = false;
    const ms = new Source();
    const s = {
      ms,
      url: "",
      ws: null,
      sb: null,
      mime: "",
      open: false,
      queue: [], // {init: bool, mime, data: ArrayBuffer}
      pendingBytes: 0,
      expectInit: false,
      nextMime: "",
      media: 0,
      seeked: false,
      lastData: performance.now(),
      closed: false,
      Source,
    };
    this._session = s;
    if (managed) this.video.disableRemotePlayback = true; // ManagedMediaSource needs it (no AirPlay)
    s.url = URL.createObjectURL(ms);
    this.video.src = s.url;
    ms.addEventListener(
      "sourceopen",
      () => {
        if (s.closed) return;
        s.open = true;
        this._pump(s);
      },
      { once: true },
    );

    const ws = new WebSocket(this.src);
    ws.binaryType = "arraybuffer";
    s.ws = ws;
    this.stats.connects += 1;
    ws.onmessage = (event) => {
      if (s.closed) return;
      s.lastData = performance.now();
      if (typeof event.data === "string") {
        let msg;
        try {
          msg = JSON.parse(event.data);
        } catch {
          return;
        }
        if (msg.type === "init") {
          if (!Source.isTypeSupported(msg.mime)) {
            this._fallback(`this browser cannot play ${msg.codec || msg.mime} with MSE`, true);
            return;
          }
          s.expectInit = true;
          s.nextMime = msg.mime;
          this.stats.inits += 1;
        }
        return;
      }
      const init = s.expectInit;
      s.expectInit = false;
      if (!init && !s.mime && !s.queue.some((q) => q.init)) return; // media before any init: useless
      s.queue.push({ init, mime: init ? s.nextMime : "", data: event.data });
      s.pendingBytes += event.data.byteLength;
      this.stats.bytes += event.data.byteLength;
      if (s.pendingBytes > this.maxPendingBytes) {
        this._retry(0); // the decoder cannot keep up: start again at a keyframe
        return;
      }
      this._pump(s);
    };
    ws.onclose = (event) => {
      if (s.closed) return;
      this._closed(event, s.media > 0);
    };
  }

  _closed(event, hadMedia) {
    if (hadMedia) this._delay = this.reconnectMinMs;
    if (event.code === CLOSE_UNAUTHORIZED) {
      this._stop("unauthorized");
      this.dispatchEvent(new CustomEvent("unauthorized", { detail: { reason: event.reason } }));
      return;
    }
    if (event.code === CLOSE_UNKNOWN_CAMERA) {
      this._stop("");
      this._setState("error", event.reason || "unknown camera");
      return;
    }
    this.detail = event.reason || (event.code === 1006 ? "connection lost" : `closed ${event.code}`);
    this._retry(event.code === CLOSE_TRY_AGAIN ? 3000 + Math.random() * 2000 : undefined);
  }

  _pump(s) {
    if (s.closed || !s.open || s.queue.length === 0) return;
    if (s.sb && s.sb.updating) return;
    let item = s.queue.shift();
    try {
      if (item.init) {
        if (!s.sb) {
          s.sb = s.ms.addSourceBuffer(item.mime);
          s.sb.mode = "segments";
          s.sb.addEventListener("updateend", () => this._appended(s));
          s.sb.addEventListener("error", () => !s.closed && this._retry());
        } else if (item.mime !== s.mime && s.sb.changeType) {
          s.sb.changeType(item.mime);
        }
        s.mime = item.mime;
      } else if (s.queue.length && !s.queue[0].init) {
        // several fragments waiting: append them in one go
        const parts = [item];
        while (s.queue.length && !s.queue[0].init && parts.length < 30) parts.push(s.queue.shift());
        const size = parts.reduce((n, p) => n + p.data.byteLength, 0);
        const joined = new Uint8Array(size);
        let at = 0;
        for (const p of parts) {
          joined.set(new Uint8Array(p.data), at);
          at += p.data.byteLength;
        }
        item = { init: false, data: joined.buffer, count: parts.length };
      }
      s.pendingBytes -= item.data.byteLength;
      s.appending = item;
      s.sb.appendBuffer(item.data);
    } catch (err) {
      s.appending = null;
      if (err && err.name === "QuotaExceededError") {
        s.queue.unshift(item); // again after the oldest video is removed
        s.pendingBytes += item.data.byteLength;
        this._trim(s, 1);
        return;
      }
      this.detail = `media error: ${err && err.message}`;
      this._retry();
    }
  }

  _appended(s) {
    if (s.closed) return;
    const item = s.appending;
    s.appending = null;
    if (item && !item.init) {
      s.media += item.count || 1;
      this.stats.fragments += item.count || 1;
      if (!s.seeked) this._seekToLive(s, true);
      if (this.state !== "playing") this._setState("playing");
    }
    if (s.queue.length) this._pump(s);
    else if (item) this._trim(s, this.keepSeconds);
    this._catchUp();
  }

  _trim(s, keep) {
    const sb = s.sb;
    if (!sb || sb.updating || !sb.buffered.length) return;
    const start = sb.buffered.start(0);
    const cut = this.video.currentTime - keep;
    if (cut - start > 1) {
      try {
        sb.remove(start, cut);
        this.stats.trims += 1;
      } catch {
        /* removed later */
      }
    }
  }

  _seekToLive(s, first = false) {
    const b = this.video.buffered;
    if (!b.length) return;
    const end = b.end(b.length - 1);
    const start = b.start(b.length - 1);
    this.video.currentTime = Math.max(start, end - this.liveMargin);
    if (!first) this.stats.jumps += 1;
    s.seeked = true;
    this._play();
  }

  _play() {
    if (!this.video.paused) return;
    const p = this.video.play();
    if (p && p.catch) p.catch(() => {});
  }

  /**
   * Keep close to the live edge: step over holes between buffered ranges (the stream's timestamps
   * jump when a source reconnects or a file loops), jump when far behind, play a little faster
   * when slightly behind.
   */
  _catchUp() {
    const s = this._session;
    const v = this.video;
    const b = v.buffered;
    if (!s || !s.seeked || !b.length) return;
    const t = v.currentTime;
    let i = -1;
    for (let k = 0; k < b.length; k++) {
      if (t >= b.start(k) - 0.02 && t <= b.end(k) + 0.02) i = k;
    }
    let next = -1;
    if (i === -1) {
      for (let k = b.length - 1; k >= 0; k--) if (b.start(k) > t) next = k;
    } else if (i < b.length - 1 && b.end(i) - t < 0.15) {
      next = i + 1; // about to run into a hole
    }
    if (next !== -1) {
      v.currentTime = b.start(next) + 0.001;
      this.stats.gaps += 1;
    }
    const lag = b.end(b.length - 1) - v.currentTime;
    if (lag > this.jumpLag) {
      v.playbackRate = 1;
      this._seekToLive(s);
    } else if (lag > this.catchUpLag) {
      if (v.playbackRate !== this.catchUpRate) v.playbackRate = this.catchUpRate;
    } else if (lag < this.catchUpLag / 2 && v.playbackRate !== 1) {
      v.playbackRate = 1;
    }
    this._play();
  }

  _watch() {
    const s = this._session;
    if (!s || s.closed) return;
    if (performance.now() - s.lastData > this.stallTimeoutMs) {
      this.detail = "no video for a while";
      this._retry();
      return;
    }
    this._catchUp();
  }

  // -- fallbacks: native HLS, then MJPEG ------------------------------------------------------
  /** Whether this <video> plays HLS by itself (Safari, iPhone before iOS 17.1, most smart TVs). */
  canPlayHls() {
    return !!this.getAttribute("hls") && this.video.canPlayType(HLS_TYPE) !== "";
  }

  _fallback(why, tryHls) {
    if (tryHls && this.canPlayHls()) this._startHls(why);
    else if (this.getAttribute("fallback")) this._startMjpeg(why);
    else this._setState("error", why || "no fallback stream");
  }

  _startHls(why) {
    this._closeSession();
    if (this.image.getAttribute("src")) this.image.removeAttribute("src");
    this.image.hidden = true;
    this.video.hidden = false;
    this.video.src = this.getAttribute("hls");
    this._setState("hls", why);
    this._play();
  }

  _startMjpeg(why) {
    this._closeSession();
    const url = this.getAttribute("fallback");
    if (!url) {
      this._setState("error", why || "no fallback stream");
      return;
    }
    this.video.hidden = true;
    this.video.removeAttribute("src");
    this.image.hidden = false;
    this.image.src = url;
    this._setState("mjpeg", why);
  }

  _mjpegError() {
    if (this.state !== "mjpeg" || !this.image.getAttribute("src")) return;
    const url = this.image.getAttribute("src");
    this.image.removeAttribute("src");
    clearTimeout(this._retryTimer);
    const delay = this._delay;
    this._delay = Math.min(this.reconnectMaxMs, this._delay * 2);
    this._retryTimer = setTimeout(() => {
      this._retryTimer = 0;
      if (this.state === "mjpeg" && !document.hidden) this.image.src = url;
    }, delay);
  }
}

if (!customElements.get("occupancy-video")) customElements.define("occupancy-video", OccupancyVideo);
