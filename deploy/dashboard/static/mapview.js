// The patrol map to scale (one unit = one metre; y up in the world, down on screen). What changes only when
// a node changes owner (rooms, each robot's nodes outlined in its colour, edges) is an SVG on its own
// compositing layer, drawn again only then; what changes every frame (nodes coloured by idleness, robots
// moving) is a canvas over it with the same mapping, which costs the browser little even without a GPU.
// Nothing is translucent in the SVG (blended colours instead). `lastFrame` holds what the canvas shows.

import { idleColour, mix, svg } from "./util.js";

const ROOM = "#1a2430";   // the rooms' fill (style.css --room): the partitions' tints blend into it
const BAD = "#ff5252";

export class MapView {
  constructor(container, store) {
    this.store = store;
    const scene = store.scene;
    const [x0, y0, x1, y1] = scene.map.bounds;
    this.x0 = x0; this.y1 = y1; this.w = x1 - x0; this.h = y1 - y0;
    const pos = {};
    for (const [id, x, y, room] of scene.map.nodes) pos[id] = { x, y, room };
    this.pos = pos;
    const lengths = scene.map.edges.map(([u, v]) => Math.hypot(pos[u].x - pos[v].x, pos[u].y - pos[v].y)).sort((a, b) => a - b);
    const unit = lengths.length ? lengths[lengths.length >> 1] : 1;
    this.unit = unit;
    this.idleMax = 3 * scene.period_s;
    const base = svg("svg", { viewBox: `0 0 ${this.w} ${this.h}`, preserveAspectRatio: "xMidYMid meet",
                              class: "map map-static", role: "img", "aria-label": "patrol map" });
    this.canvas = document.createElement("canvas");
    this.canvas.className = "map map-live";
    container.replaceChildren(base, this.canvas);
    const layer = (name) => { const g = svg("g", { class: name }); base.append(g); return g; };
    const rooms = layer("rooms"), parts = layer("partitions"), roomLabels = layer("room-labels"), edges = layer("edges");
    for (const [room, rx0, ry0, rx1, ry1] of scene.map.rooms) {
      rooms.append(svg("rect", { x: rx0 - x0, y: y1 - ry1, width: rx1 - rx0, height: ry1 - ry0, rx: unit * 0.12 }));
      const size = Math.min(rx1 - rx0, ry1 - ry0) * 0.16;
      const label = svg("text", { x: (rx0 + rx1) / 2 - x0, y: y1 - (ry0 + ry1) / 2 + size * 0.35, "font-size": size });
      label.textContent = `room ${room}`;
      roomLabels.append(label);
    }
    edges.append(svg("path", { d: scene.map.edges.map(([u, v]) => `M${this.sx(pos[u].x)} ${this.sy(pos[u].y)}L${this.sx(pos[v].x)} ${this.sy(pos[v].y)}`).join(""),
                               "stroke-width": unit * 0.035 }));
    this.parts = parts;
    this.ownersKey = null;
    this.size = null;
    this.drawnAt = null;
    this.lastFrame = { robots: [], nodes: {} };
    this.selected = null;   // the robot picked in the table: ringed
    this.observer = new ResizeObserver((entries) => {
      const box = entries[entries.length - 1].contentRect;
      this.size = [box.width, box.height];
      this.drawnAt = null;
    });
    this.observer.observe(container);
    this.canvas.addEventListener("mousemove", (ev) => this.hover(ev));
  }

  /** Stop observing the container (a new run's map replaces this one). */
  dispose() { this.observer.disconnect(); }

  sx(x) { return +(x - this.x0).toFixed(4); }
  sy(y) { return +(this.y1 - y).toFixed(4); }

