// The run as the page knows it: the scene, per-robot and per-node time series, and lookups at a time t.
// A replay loads the whole document once; a live page loads a snapshot and then appends deltas of the
// same shape (columns: visits [t, robot, node, refresh], trust [t, robot, alpha, beta, tau, gamma, trusted],
// team [t, running_max], moves [t, node, robot], poses {robot: [t, x, y, theta]}).

import { bisectRight, insertSorted, robotColour, robotOrder } from "./util.js";

export class RunStore {
  constructor(doc) {
    this.scene = doc.scene;
    this.mode = doc.mode;
    this.run = doc.run || {};
    this.robots = [];
    this.colour = {};
    this.poses = {};
    this.visitsOf = {};        // robot -> {t, refresh, cmax, csum}
    this.nodeVisits = {};      // node -> sorted visit times
    this.trust = {};           // robot -> {t, alpha, beta, tau, gamma, trusted}
    this.team = { t: [], v: [] };
    this.moves = [];           // {t, node, robot}, sorted by t
    this.events = [];          // [t, kind, robot, text], sorted by t
    this.initialOwners = {};
    for (const [v, r] of Object.entries(this.scene.owners || {})) this.initialOwners[Number(v)] = r;
    this.nodes = this.scene.map.nodes.map(([id]) => id);
    for (const v of this.nodes) this.nodeVisits[v] = [];
    this.version = 0;          // bumps whenever data arrives (charts redraw on change)
    this.movesVersion = 0;
    this.addRobots(this.scene.robots);
    this.append(doc);
  }

  addRobots(ids) {
    for (const r of ids) {
      if (this.colour[r] !== undefined) continue;
      this.robots.push(r);
      this.colour[r] = robotColour(this.robots.length - 1);
      this.poses[r] = { t: [], x: [], y: [], th: [] };
      this.visitsOf[r] = { t: [], refresh: [], cmax: [], csum: [] };
      this.trust[r] = { t: [], alpha: [], beta: [], tau: [], gamma: [], trusted: [] };
    }
  }

  /** Add the series and events of a document or a delta. */
  append(doc) {
    if (doc.robots) this.addRobots([...doc.robots].sort(robotOrder));
    const s = doc.series || {};
    if (s.poses) {
      for (const [r, cols] of Object.entries(s.poses)) {
        this.addRobots([r]);
        const p = this.poses[r];
        for (let i = 0; i < cols[0].length; i++) {
          if (p.t.length && cols[0][i] < p.t[p.t.length - 1]) continue; // out of order: keep the track monotonic
          p.t.push(cols[0][i]); p.x.push(cols[1][i]); p.y.push(cols[2][i]); p.th.push(cols[3][i]);
        }
      }
    }
    if (s.visits) this.addVisits(s.visits);
    if (s.trust) {
      const [t, robot, alpha, beta, tau, gamma, trusted] = s.trust;
      for (let i = 0; i < t.length; i++) {
        this.addRobots([robot[i]]);
        const x = this.trust[robot[i]];
        x.t.push(t[i]); x.alpha.push(alpha[i]); x.beta.push(beta[i]); x.tau.push(tau[i]); x.gamma.push(gamma[i]);
        x.trusted.push(trusted[i]);
      }
    }
    if (s.team) {
      for (let i = 0; i < s.team[0].length; i++) { this.team.t.push(s.team[0][i]); this.team.v.push(s.team[1][i]); }
    }
    if (s.moves && s.moves[0].length) {
      for (let i = 0; i < s.moves[0].length; i++) this.moves.push({ t: s.moves[0][i], node: s.moves[1][i], robot: s.moves[2][i] });
      this.moves.sort((a, b) => a.t - b.t);
      this.moveTimes = this.moves.map((m) => m.t);
      this.movesVersion++;
      this.ownersCache = null;
    }
    if (doc.events && doc.events.length) {
      this.events.push(...doc.events);
      this.events.sort((a, b) => a[0] - b[0]);
      this.eventsVersion = (this.eventsVersion || 0) + 1;
    }
    this.version++;
  }

