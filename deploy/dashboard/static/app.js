// The dashboard page: loads a replay (/api/run) or follows a live run (/api/live, server-sent events),
// and draws the run at the current time on every animation frame. `window.dashboard` is the page's state
// for scripts and tests (read-only views plus seek / play / pause); nothing here can reach the run.

import { TimeChart } from "./charts.js";
import { MapView } from "./mapview.js";
import { EventLog, HealthPanel, RobotTable } from "./panels.js";
import { RunStore } from "./store.js";
import { idleGradient, secs } from "./util.js";

const $ = (id) => document.getElementById(id);
const LIVE_LAG_WALL_S = 0.25;   // a live page shows the run this much behind, to interpolate poses
const PANEL_PERIOD_MS = 200;    // text panels refresh at most 5 times a second
const IDLE_SAMPLES = 400;       // points of the "max node idleness" line over the run

const api = (window.dashboard = { ready: false, mode: null, errors: [], time: 0, playing: false });
window.addEventListener("error", (e) => api.errors.push(String(e.message)));
window.addEventListener("unhandledrejection", (e) => api.errors.push(String(e.reason)));

class Dashboard {
  constructor(doc) {
    this.store = new RunStore(doc);
    this.mode = doc.mode;
    const scene = this.store.scene;
    this.end = doc.run && doc.run.end_s ? doc.run.end_s : scene.duration_s;
    this.t = this.mode === "replay" ? 0 : doc.now || 0;
    this.playing = this.mode === "replay";
    this.speed = Number($("speed").value);
    this.follow = this.mode === "live";
    this.selected = null;
    this.lastFrame = null;
    this.panelAt = 0;
    this.chartVersion = -1;
    this.chartAt = 0;
    this.idle = { t: [], v: [] };
    this.state = doc.state || "ended";
    this.health = doc.health || null;
    this.liveClock(doc);
    this.map = new MapView($("map"), this.store);
    const seek = (t) => this.seek(t);
    this.tau = new TimeChart($("tau"), { yMin: 0, yMax: 1, format: (v) => v.toFixed(1), onSeek: seek });
    this.gamma = new TimeChart($("gamma"), { yMin: 0, yMax: 1, format: (v) => v.toFixed(1), onSeek: seek });
    this.team = new TimeChart($("team"), { yMin: 0, format: (v) => v.toFixed(0), onSeek: seek });
    this.table = new RobotTable($("robots-body"), this.store, (r) => {
      this.selected = r; this.map.selected = r; this.chartVersion = -1;
    });
    this.events = new EventLog($("events"), this.store, seek);
    this.healthPanel = new HealthPanel($("health"));
    this.header(doc);
    $("slider").max = String(this.end);
    document.body.classList.toggle("live", this.mode === "live");
    $("overlay").hidden = true;
  }

  /** Let go of the page's elements (a new run's dashboard takes them over). */
  dispose() {
    for (const part of [this.map, this.tau, this.gamma, this.team]) part.dispose();
  }

  header(doc) {
    const s = this.store.scene;
    $("mode").textContent = this.mode === "live" ? "live" : "replay";
    $("mode").className = `badge ${this.mode}`;
    const where = this.mode === "live" ? `run ${doc.run.id}` : doc.run.folder;
    $("runinfo").textContent = `${s.name} · ${s.strategy} · ${this.store.robots.length} robots · seed ${s.seed} · ` +
      `P = ${s.period_s.toFixed(1)} s · ${where}`;
    $("runinfo").title = `scenario: ${s.source}; map: ${s.map.source}`;
    const th = s.thresholds;
    $("tau-legend").textContent = `dashed: θτ = ${th.theta_tau}` + (th.recover_tau !== th.theta_tau ? `, back in T at τ ≥ ${th.recover_tau}` : "");
    $("gamma-legend").textContent = `dashed: θγ = ${th.theta_gamma} (untrusted when τ < θτ and γ > θγ)`;
    $("idle-bar").style.background = idleGradient();
    const P = s.period_s;
    $("idle-ticks").replaceChildren(...["0 s", `P ${P.toFixed(0)} s`, `2P ${(2 * P).toFixed(0)} s`, `≥ 3P ${(3 * P).toFixed(0)} s`]
      .map((x) => Object.assign(document.createElement("span"), { textContent: x })));
  }

