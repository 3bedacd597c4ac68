// The text panels: the robot table, the event log (click an entry to jump there) and, live, the health.

import { el, num, secs } from "./util.js";

export class RobotTable {
  constructor(tbody, store, onSelect) {
    this.tbody = tbody; this.store = store; this.onSelect = onSelect;
    tbody.replaceChildren();
    this.rows = {};
    this.selected = null;
  }

  row(r) {
    if (this.rows[r]) return this.rows[r];
    const cells = {};
    const tr = el("tr", { "data-robot": r });
    const swatch = el("span", { class: "swatch" });
    swatch.style.background = this.store.colour[r];
    const name = el("td", { class: "name" }, swatch, document.createTextNode(r));
    tr.append(name);
    for (const k of ["state", "tau", "gamma", "nodes", "max", "avg"]) { cells[k] = el("td", { class: k }); tr.append(cells[k]); }
    tr.addEventListener("click", () => {
      this.selected = this.selected === r ? null : r;
      for (const [id, x] of Object.entries(this.rows)) x.tr.classList.toggle("selected", id === this.selected);
      this.onSelect(this.selected);
    });
    this.tbody.append(tr);
    this.rows[r] = { tr, cells };
    return this.rows[r];
  }

  update(t) {
    const store = this.store;
    const owners = store.ownersAt(t);
    const nodesOf = {};
    for (const [v, r] of Object.entries(owners)) (nodesOf[r] = nodesOf[r] || []).push(Number(v));
    for (const r of store.robots) {
      const { tr, cells } = this.row(r);
      const trust = store.trustAt(r, t);
      const failed = store.failedAt(r, t);
      const poor = (store.scene.poor || []).includes(r);
      let state = trust ? (trust.trusted ? "trusted" : "untrusted") : "—";
      if (failed) state = "failed";
      setText(cells.state, state);
      cells.state.className = `state ${state === "—" ? "unknown" : state}`;
      cells.state.title = poor ? "poor performer (scenario)" : "";
      tr.classList.toggle("poor", poor);
      setText(cells.tau, trust ? num(trust.tau) : "—");
      setText(cells.gamma, trust ? num(trust.gamma) : "—");
      const nodes = (nodesOf[r] || []).sort((a, b) => a - b).join(" ");
      setText(cells.nodes, nodes);
      if (cells.nodes.title !== nodes) cells.nodes.title = nodes;
      const refresh = store.refreshAt(r, t);
      setText(cells.max, secs(refresh.max));
      setText(cells.avg, secs(refresh.avg));
    }
  }
}

export class EventLog {
  constructor(list, store, onSeek) {
    this.list = list; this.store = store; this.onSeek = onSeek;
    this.version = -1;
    this.items = [];
  }

  update(t) {
    if (this.version !== this.store.eventsVersion) {
      this.version = this.store.eventsVersion;
      this.items = this.store.events.map(([et, kind, robot, text]) => {
        const li = el("li", { class: `event ${kind}`, "data-t": et, "data-kind": kind, "data-robot": robot, tabindex: "0",
                              title: "jump to this moment" },
                      el("span", { class: "when", text: `${et.toFixed(1)} s` }),
                      el("span", { class: "kind", text: kind }),
                      el("span", { class: "text", text }));
        const go = () => this.onSeek(et);
        li.addEventListener("click", go);
        li.addEventListener("keydown", (ev) => { if (ev.key === "Enter") go(); });
        return li;
      });
      this.list.replaceChildren(...this.items);
    }
    for (const li of this.items) li.classList.toggle("future", Number(li.dataset.t) > t + 1e-6);
  }
}

export class HealthPanel {
  constructor(root) { this.root = root; }

  update(health, state, expected) {
    if (!health) return;
    const rates = health.rates || {};
    const total = Object.values(rates).reduce((a, b) => a + b, 0);
    const lag = health.lag_ms;
    const stats = [
      ["state", state],
      ["messages", `${total.toFixed(0)} /s`],
      ["delivery lag p50", lag ? `${lag.p50.toFixed(1)} ms` : "—"],
      ["delivery lag max", lag ? `${lag.max.toFixed(1)} ms` : "—"],
      ["received", String(health.received ?? 0)],
      ["retransmissions", String(health.repeated ?? 0)],
      ["malformed", String(health.malformed ?? 0)],
      ["dropped here", String(health.dropped ?? 0)],
      ["processes alive", `${(health.alive || []).length} / ${expected}`],
      ["failed", (health.failed || []).join(" ") || "none"],
    ];
    const grid = el("dl", { class: "stats" });
    for (const [k, v] of stats) grid.append(el("div", {}, el("dt", { text: k }), el("dd", { text: v })));
    const chips = el("div", { class: "rates" }, el("span", { class: "label", text: "per channel" }));
    for (const [k, v] of Object.entries(rates)) chips.append(el("span", { class: "chip", text: `${k} ${v.toFixed(0)}/s` }));
    this.root.replaceChildren(grid, chips);
  }
}

function setText(node, text) {
  if (node.textContent !== text) node.textContent = text;
}
