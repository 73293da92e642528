// The daemon's API from the browser: URLs, the optional token, JSON fetches, the token form.
//
// Pages live at "/" and "/view/{id}"; this module is served at "/static/api.js", so the daemon's
// root is "../" from here (which also works behind a reverse proxy that adds a path prefix).

export const ROOT = new URL("../", import.meta.url);
const TOKEN_KEY = "occupancy.token";
export const CLOSE_UNAUTHORIZED = 1008;
export const CLOSE_UNKNOWN_CAMERA = 4404;
export const CLOSE_TRY_AGAIN = 1013;

export function getToken() {
  try {
    return localStorage.getItem(TOKEN_KEY) || "";
  } catch {
    return ""; // storage disabled (private mode): ask each time
  }
}

function setToken(token) {
  try {
    localStorage.setItem(TOKEN_KEY, token);
  } catch {
    /* not kept: asked again next time */
  }
}

/** An absolute http(s) URL for an API path, with ?token= when asked (images, MJPEG). */
export function apiUrl(path, params = {}, { withToken = false } = {}) {
  const url = new URL(path.replace(/^\//, ""), ROOT);
  for (const [key, value] of Object.entries(params)) {
    if (value !== undefined && value !== null) url.searchParams.set(key, String(value));
  }
  const token = getToken();
  if (withToken && token) url.searchParams.set("token", token);
  return url.toString();
}

/** The ws(s):// URL for an API WebSocket path; the token goes in the query (browsers send no headers). */
export function wsUrl(path, params = {}) {
  const url = new URL(apiUrl(path, params, { withToken: true }));
  url.protocol = url.protocol === "https:" ? "wss:" : "ws:";
  return url.toString();
}

/**
 * The headline number for a count message or camera document: the smoothed count rounded half up,
 * the same number the daemon burns into the video ("NAME  N people"); the raw `count` when there
 * is no `smoothed`; null before the first detection pass.
 */
export function peopleCount(doc) {
  if (!doc) return null;
  if (typeof doc.smoothed === "number" && Number.isFinite(doc.smoothed)) return Math.floor(doc.smoothed + 0.5);
  return typeof doc.count === "number" ? doc.count : null;
}

export function cameraPath(id, leaf = "") {
  return `api/v1/cameras/${encodeURIComponent(id)}${leaf ? "/" + leaf : ""}`;
}

export class ApiError extends Error {
  constructor(status, code, detail) {
    super(`${status} ${code}${detail ? ": " + detail : ""}`);
    this.status = status;
    this.code = code;
    this.detail = detail;
  }
}

/** GET a JSON document; on 401 ask for the token (once for all callers) and try again. */
export async function getJson(path, params = {}, { signal } = {}) {
  for (let attempt = 0; ; attempt++) {
    const token = getToken();
    const headers = token ? { Authorization: `Bearer ${token}` } : {};
    const response = await fetch(apiUrl(path, params), { headers, signal, cache: "no-store" });
    if (response.status === 401 && attempt < 3) {
      await askToken(token ? "That token was refused. Enter the API token:" : "This daemon needs its API token:");
      continue;
    }
    if (!response.ok) {
      let code = `HTTP ${response.status}`;
      let detail = "";
      try {
        const doc = await response.json();
        code = doc.error || code;
        detail = doc.detail || "";
      } catch {
        /* not JSON */
      }
      throw new ApiError(response.status, code, detail);
    }
    return response.json();
  }
}

let pending = null;

/**
 * Show the token form and resolve once the user submits it. Concurrent callers share one form,
 * so a page with many cameras asks once. Resolves with the new token (kept in localStorage).
 */
export function askToken(message = "This daemon needs its API token:") {
  if (pending) return pending;
  pending = new Promise((resolve) => {
    const dialog = document.createElement("div");
    dialog.className = "token-dialog";
    dialog.setAttribute("role", "dialog");
    dialog.setAttribute("aria-modal", "true");
    dialog.innerHTML = `
      <form class="token-form" autocomplete="off">
        <label for="occupancy-token"></label>
        <input id="occupancy-token" name="token" type="password" required
               autocapitalize="off" autocorrect="off" spellcheck="false">
        <button type="submit">Connect</button>
      </form>`;
    dialog.querySelector("label").textContent = message;
    const form = dialog.querySelector("form");
    form.addEventListener("submit", (event) => {
      event.preventDefault();
      const token = form.elements.token.value.trim();
      if (!token) return;
      setToken(token);
      dialog.remove();
      pending = null;
      window.dispatchEvent(new CustomEvent("occupancy-token", { detail: { token } }));
      resolve(token);
    });
    document.body.append(dialog);
    form.elements.token.focus();
  });
  return pending;
}

/** Backoff delays in ms: 0.5 s doubling to `max`, with +-20 % jitter. */
export function* backoff(max = 10000) {
  let delay = 500;
  for (;;) {
    yield delay * (0.8 + 0.4 * Math.random());
    delay = Math.min(max, delay * 2);
  }
}