  liveClock(doc) {
    if (this.mode !== "live") return;
    const clock = doc.scene_clock || {};
    this.scale = clock.time_scale || this.store.scene.time_scale;
    if (clock.duration_s) { this.end = clock.duration_s; $("slider").max = String(this.end); }
    this.serverNow = doc.now || 0;
    this.serverAt = performance.now();
  }

  onDelta(delta) {
    this.store.append(delta);
    this.state = delta.state;
    this.health = delta.health;
    this.liveClock(delta);
  }

  liveNow() {
    if (this.state === "ended") return this.end;
    const ahead = Math.min((performance.now() - this.serverAt) / 1000, 0.3);
    return Math.max(0, Math.min(this.end, this.serverNow + (ahead - LIVE_LAG_WALL_S) * this.scale));
  }

  seek(t) {
    const limit = this.mode === "live" ? this.liveNow() : this.end;
    this.t = Math.max(0, Math.min(limit, t));
    if (this.mode === "live") this.follow = this.t >= limit - 1e-6;
    this.panelAt = 0;
  }

  frame(now) {
    const dt = this.lastFrame === null ? 0 : (now - this.lastFrame) / 1000;
    this.lastFrame = now;
    if (this.mode === "live" && this.follow) {
      this.t = Math.max(this.t, this.liveNow());
    } else if (this.playing) {
      const limit = this.mode === "live" ? this.liveNow() : this.end;
      this.t = Math.min(limit, this.t + dt * this.speed);
      if (this.mode === "live" && this.t >= limit) this.follow = true;
      if (this.mode === "replay" && this.t >= this.end) this.playing = false;
    }
    this.map.update(this.t);
    if (now - this.panelAt >= PANEL_PERIOD_MS) {
      this.panelAt = now;
      this.table.update(this.t);
      this.events.update(this.t);
      if (this.mode === "live") this.healthPanel.update(this.health, this.state, this.store.robots.length + 1);
      this.updateCharts(now);
    }
    const msg = this.store.robots.some((r) => this.store.trust[r].t.length) ? "" :
      (this.mode === "live" ? "waiting for the first patrol period" : "no trust records");
    this.tau.draw(this.t, msg);
    this.gamma.draw(this.t, msg);
    this.team.draw(this.t);
    this.transport();
    api.time = this.t; api.playing = this.playing; api.follow = this.follow; api.state = this.state;
  }

  updateCharts(now) {
    if (this.chartVersion === this.store.version && this.mode === "replay") return;
    if (this.mode === "live" && now - this.chartAt < 250 && this.chartVersion !== -1) return;
    this.chartVersion = this.store.version;
    this.chartAt = now;
    const s = this.store.scene, th = s.thresholds;
    const series = (key) => this.store.robots.map((r) => ({
      id: r, colour: this.store.colour[r], t: this.store.trust[r].t, v: this.store.trust[r][key],
      width: (s.poor || []).includes(r) ? 2.4 : 1.4, highlight: this.selected === r,
      dim: this.selected !== null && this.selected !== r,
    }));
    const tauLines = [{ v: th.theta_tau, label: `θτ ${th.theta_tau}`, colour: "#ff6b6b" }];
    if (th.recover_tau !== th.theta_tau) tauLines.push({ v: th.recover_tau, label: `recover ${th.recover_tau}`, colour: "#59a14f" });
    this.tau.set(series("tau"), tauLines, this.end);
    this.gamma.set(series("gamma"), [{ v: th.theta_gamma, label: `θγ ${th.theta_gamma}`, colour: "#ff6b6b" }], this.end);
    this.sampleIdle();
    const team = [
      { id: "max node idleness", colour: "rgba(255,138,61,0.75)", t: this.idle.t, v: this.idle.v, width: 1, stepped: false },
      { id: "M_k^R", colour: "#e8edf3", t: this.store.team.t, v: this.store.team.v, width: 2.2, dots: true },
    ];
    const lines = [];
    if (s.reference) lines.push({ v: s.reference.value, label: s.reference.label, colour: "#59a14f" });
    this.team.set(team, lines, this.end);
  }

