// Small helpers shared by the dashboard's modules: search, colours, formatting.

/** Index of the first element of the sorted array `a` greater than `x` (a.length if none). */
export function bisectRight(a, x) {
  let lo = 0, hi = a.length;
  while (lo < hi) {
    const mid = (lo + hi) >> 1;
    if (a[mid] <= x) lo = mid + 1; else hi = mid;
  }
  return lo;
}

/** Insert `x` into the sorted array `a`, keeping it sorted; returns the index it went to. */
export function insertSorted(a, x) {
  if (a.length === 0 || a[a.length - 1] <= x) { a.push(x); return a.length - 1; }
  const i = bisectRight(a, x);
  a.splice(i, 0, x);
  return i;
}

// Tableau 10: distinct on a dark background, and a robot is never coloured like a node's idleness scale.
const PALETTE = ["#4e9bf5", "#f28e2b", "#b07aa1", "#76b7b2", "#59a14f", "#edc948", "#ff9da7", "#9c755f",
                 "#e15759", "#bab0ac"];

/** The colour of the robot at position `i` of the team (golden-angle hues past the palette). */
export function robotColour(i) {
  if (i < PALETTE.length) return PALETTE[i];
  const hue = (i * 137.508) % 360;
  return `hsl(${hue.toFixed(0)}, 65%, 62%)`;
}

/** The colour `a` (any CSS colour) mixed with `b`: `f` of `b`, as rgb(). */
export function mix(a, b, f) {
  const rgb = (c) => {
    if (c.startsWith("#")) return [1, 3, 5].map((i) => parseInt(c.slice(i, i + 2), 16));
    const probe = document.createElement("canvas").getContext("2d");
    probe.fillStyle = c;
    return rgb(probe.fillStyle);
  };
  const x = rgb(a), y = rgb(b);
  const c = x.map((v, i) => Math.round(v + f * (y[i] - v)));
  return `rgb(${c[0]},${c[1]},${c[2]})`;
}

// Idleness scale: fresh (teal) -> late (red), over [0, 1] of the scale's range.
const IDLE_STOPS = [[0.0, [38, 166, 154]], [0.33, [139, 195, 74]], [0.55, [255, 213, 79]], [0.78, [255, 138, 61]],
                    [1.0, [229, 57, 53]]];

/** The colour of a node idle for `s` seconds on a scale whose red end is `max` seconds. */
export function idleColour(s, max) {
  const f = Math.round(Math.max(0, Math.min(1, s / max)) * 48) / 48;  // 49 shades: fewer repaints
  for (let k = 1; k < IDLE_STOPS.length; k++) {
    const [f1, c1] = IDLE_STOPS[k];
    if (f <= f1) {
      const [f0, c0] = IDLE_STOPS[k - 1];
      const u = (f - f0) / (f1 - f0);
      const c = c0.map((v, j) => Math.round(v + u * (c1[j] - v)));
      return `rgb(${c[0]},${c[1]},${c[2]})`;
    }
  }
  const c = IDLE_STOPS[IDLE_STOPS.length - 1][1];
  return `rgb(${c[0]},${c[1]},${c[2]})`;
}

/** The CSS gradient of the idleness scale (the legend). */
export function idleGradient() {
  return "linear-gradient(to right, " +
    IDLE_STOPS.map(([f, c]) => `rgb(${c[0]},${c[1]},${c[2]}) ${(f * 100).toFixed(0)}%`).join(", ") + ")";
}

/** Seconds as "12.3 s" (or "—" when unknown). */
export function secs(v, digits = 1) {
  return v === null || v === undefined || Number.isNaN(v) ? "—" : `${v.toFixed(digits)} s`;
}

/** A number with `digits` decimals, or "—". */
export function num(v, digits = 2) {
  return v === null || v === undefined || Number.isNaN(v) ? "—" : v.toFixed(digits);
}

/** Natural order of robot ids: r2 before r10. */
export function robotOrder(a, b) {
  const ma = /^r(\d+)$/.exec(a), mb = /^r(\d+)$/.exec(b);
  if (ma && mb) return Number(ma[1]) - Number(mb[1]);
  if (ma) return -1;
  if (mb) return 1;
  return a < b ? -1 : a > b ? 1 : 0;
}

/** Create an element with attributes and children. */
export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") node.className = v; else if (k === "text") node.textContent = v; else node.setAttribute(k, v);
  }
  for (const c of children) node.append(c);
  return node;
}

const SVG_NS = "http://www.w3.org/2000/svg";

/** Create an SVG element with attributes. */
export function svg(tag, attrs = {}) {
  const node = document.createElementNS(SVG_NS, tag);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  return node;
}
