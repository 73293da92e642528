// The dashboard ("/"): a card per camera (people: the smoothed count rounded, the number burned
// into the video; the raw count of the latest pass; state, thumbnail, last hour; the camera's zones
// and counting lines when it has any; where its background site adaptation stands when it has one)
// and the building total. Live updates come from each camera's
// events WebSocket (CameraFeed), with HTTP polling while a socket is down; zones and lines come
// with the events (`zones`, `lines` messages), fetched at the start, every 30 s while the socket is
// up (a camera without any sends none) and every 2 s while it is down.

import { ApiError, apiUrl, cameraPath, getJson, peopleCount } from "./api.js";
import { CountChart } from "./chart.js";
import { CameraFeed } from "./events.js";

const THUMB_MS = 2000;
const HISTORY_RELOAD_MS = 5 * 60 * 1000;
const HISTORY_STEP_S = 60;
const ANALYTICS_MS = 2000;
const ANALYTICS_LIVE_MS = 30000;

const grid = document.getElementById("cameras");
const totalEl = document.querySelector("[data-total]");
const linkEl = document.querySelector("[data-link]");
const clockEl = document.querySelector("[data-clock]");
const cards = new Map();

function fmtCount(value) {
  return value === null || value === undefined ? "–" : String(Math.round(value));
}

/** A dwell time in seconds, short: "42 s", "7 min", "1.5 h". */
function fmtDwell(seconds) {
  if (typeof seconds !== "number" || !Number.isFinite(seconds)) return "–";
  if (seconds < 60) return `${Math.round(seconds)} s`;
  if (seconds < 3600) return `${Math.round(seconds / 60)} min`;
  return `${(seconds / 3600).toFixed(1)} h`;
}

/**
 * A row of a `<dl>`: the name, then labelled figures, each `[label, value, data-attribute name]`;
 * a label ending in ":" goes before its value, without the colon ("mean 12 s"), others after
 * it ("3 inside").
 */
function figureRow(kind, name, figures) {
  const row = document.createElement("div");
  row.className = "figure-row";
  row.dataset[kind] = name;
  const title = document.createElement("dt");
  title.className = "figure-name";
  title.textContent = name;
  row.append(title);
  for (const [label, value, key] of figures) {
    const dd = document.createElement("dd");
    dd.className = "figure";
    const b = document.createElement("b");
    b.textContent = value;
    b.dataset[key] = "";
    if (label.endsWith(":")) dd.append(`${label.slice(0, -1)} `, b);
    else dd.append(b, ` ${label}`);
    row.append(dd);
  }
  return row;
}

function updateTotal() {
  let total = 0;
  let known = 0;
  for (const card of cards.values()) {
    if (typeof card.count === "number") {
      total += card.count;
      known += 1;
    }
  }
  totalEl.textContent = known ? String(total) : "–";
  const links = [...cards.values()].map((c) => c.link);
  const link = ["offline", "polling", "connecting"].find((l) => links.includes(l)) || "live";
  linkEl.textContent = link;
  linkEl.dataset.link = link;
}

/**
 * The stream URLs for players outside the browser, from /api/v1/health's `outputs`
 * ("on: rtsp://host:8554/{camera} ..."): `{rtsp, hls}` templates with `{camera}`, null when off.
 * A wildcard bind address (0.0.0.0, ::) is replaced by the host this page was loaded from.
 */
async function streamTemplates() {
  const found = { rtsp: null, hls: null };
  try {
    const health = await getJson("api/v1/health");
    const outputs = health.outputs || {};
    const rtsp = /^on: (rtsp:\/\/\S+)/.exec(outputs.rtsp || "");
    if (rtsp) found.rtsp = rtsp[1].replace(/^rtsp:\/\/(0\.0\.0\.0|\[::\])(?=:)/, `rtsp://${location.hostname}`);
    if ((outputs.hls || "").startsWith("on")) found.hls = "hls";
  } catch {
    /* an older daemon, or no token yet: no stream links */
  }
  return found;
}