  addVisits([t, robot, node, refresh]) {
    const order = t.map((_, i) => i).sort((a, b) => t[a] - t[b]);
    for (const i of order) {
      this.addRobots([robot[i]]);
      if (this.nodeVisits[node[i]] === undefined) this.nodeVisits[node[i]] = [];
      insertSorted(this.nodeVisits[node[i]], t[i]);
      const v = this.visitsOf[robot[i]];
      const k = v.t.length;
      const r = refresh[i] === null ? 0 : refresh[i];
      v.t.push(t[i]); v.refresh.push(r);
      v.cmax.push(k ? Math.max(v.cmax[k - 1], r) : r);
      v.csum.push(k ? v.csum[k - 1] + r : r);
    }
  }

  /** Node -> owner at time t (the scene's initial owners plus every move up to t). */
  ownersAt(t) {
    const n = this.moveTimes ? bisectRight(this.moveTimes, t) : 0;
    if (this.ownersCache && this.ownersCache.n === n) return this.ownersCache.owners;
    const owners = { ...this.initialOwners };
    for (let i = 0; i < n; i++) owners[this.moves[i].node] = this.moves[i].robot;
    this.ownersCache = { n, owners };
    return owners;
  }

  /** The robot's pose at t, interpolated between samples (null before its first sample arrived). */
  poseAt(r, t) {
    const p = this.poses[r];
    if (!p || p.t.length === 0) return null;
    const i = bisectRight(p.t, t) - 1;
    if (i < 0) return { x: p.x[0], y: p.y[0], th: p.th[0] };
    if (i >= p.t.length - 1) return { x: p.x[i], y: p.y[i], th: p.th[i] };
    const u = (t - p.t[i]) / (p.t[i + 1] - p.t[i] || 1);
    let dth = p.th[i + 1] - p.th[i];
    dth = Math.atan2(Math.sin(dth), Math.cos(dth));
    return { x: p.x[i] + u * (p.x[i + 1] - p.x[i]), y: p.y[i] + u * (p.y[i + 1] - p.y[i]), th: p.th[i] + u * dth };
  }

  /** Seconds since the node's last visit at or before t (since 0 when none). */
  idleAt(node, t) {
    const a = this.nodeVisits[node] || [];
    const i = bisectRight(a, t) - 1;
    return t - (i >= 0 ? a[i] : 0);
  }

  /** The robot's latest trust record at or before t, or null. */
  trustAt(r, t) {
    const x = this.trust[r];
    if (!x) return null;
    const i = bisectRight(x.t, t) - 1;
    if (i < 0) return null;
    return { t: x.t[i], alpha: x.alpha[i], beta: x.beta[i], tau: x.tau[i], gamma: x.gamma[i], trusted: !!x.trusted[i] };
  }

  /** Max and mean refresh of the robot's visits up to t. */
  refreshAt(r, t) {
    const v = this.visitsOf[r];
    const i = v ? bisectRight(v.t, t) - 1 : -1;
    if (i < 0) return { max: null, avg: null, visits: 0 };
    return { max: v.cmax[i], avg: v.csum[i] / (i + 1), visits: i + 1 };
  }

  /** Whether the robot is failed at t: a "failed" event and no "back" event after it. */
  failedAt(r, t) {
    let failed = false;
    for (const [et, kind, robot] of this.events) {
      if (et > t) break;
      if (robot === r && kind === "failed") failed = true;
      if (robot === r && kind === "back") failed = false;
    }
    return failed;
  }

  /** The highest idleness over all nodes at t. */
  maxIdleAt(t) {
    let m = 0;
    for (const v of this.nodes) m = Math.max(m, this.idleAt(v, t));
    return m;
  }

  /** The team's running max M_k^R at t (the latest value at or before t), or null. */
  teamAt(t) {
    const i = bisectRight(this.team.t, t) - 1;
    return i >= 0 ? this.team.v[i] : null;
  }
}
