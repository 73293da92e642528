// A small count-over-time chart on a <canvas>: the mean per bucket as a line, min..max as a band.
//
// Points are {t: epoch seconds, count: mean, min, max}; the window is the last `windowS` seconds.
// Live counts are folded into the bucket they fall in, so the line moves between history reloads.

export class CountChart {
  constructor(canvas, { windowS = 3600, stepS = 60 } = {}) {
    this.canvas = canvas;
    this.windowS = windowS;
    this.stepS = stepS;
    this.points = [];
    this.live = new Map(); // bucket start -> {sum, n, min, max}
    this._frame = 0;
    if ("ResizeObserver" in window) new ResizeObserver(() => this.draw()).observe(canvas);
  }

  setHistory(points) {
    this.points = points.map((p) => ({ t: p.t, count: p.count, min: p.min ?? p.count, max: p.max ?? p.count }));
    this.live.clear();
    this.draw();
  }

  addLive(t, count) {
    const start = Math.floor(t / this.stepS) * this.stepS;
    const b = this.live.get(start) || { sum: 0, n: 0, min: count, max: count };
    b.sum += count;
    b.n += 1;
    b.min = Math.min(b.min, count);
    b.max = Math.max(b.max, count);
    this.live.set(start, b);
    if (!this._frame) this._frame = requestAnimationFrame(() => ((this._frame = 0), this.draw()));
  }

  series(now) {
    const byT = new Map(this.points.map((p) => [p.t, p]));
    for (const [t, b] of this.live) {
      if (!byT.has(t)) byT.set(t, { t, count: b.sum / b.n, min: b.min, max: b.max });
    }
    const from = now - this.windowS;
    return [...byT.values()].filter((p) => p.t >= from - this.stepS).sort((a, b) => a.t - b.t);
  }

  draw() {
    const canvas = this.canvas;
    const dpr = window.devicePixelRatio || 1;
    const w = canvas.clientWidth;
    const h = canvas.clientHeight;
    if (!w || !h) return;
    if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
      canvas.width = Math.round(w * dpr);
      canvas.height = Math.round(h * dpr);
    }
    const ctx = canvas.getContext("2d");
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, w, h);
    const style = getComputedStyle(canvas);
    const line = style.getPropertyValue("--chart-line").trim() || "#4fc3f7";
    const band = style.getPropertyValue("--chart-band").trim() || "rgba(79,195,247,0.18)";
    const grid = style.getPropertyValue("--chart-grid").trim() || "rgba(255,255,255,0.12)";
    const text = style.getPropertyValue("--chart-text").trim() || "#9aa4b2";

    const now = Date.now() / 1000;
    const pts = this.series(now);
    const top = Math.max(1, ...pts.map((p) => p.max));
    const ymax = top <= 4 ? top + 1 : Math.ceil((top * 1.15) / 5) * 5;
    const padL = 26, padR = 6, padT = 6, padB = 16;
    const x = (t) => padL + ((t - (now - this.windowS)) / this.windowS) * (w - padL - padR);
    const y = (v) => padT + (1 - v / ymax) * (h - padT - padB);

    ctx.font = "11px system-ui, sans-serif";
    ctx.fillStyle = text;
    ctx.strokeStyle = grid;
    ctx.lineWidth = 1;
    ctx.textBaseline = "middle";
    for (const v of [0, Math.round(ymax / 2), ymax]) {
      ctx.beginPath();
      ctx.moveTo(padL, y(v) + 0.5);
      ctx.lineTo(w - padR, y(v) + 0.5);
      ctx.stroke();
      ctx.textAlign = "right";
      ctx.fillText(String(v), padL - 4, y(v));
    }
    ctx.textBaseline = "alphabetic";
    ctx.textAlign = "left";
    ctx.fillText(`-${Math.round(this.windowS / 60)} min`, padL, h - 3);
    ctx.textAlign = "right";
    ctx.fillText("now", w - padR, h - 3);

    if (!pts.length) {
      ctx.textAlign = "center";
      ctx.fillText("no history yet", (padL + w) / 2, h / 2);
      return;
    }
    const cx = (p) => Math.min(w - padR, Math.max(padL, x(p.t + this.stepS / 2)));
    ctx.fillStyle = band;
    ctx.beginPath();
    pts.forEach((p, i) => (i ? ctx.lineTo(cx(p), y(p.max)) : ctx.moveTo(cx(p), y(p.max))));
    for (let i = pts.length - 1; i >= 0; i--) ctx.lineTo(cx(pts[i]), y(pts[i].min));
    ctx.closePath();
    ctx.fill();
    ctx.strokeStyle = line;
    ctx.lineWidth = 2;
    ctx.lineJoin = "round";
    ctx.beginPath();
    pts.forEach((p, i) => (i ? ctx.lineTo(cx(p), y(p.count)) : ctx.moveTo(cx(p), y(p.count))));
    ctx.stroke();
    const last = pts[pts.length - 1];
    ctx.fillStyle = line;
    ctx.beginPath();
    ctx.arc(cx(last), y(last.count), 3, 0, 2 * Math.PI);
    ctx.fill();
  }
}