class Card {
  constructor(cam, streams = { rtsp: null, hls: null }) {
    this.id = cam.id;
    this.count = cam.count;
    this.state = cam.state;
    this.link = "connecting";
    const el = document.createElement("article");
    el.className = "card";
    el.dataset.camera = cam.id;
    el.innerHTML = `
      <a class="thumb" aria-label="Open the live view">
        <img alt="" decoding="async">
        <span class="thumb-hint">live view ▸</span>
      </a>
      <div class="card-body">
        <header class="card-head">
          <h2 class="card-name"></h2>
          <span class="state"></span>
        </header>
        <div class="numbers">
          <span class="count"></span>
          <span class="count-side">
            <span class="unit">people</span>
            <span class="raw" title="boxes counted in the latest detection pass">raw <b></b></span>
          </span>
        </div>
        <dl class="figures zones" aria-label="Zones" hidden></dl>
        <dl class="figures lines" aria-label="Counting lines" hidden></dl>
        <p class="counting" aria-label="What counts" hidden></p>
        <p class="adaptation" aria-label="Site adaptation" hidden></p>
        <canvas class="chart" aria-label="Count over the last hour" role="img"></canvas>
        <p class="stream-links" hidden></p>
      </div>`;
    el.querySelector(".thumb").href = new URL(`view/${encodeURIComponent(cam.id)}`, apiUrl("")).toString();
    el.querySelector(".card-name").textContent = cam.name || cam.id;
    this.countEl = el.querySelector(".count");
    this.countEl.dataset.countFor = cam.id;
    this.rawEl = el.querySelector(".raw b");
    this.rawEl.dataset.rawFor = cam.id;
    this.stateEl = el.querySelector(".state");
    this.stateEl.dataset.stateFor = cam.id;
    this.img = el.querySelector("img");
    this.zonesEl = el.querySelector(".zones");
    this.zonesEl.dataset.zonesFor = cam.id;
    this.linesEl = el.querySelector(".lines");
    this.linesEl.dataset.linesFor = cam.id;
    this.adaptEl = el.querySelector(".adaptation");
    this.adaptEl.dataset.adaptationFor = cam.id;
    this.countingEl = el.querySelector(".counting");
    this.countingEl.dataset.countingFor = cam.id;
    this.counting = cam.counting || null;
    this.adaptation = null;
    this.adaptationOff = false; // set by the first 404 (adaptation.enabled is off): not asked again
    this.analyticsTimer = 0;
    this.analyticsAt = 0;
    this.analyticsBusy = false;
    this.el = el;
    this.showStreams(streams);
    this.showCounting();
    this.chart = new CountChart(el.querySelector("canvas"), { stepS: HISTORY_STEP_S });
    this.thumbTimer = 0;
    this.img.addEventListener("load", () => this._nextThumb());
    this.img.addEventListener("error", () => this._nextThumb());
    this.setCount(cam);
    this.setState(cam.state);
    this.feed = new CameraFeed(cam.id, {
      onCount: (m) => {
        this.setCount(m);
        if (typeof m.count === "number") this.chart.addLive(Date.parse(m.timestamp) / 1000 || Date.now() / 1000, m.count);
      },
      onStatus: (m) => this.setState(m.state),
      onZones: (m) => this.showZones(m.zones || []),
      onLines: (m) => this.showLines(m.lines || []),
      onLink: (link) => {
        this.link = link;
        this.setState(this.state);
        updateTotal();
      },
    });
  }

  /** Links for VLC, NVRs and TVs: the RTSP URL ("open in VLC") and the HLS playlist. */
  showStreams(streams) {
    const box = this.el.querySelector(".stream-links");
    box.replaceChildren();
    const add = (label, url, title) => {
      const a = document.createElement("a");
      a.href = url;
      a.textContent = label;
      a.title = title;
      a.dataset.stream = label.split(" ")[0].toLowerCase();
      a.dataset.url = url;
      box.append(a);
    };
    if (streams.rtsp) {
      const url = streams.rtsp.replace("{camera}", encodeURIComponent(this.id));
      add("RTSP (open in VLC)", url, `${url}: VLC, ffmpeg, NVRs; user and password when the API has a token`);
    }
    if (streams.hls) {
      const url = apiUrl(cameraPath(this.id, "hls/index.m3u8"), {}, { withToken: true });
      add("HLS", url, `${url.replace(/token=[^&]*/, "token=…")}: Safari, smart TVs, VLC`);
    }
    box.hidden = !box.childElementCount;
  }

