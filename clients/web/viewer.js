// The live viewer ("/view/{id}"): <occupancy-video> on the annotated stream, the live count over it.

import "./occupancy-video.js";
import { apiUrl, askToken, cameraPath, getJson, peopleCount, wsUrl } from "./api.js";
import { CameraFeed } from "./events.js";

const id = decodeURIComponent(location.pathname.replace(/\/+$/, "").split("/").pop() || "");
const player = document.getElementById("player");
const stage = document.getElementById("stage");
const countEl = document.querySelector("[data-count]");
const rawEl = document.querySelector("[data-raw]");
const stateEl = document.querySelector("[data-state]");
const nameEl = document.querySelector("[data-camera-name]");
countEl.dataset.countFor = id;
rawEl.dataset.rawFor = id;
nameEl.textContent = id;
document.title = `${id} · Occupancy`;

let cameraState = "";

function showState() {
  // the player's own trouble first (reconnecting to the daemon), then the camera's state
  const p = player.state;
  const shown = ["reconnecting", "connecting", "unauthorized", "error", "paused"].includes(p)
    ? p
    : cameraState || p;
  stateEl.textContent = shown === "mjpeg" || shown === "hls" ? `streaming (${shown})` : shown;
  stateEl.dataset.state = shown;
  stateEl.title = player.detail || "";
}

function setSources() {
  // MSE/ManagedMediaSource first, then native HLS (canPlayType), then MJPEG (occupancy-video.js)
  player.setAttribute("hls", apiUrl(cameraPath(id, "hls/index.m3u8"), {}, { withToken: true }));
  player.setAttribute("fallback", apiUrl(cameraPath(id, "stream.mjpeg"), { fps: 10 }, { withToken: true }));
  player.setAttribute("src", wsUrl(cameraPath(id, "video")));
}

player.addEventListener("statechange", showState);
player.addEventListener("unauthorized", () => askToken("This daemon needs its API token:"));
window.addEventListener("occupancy-token", setSources);

const feed = new CameraFeed(id, {
  onCount: (m) => {
    // Big: the smoothed count rounded, the number burned into the video; small: the latest raw count.
    const people = peopleCount(m);
    countEl.textContent = people === null ? "–" : String(people);
    rawEl.textContent = typeof m.count === "number" ? String(m.count) : "–";
  },
  onStatus: (m) => {
    cameraState = m.state;
    showState();
  },
});

document.querySelector(".fullscreen").addEventListener("click", () => player.enterFullscreen(stage));
document.addEventListener("fullscreenchange", () => stage.classList.toggle("is-fullscreen", !!document.fullscreenElement));

// Hide the controls after a few seconds without touch or mouse movement (they come back on any).
let idleTimer = 0;
function wake() {
  stage.classList.remove("idle");
  clearTimeout(idleTimer);
  idleTimer = setTimeout(() => stage.classList.add("idle"), 4000);
}
for (const type of ["pointermove", "pointerdown", "keydown"]) document.addEventListener(type, wake, { passive: true });
wake();

setSources();
feed.start();
getJson(cameraPath(id))
  .then((cam) => {
    nameEl.textContent = cam.name || id;
    document.title = `${cam.name || id} · Occupancy`;
  })
  .catch(() => {});