  sampleIdle() {
    const dt = this.end / IDLE_SAMPLES;
    const upTo = this.mode === "replay" ? this.end : this.liveNow();
    if (this.mode === "live") {  // late visits change the past: recompute the last few samples
      const keep = Math.max(0, this.idle.t.length - 5);
      this.idle.t.length = keep; this.idle.v.length = keep;
    }
    for (let k = this.idle.t.length; k * dt <= upTo + 1e-9 && k <= IDLE_SAMPLES; k++) {
      this.idle.t.push(k * dt);
      this.idle.v.push(this.store.maxIdleAt(k * dt));
    }
  }

  transport() {
    $("play").textContent = this.playing ? "❚❚ pause" : "▶ play";
    const slider = $("slider");
    if (document.activeElement !== slider || this.playing || this.follow) slider.value = String(this.t);
    const team = this.store.teamAt(this.t);
    $("clock").textContent = `t = ${this.t.toFixed(1)} s / ${this.end.toFixed(0)} s`;
    $("team-now").textContent = `M_k^R ${secs(team)} · max node idleness ${secs(this.store.maxIdleAt(this.t))}`;
    $("follow").classList.toggle("on", this.follow);
    $("live-state").textContent = this.mode === "live" ? this.state : "";
    $("live-state").className = `state-badge ${this.state}`;
  }
}

let app = null;

function loop(now) {
  try {
    if (app) {
      const started = performance.now();
      app.frame(now);
      api.frameMs = 0.9 * (api.frameMs || 0) + 0.1 * (performance.now() - started);  // script time per frame
    }
  } catch (err) {
    api.errors.push(String(err));
    console.error(err);
  }
  requestAnimationFrame(loop);
}

function wire() {
  $("play").addEventListener("click", () => { if (!app) return; app.playing = !app.playing; if (app.playing && app.t >= app.end) app.t = 0; app.follow = false; });
  $("speed").addEventListener("change", () => { if (app) app.speed = Number($("speed").value); });
  $("slider").addEventListener("input", () => { if (app) { app.follow = false; app.seek(Number($("slider").value)); } });
  $("follow").addEventListener("click", () => { if (app) { app.follow = true; app.playing = false; } });
  document.addEventListener("keydown", (ev) => {
    if (ev.key === " " && app && ev.target === document.body) { ev.preventDefault(); $("play").click(); }
  });
  api.seek = (t) => { if (app) { app.follow = false; app.seek(t); } };
  api.play = () => { if (app) { app.playing = true; app.follow = false; } };
  api.pause = () => { if (app) app.playing = false; };
  api.setSpeed = (x) => { $("speed").value = String(x); if (app) app.speed = x; };
  api.view = () => {
    if (!app) return null;
    const frame = app.map.lastFrame;
    return { time: frame.time, mode: app.mode, state: app.state, robots: frame.robots, nodes: frame.nodes, tauPoints: app.tau.points, gammaPoints: app.gamma.points,
             teamPoints: app.store.team.t.length, health: app.health, events: app.store.events.map((e) => ({ t: e[0], kind: e[1], robot: e[2], text: e[3] })) };
  };
}

function start(doc) {
  if (app) app.dispose();
  app = new Dashboard(doc);
  api.mode = doc.mode;
  api.ready = true;
}

function waiting(status) {
  if (app) app.dispose();
  app = null;
  api.ready = false;
  $("overlay").hidden = false;
  $("overlay-text").textContent = status || "waiting for a run";
  $("mode").textContent = "live";
  $("mode").className = "badge live";
}

async function boot() {
  wire();
  requestAnimationFrame(loop);
  const info = await (await fetch("/api/info")).json();
  api.mode = info.mode;
  if (info.mode === "replay") {
    $("overlay-text").textContent = "loading the run…";
    const response = await fetch("/api/run");
    start(await response.json());
    return;
  }
  $("speed").value = "1";
  const source = new EventSource("/api/live");
  source.addEventListener("snapshot", (ev) => {
    const doc = JSON.parse(ev.data);
    if (!doc.scene) waiting(doc.status); else start(doc);
  });
  source.addEventListener("delta", (ev) => {
    const delta = JSON.parse(ev.data);
    if (app) app.onDelta(delta); else if (delta.status) $("overlay-text").textContent = delta.status;
  });
}

boot().catch((err) => { api.errors.push(String(err)); console.error(err); });
