// The live viewer ("/view/{id}"): <occupancy-video> on the annotated stream, the live count over it.

import "./occupancy-video.js";
import { apiUrl, askToken, cameraPath, getJson, wsUrl } from "./api.js";
import { CameraFeed } from "./events.js";

const id = decodeURIComponent(location.pathname.replace(/\/+$/, "").split("/").pop() || "");
const player = document.getElementById("player");
const stage = document.getElementById("stage");
const countEl = document.querySelector("[data-count]");
const smoothedEl = document.querySelector("[data-smoothed]");
const stateEl = document.querySelector("[data-state]");
const nameEl = document.querySelector("[data-camera-name]");
countEl.dataset.countFor = id;
nameEl.textContent = id;
document.title = `${id} · Occupancy`;

let cameraState = "";

function showState() {
  // the player's own trouble first (reconnecting to the daemon), then the camera's state
  const p = player.state;
  const shown = ["reconnecting", "connecting", "unauthorized", "error", "paused"].includes(p)
    ? p
    : cameraState || p;
  stateEl.textContent = shown === "mjpeg" ? "streaming (mjpeg)" : shown;
  stateEl.dataset.state = shown;
  stateEl.title = player.detail || "";
}

function setSources() {
  player.setAttribute("fallback", apiUrl(cameraPath(id, "stream.mjpeg"), { fps: 10 }, { withToken: true }));
  player.setAttribute("src", wsUrl(cameraPath(id, "video")));
}

player.addEventListener("statechange", showState);
player.addEventListener("unauthorized", () => askToken("This daemon needs its API token:"));
window.addEventListener("occupancy-token", setSources);

const feed = new CameraFeed(id, {
  onCount: (m) => {
    countEl.textContent = typeof m.count === "number" ? String(m.count) : "–";
    smoothedEl.textContent = typeof m.smoothed === "number" ? m.smoothed.toFixed(1) : "–";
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