  start() {
    this.feed.start();
    this.refreshThumb();
    this.loadHistory();
    this.loadAnalytics();
  }

  /**
   * Fetch the zones and lines routes: at once, then every 2 s while the events socket is down and
   * every 30 s while it is up (it carries them). Each block is hidden while the camera has none.
   */
  async loadAnalytics({ force = true } = {}) {
    if (this.analyticsBusy) return; // the fetch under way schedules the next one
    clearTimeout(this.analyticsTimer);
    this.analyticsTimer = 0;
    const due = force || this.link !== "live" || Date.now() - this.analyticsAt >= ANALYTICS_LIVE_MS;
    if (!document.hidden && due) {
      this.analyticsAt = Date.now();
      this.analyticsBusy = true;
      const [zones, lines, adaptation, camera] = await Promise.allSettled([
        getJson(cameraPath(this.id, "zones")),
        getJson(cameraPath(this.id, "lines")),
        this.adaptationOff ? Promise.resolve(null) : getJson(cameraPath(this.id, "adaptation")),
        getJson(cameraPath(this.id)),
      ]);
      this.analyticsBusy = false;
      if (camera.status === "fulfilled" && camera.value) this.counting = camera.value.counting || null;
      if (zones.status === "fulfilled") this.showZones(zones.value.zones || []);
      if (lines.status === "fulfilled") this.showLines(lines.value.lines || []);
      if (adaptation.status === "fulfilled" && adaptation.value) this.showAdaptation(adaptation.value);
      if (adaptation.status === "rejected" && adaptation.reason && adaptation.reason.status === 404) {
        this.adaptationOff = true;
        this.adaptEl.hidden = true;
      }
      this.showCounting();
      if (zones.status === "fulfilled" && lines.status === "fulfilled") this.el.dataset.figures = "loaded";
    }
    this.analyticsTimer = setTimeout(() => this.loadAnalytics({ force: false }), ANALYTICS_MS);
  }

  /** Per zone: the people inside, and their mean and longest dwell times. */
  showZones(zones) {
    this.showRows(this.zonesEl, zones, (z) =>
      figureRow("zone", z.zone, [
        ["inside", String(z.count), "zoneCount"],
        ["mean:", fmtDwell(z.mean_dwell_s), "zoneMean"],
        ["longest:", fmtDwell(z.max_dwell_s), "zoneMax"],
      ]),
    );
  }

  /** Per counting line: the in and out totals since the start. */
  showLines(lines) {
    this.showRows(this.linesEl, lines, (l) =>
      figureRow("line", l.line, [
        ["in", String(l.in), "lineIn"],
        ["out", String(l.out), "lineOut"],
      ]),
    );
  }

  /**
   * One line saying what counts this camera and why (`counting`: the auto lifecycle's phase), with
   * the adaptation's progress while the camera is learning.
   */
  showCounting() {
    const c = this.counting;
    if (!c) {
      this.countingEl.hidden = true;
      return;
    }
    let text = c.reason || `Counting with ${c.detector}`;
    const a = this.adaptation;
    const learning = c.phase !== "proven" && c.detector === "teacher";
    if (learning && a && a.state === "collecting") {
      const again = c.phase === "drifted" ? "The camera changed; learning it again" : "Learning this camera";
      text = `${again}: ${a.frames}/${a.frames_needed} frames; counting with the teacher`;
    } else if (learning && a && a.state === "adapting") {
      text = "Learning this camera: SARM is being fine-tuned in the background; counting with the teacher";
    }
    this.countingEl.textContent = text.charAt(0).toUpperCase() + text.slice(1);
    this.countingEl.dataset.countingPhase = c.phase;
    this.countingEl.dataset.countingDetector = c.detector;
    this.countingEl.title = c.agreement && c.agreement.frames ? `agreement over ${c.agreement.frames} frames` : "";
    this.countingEl.hidden = false;
    if (learning && a && (a.state === "collecting" || a.state === "adapting")) this.adaptEl.hidden = true; // said above
  }