  drawPartitions(owners) {
    const key = JSON.stringify(owners);
    if (key === this.ownersKey) return;
    this.ownersKey = key;
    const byRobot = {};
    for (const [v, r] of Object.entries(owners)) (byRobot[r] = byRobot[r] || []).push(Number(v));
    const w = this.unit * 0.5, lw = this.unit * 0.045;
    this.parts.replaceChildren();
    for (const r of this.store.robots) {
      const mine = byRobot[r];
      if (!mine) continue;
      const set = new Set(mine);
      const own = this.store.scene.map.edges.filter(([u, v]) => set.has(u) && set.has(v));
      let d = own.map(([u, v]) => `M${this.sx(this.pos[u].x)} ${this.sy(this.pos[u].y)}L${this.sx(this.pos[v].x)} ${this.sy(this.pos[v].y)}`).join("");
      d += this.faces(mine, own).map((cycle) => "M" + cycle.map((v) => `${this.sx(this.pos[v].x)} ${this.sy(this.pos[v].y)}`).join("L") + "Z").join("");
      // One shape (the robot's nodes, the edges between them thickened, and the small faces they close)
      // drawn twice: a little wider in the robot's colour (the outline), then in a tint of it.
      const colour = this.store.colour[r];
      const g = svg("g", { class: "partition", "data-robot": r });
      for (const [cls, width, paint] of [["outline", w + 2 * lw, colour], ["tint", w, mix(colour, ROOM, 0.8)]]) {
        const layer = svg("g", { class: cls });
        if (d) layer.append(svg("path", { d, "stroke-width": width, stroke: paint, fill: paint }));
        for (const v of mine) {
          layer.append(svg("circle", { cx: this.sx(this.pos[v].x), cy: this.sy(this.pos[v].y), r: width / 2, fill: paint }));
        }
        g.append(layer);
      }
      this.parts.append(g);
    }
  }

  /** The triangles and quadrilaterals closed by `edges` among `nodes` that hold no other node: filled, so the
   * thickened edges of a room leave no hole (a hole would get an outline of its own). */
  faces(nodes, edges) {
    const adj = new Map(nodes.map((v) => [v, new Set()]));
    for (const [u, v] of edges) { adj.get(u).add(v); adj.get(v).add(u); }
    const out = [];
    for (const u of nodes) {
      for (const w of nodes) {
        if (w <= u) continue;
        const common = [...adj.get(u)].filter((x) => adj.get(w).has(x));
        if (adj.get(u).has(w)) { for (const x of common) if (x > w) out.push([u, w, x]); continue; }
        for (let i = 0; i < common.length; i++) {
          for (let j = i + 1; j < common.length; j++) {
            const [a, b] = [common[i], common[j]];
            if (Math.min(a, b) > u && !adj.get(a).has(b)) out.push([u, a, w, b]);  // each 4-cycle once, no chord
          }
        }
      }
    }
    return out.filter((cycle) => !this.store.nodes.some((v) => !cycle.includes(v) && this.inside(v, cycle)));
  }

  inside(v, cycle) {
    const { x, y } = this.pos[v];
    let hit = false;
    for (let i = 0, j = cycle.length - 1; i < cycle.length; j = i++) {
      const a = this.pos[cycle[i]], b = this.pos[cycle[j]];
      if ((a.y > y) !== (b.y > y) && x < ((b.x - a.x) * (y - a.y)) / (b.y - a.y) + a.x) hit = !hit;
    }
    return hit;
  }

  /** The canvas's mapping of map units to CSS pixels (the SVG's "xMidYMid meet"). */
  mapping() {
    const [W, H] = this.size || [this.canvas.clientWidth, this.canvas.clientHeight];
    const k = Math.min(W / this.w, H / this.h);
    return { W, H, k, ox: (W - this.w * k) / 2, oy: (H - this.h * k) / 2 };
  }

