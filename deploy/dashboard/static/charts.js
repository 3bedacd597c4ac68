// Time charts on canvas: step lines per series over [0, duration], dashed threshold / reference lines,
// and a cursor at the replay time. The canvas is drawn only when the data, the message or the size changed;
// the cursor is an element over it that each frame only moves. A click seeks the replay to the clicked time.

const AXIS = "#8796a8", GRID = "rgba(135,150,168,0.14)";
const PAD = { left: 40, right: 10, top: 10, bottom: 20 };

export class TimeChart {
  constructor(canvas, { yMin = 0, yMax = null, yTicks = 5, format = (v) => v.toFixed(1), onSeek = null } = {}) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.cursor = canvas.parentElement.querySelector(".cursor");
    this.message = "";
    this.cursorX = null;
    this.yMin = yMin; this.yMaxFixed = yMax; this.yTicks = yTicks; this.format = format;
    this.series = [];
    this.lines = [];
    this.t1 = 1;
    this.dirty = true;
    this.size = "";
    this.points = {};
    // The canvas size comes from a ResizeObserver: reading clientWidth every frame would force a layout.
    this.cssSize = null;
    this.observer = new ResizeObserver((entries) => {
      const box = entries[entries.length - 1].contentRect;
      this.cssSize = [box.width, box.height];
    });
    this.observer.observe(canvas);
    this.onClick = (ev) => {
      if (!onSeek) return;
      const rect = canvas.getBoundingClientRect();
      const f = (ev.clientX - rect.left - PAD.left) / (rect.width - PAD.left - PAD.right);
      if (f >= 0 && f <= 1) onSeek(f * this.t1);
    };
    canvas.addEventListener("click", this.onClick);
  }

  /** Stop observing and listening (the page starts a new run's charts on the same canvases). */
  dispose() {
    this.observer.disconnect();
    this.canvas.removeEventListener("click", this.onClick);
  }

  /** Series: [{id, colour, t: [], v: [], width, highlight}]; lines: [{v, label, colour}]. */
  set(series, lines, t1) {
    this.series = series; this.lines = lines; this.t1 = Math.max(1, t1);
    this.points = Object.fromEntries(series.map((s) => [s.id, s.t.length]));
    this.canvas.dataset.points = JSON.stringify(this.points);
    this.dirty = true;
  }

  yMax() {
    if (this.yMaxFixed !== null) return this.yMaxFixed;
    let m = 1;
    for (const s of this.series) for (const v of s.v) if (v !== null && v > m) m = v;
    for (const l of this.lines) if (l.v > m) m = l.v;
    const step = niceStep((m * 1.05 - this.yMin) / this.yTicks);
    return this.yMin + Math.ceil((m * 1.05 - this.yMin) / step) * step;
  }

  resize() {
    const dpr = window.devicePixelRatio || 1;
    const [cw, ch] = this.cssSize || [this.canvas.clientWidth, this.canvas.clientHeight];
    const w = Math.max(50, Math.round(cw * dpr)), h = Math.max(40, Math.round(ch * dpr));
    const key = `${w}x${h}`;
    if (key !== this.size) {
      this.size = key;
      this.canvas.width = w; this.canvas.height = h;
      this.dirty = true;
    }
    return dpr;
  }

  render(dpr) {
    const ctx = this.ctx;
    const W = this.canvas.width / dpr, H = this.canvas.height / dpr;
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, W, H);
    const x = (t) => PAD.left + (t / this.t1) * (W - PAD.left - PAD.right);
    const yMax = this.yMax();
    const y = (v) => H - PAD.bottom - ((v - this.yMin) / (yMax - this.yMin)) * (H - PAD.top - PAD.bottom);
    this.x = x;
    ctx.font = "10px system-ui, sans-serif";
    ctx.fillStyle = AXIS; ctx.strokeStyle = GRID; ctx.lineWidth = 1;
    ctx.textAlign = "right"; ctx.textBaseline = "middle";
    const yStep = this.yMaxFixed !== null ? (yMax - this.yMin) / this.yTicks : niceStep((yMax - this.yMin) / this.yTicks);
    for (let v = this.yMin; v <= yMax + 1e-9; v += yStep) {
      ctx.beginPath(); ctx.moveTo(PAD.left, y(v)); ctx.lineTo(W - PAD.right, y(v)); ctx.stroke();
      ctx.fillText(this.format(v), PAD.left - 5, y(v));
    }
    ctx.textAlign = "center"; ctx.textBaseline = "top";
    const step = niceStep(this.t1 / 6);
    for (let t = 0; t <= this.t1 + 1e-9; t += step) {
      ctx.beginPath(); ctx.moveTo(x(t), PAD.top); ctx.lineTo(x(t), H - PAD.bottom); ctx.stroke();
      ctx.fillText(`${t.toFixed(0)} s`, x(t), H - PAD.bottom + 4);
    }
    const ordered = [...this.series].sort((a, b) => (a.highlight ? 1 : 0) - (b.highlight ? 1 : 0));
    for (const s of ordered) {
      if (!s.t.length) continue;
      ctx.strokeStyle = s.colour; ctx.lineWidth = s.width || 1.5; ctx.globalAlpha = s.dim ? 0.35 : 1;
      ctx.setLineDash(s.dash || []);
      ctx.beginPath();
      let started = false;
      for (let i = 0; i < s.t.length; i++) {
        if (s.v[i] === null) { started = false; continue; }
        const px = x(s.t[i]), py = y(s.v[i]);
        if (!started) { ctx.moveTo(px, py); started = true; continue; }
        if (s.stepped !== false) ctx.lineTo(px, y(s.v[i - 1] ?? s.v[i]));
        ctx.lineTo(px, py);
      }
      ctx.stroke();
      if (s.dots) {
        ctx.fillStyle = s.colour;
        for (let i = 0; i < s.t.length; i++) if (s.v[i] !== null) { ctx.beginPath(); ctx.arc(x(s.t[i]), y(s.v[i]), 1.6, 0, 7); ctx.fill(); }
      }
    }
    ctx.globalAlpha = 1; ctx.setLineDash([5, 4]); ctx.lineWidth = 1.2;
    ctx.textAlign = "right"; ctx.textBaseline = "bottom";
    for (const l of this.lines) {
      ctx.strokeStyle = l.colour; ctx.fillStyle = l.colour;
      ctx.beginPath(); ctx.moveTo(PAD.left, y(l.v)); ctx.lineTo(W - PAD.right, y(l.v)); ctx.stroke();
      ctx.fillText(l.label, W - PAD.right - 4, y(l.v) - 2);
    }
    ctx.setLineDash([]);
    if (this.message) {
      ctx.fillStyle = AXIS; ctx.font = "12px system-ui, sans-serif"; ctx.textAlign = "center"; ctx.textBaseline = "middle";
      ctx.fillText(this.message, W / 2, PAD.top + (H - PAD.top - PAD.bottom) * 0.3);
    }
    this.cursor.style.top = `${PAD.top}px`;
    this.cursor.style.height = `${H - PAD.top - PAD.bottom}px`;
    this.cursorX = null;
    this.dirty = false;
  }

  /** Show the chart with its cursor at t (drawing the canvas again only if something changed). */
  draw(t, message = "") {
    if (message !== this.message) { this.message = message; this.dirty = true; }
    const dpr = this.resize();
    if (this.dirty) this.render(dpr);
    const x = Math.round(this.x(t) * 2) / 2;
    if (x !== this.cursorX) {
      this.cursorX = x;
      this.cursor.style.transform = `translateX(${x}px)`;
    }
  }
}

function niceStep(raw) {
  const p = Math.pow(10, Math.floor(Math.log10(Math.max(raw, 1e-9))));
  for (const m of [1, 2, 2.5, 5, 10]) if (m * p >= raw) return m * p;
  return 10 * p;
}