  /** The camera's background site adaptation (`cameras[].adaptation`): where it stands. */
  showAdaptation(doc) {
    this.adaptation = doc;
    const ap = (figures) => (figures && typeof figures.ap50 === "number" ? figures.ap50.toFixed(2) : "–");
    const gain = `AP50 ${ap(doc.before)} → ${ap(doc.after)} against the teacher`;
    const text = {
      collecting: `Adapting to this camera: ${doc.frames}/${doc.frames_needed} frames collected`,
      adapting: "Adapting to this camera: fine-tuning in the background",
      adapted: `Adapted to this camera: ${gain}`,
      rejected: `Adaptation kept the weights it had: ${gain}`,
      failed: `Adaptation failed: ${doc.error || "see adapt.log"}`,
    }[doc.state];
    this.adaptEl.textContent = text || `Adaptation: ${doc.state}`;
    this.adaptEl.dataset.adaptationState = doc.state;
    this.adaptEl.title = doc.weights ? `weights: ${doc.weights}` : "";
    this.adaptEl.hidden = false;
    this.showCounting();
  }

  /** One row per item in `box`, which is hidden when there are none. */
  showRows(box, items, row) {
    box.replaceChildren(...items.map(row));
    box.hidden = !items.length;
  }

  /** Big: the smoothed count rounded (the number in the video, summed in the total); small: raw. */
  setCount(doc) {
    this.count = peopleCount(doc);
    this.countEl.textContent = fmtCount(this.count);
    this.rawEl.textContent = typeof doc.count === "number" ? String(doc.count) : "–";
    updateTotal();
  }

  setState(state) {
    this.state = state || "starting";
    const shown = this.link === "offline" ? "offline" : this.state;
    this.stateEl.textContent = shown;
    this.stateEl.dataset.state = shown;
    this.el.dataset.state = shown;
  }

  refreshThumb() {
    if (document.hidden) return; // resumed by visibilitychange
    clearTimeout(this.thumbTimer);
    this.thumbTimer = 0;
    this.img.src = apiUrl(cameraPath(this.id, "snapshot.jpg"), { t: Date.now() }, { withToken: true });
  }

  _nextThumb() {
    clearTimeout(this.thumbTimer);
    this.thumbTimer = setTimeout(() => this.refreshThumb(), THUMB_MS);
  }

  async loadHistory() {
    const now = Date.now() / 1000;
    try {
      const doc = await getJson(cameraPath(this.id, "history"), {
        since: Math.floor(now - 3600),
        until: Math.ceil(now + 1),
        step: HISTORY_STEP_S,
      });
      this.chart.setHistory(doc.points || []);
    } catch (err) {
      if (!(err instanceof ApiError)) console.warn("history", this.id, err);
      this.chart.draw();
    }
  }
}

function showMessage(text) {
  grid.innerHTML = "";
  const p = document.createElement("p");
  p.className = "empty";
  p.textContent = text;
  grid.append(p);
}

async function main() {
  let cameras;
  for (let delay = 1000; ; delay = Math.min(delay * 2, 10000)) {
    try {
      cameras = await getJson("api/v1/cameras");
      break;
    } catch (err) {
      showMessage(`Cannot reach the daemon (${err.message}); retrying…`);
      await new Promise((r) => setTimeout(r, delay));
    }
  }
  grid.innerHTML = "";
  if (!cameras.length) showMessage("No cameras are configured.");
  const streams = await streamTemplates();
  for (const cam of cameras) {
    const card = new Card(cam, streams);
    cards.set(cam.id, card);
    grid.append(card.el);
  }
  for (const card of cards.values()) card.start();
  updateTotal();
  setInterval(() => cards.forEach((c) => c.loadHistory()), HISTORY_RELOAD_MS);
  setInterval(() => cards.forEach((c) => c.chart.draw()), 30000); // the window slides
  document.addEventListener("visibilitychange", () => {
    if (!document.hidden) cards.forEach((c) => (c.refreshThumb(), c.loadAnalytics()));
  });
  window.addEventListener("occupancy-token", async () => {
    const again = await streamTemplates();
    cards.forEach((c) => (c.refreshThumb(), c.loadHistory(), c.loadAnalytics(), c.showStreams(again)));
  });
}

function tick() {
  clockEl.textContent = new Date().toLocaleTimeString([], { hour: "2-digit", minute: "2-digit" });
}
tick();
setInterval(tick, 10000);
main();