  hover(ev) {
    const rect = this.canvas.getBoundingClientRect();
    const { k, ox, oy } = this.mapping();
    const x = (ev.clientX - rect.left - ox) / k + this.x0, y = this.y1 - (ev.clientY - rect.top - oy) / k;
    let best = null, dist = this.unit * 0.3;
    for (const r of this.lastFrame.robots) {
      const d = Math.hypot(r.x - x, r.y - y);
      if (d < dist) { dist = d; best = r.id; }
    }
    if (best === null) {
      for (const [v, p] of Object.entries(this.pos)) {
        const d = Math.hypot(p.x - x, p.y - y);
        if (d < dist) { dist = d; best = p.room === undefined || p.room === null ? `node ${v}` : `node ${v} (room ${p.room})`; }
      }
    }
    this.canvas.title = best || "";
  }

  /** Draw the run at time t (the canvas only if t, the data or the size changed). */
  update(t) {
    const store = this.store;
    this.drawPartitions(store.ownersAt(t));
    const key = `${t}/${store.version}/${this.selected}`;
    if (key === this.drawnAt) return;
    this.drawnAt = key;
    const dpr = window.devicePixelRatio || 1;
    const { W, H, k, ox, oy } = this.mapping();
    if (this.canvas.width !== Math.round(W * dpr) || this.canvas.height !== Math.round(H * dpr)) {
      this.canvas.width = Math.round(W * dpr); this.canvas.height = Math.round(H * dpr);
    }
    const ctx = this.canvas.getContext("2d");
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, W, H);
    ctx.translate(ox, oy);
    ctx.scale(k, k);
    const u = this.unit;
    const nodes = {};
    ctx.lineWidth = u * 0.02;
    ctx.strokeStyle = "#0b1117";
    for (const v of store.nodes) {
      const p = this.pos[v];
      if (!p) continue;
      const fill = idleColour(store.idleAt(v, t), this.idleMax);
      nodes[v] = fill;
      ctx.fillStyle = fill;
      ctx.beginPath(); ctx.arc(this.sx(p.x), this.sy(p.y), u * 0.13, 0, 2 * Math.PI); ctx.fill(); ctx.stroke();
    }
    const R = u * 0.19;
    const robots = [];
    ctx.font = `700 ${R * 1.05}px system-ui, sans-serif`;
    ctx.textAlign = "center"; ctx.textBaseline = "middle";
    for (const r of store.robots) {
      const p = store.poseAt(r, t);
      if (!p) continue;
      const trust = store.trustAt(r, t);
      const untrusted = !!trust && !trust.trusted, failed = store.failedAt(r, t);
      robots.push({ id: r, x: p.x, y: p.y, untrusted, failed });
      const colour = this.store.colour[r];
      ctx.save();
      ctx.translate(this.sx(p.x), this.sy(p.y));
      ctx.globalAlpha = failed ? 0.35 : 1;
      if (r === this.selected) {
        ctx.strokeStyle = "#e8edf3"; ctx.lineWidth = R * 0.18;
        ctx.beginPath(); ctx.arc(0, 0, R * 2.2, 0, 2 * Math.PI); ctx.stroke();
      }
      if (untrusted) {
        ctx.strokeStyle = BAD; ctx.lineWidth = R * 0.22; ctx.setLineDash([R * 0.5, R * 0.35]);
        ctx.beginPath(); ctx.arc(0, 0, R * 1.75, 0, 2 * Math.PI); ctx.stroke(); ctx.setLineDash([]);
      }
      ctx.save();
      ctx.rotate(-p.th);
      ctx.fillStyle = colour;
      ctx.beginPath(); ctx.moveTo(R * 1.65, 0); ctx.lineTo(R * 0.55, R * 0.72); ctx.lineTo(R * 0.55, -R * 0.72); ctx.closePath(); ctx.fill();
      ctx.restore();
      ctx.fillStyle = colour; ctx.strokeStyle = "#0b1117"; ctx.lineWidth = R * 0.16;
      ctx.beginPath(); ctx.arc(0, 0, R, 0, 2 * Math.PI); ctx.fill(); ctx.stroke();
      ctx.fillStyle = "#0b1117";
      ctx.fillText(r.replace(/^r/, ""), 0, R * 0.06);
      ctx.restore();
    }
    this.lastFrame = { time: t, robots, nodes };
  }
}
