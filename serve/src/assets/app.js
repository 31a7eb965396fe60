// dfr explorer: reads the JSON API of `dfr serve` and draws each page into the DOM (tables,
// the peak map, trends as SVG). Hand-written, no framework, nothing loaded from elsewhere.
"use strict";

const SVG = "http://www.w3.org/2000/svg";
const COLORS = ["#1f5fbf", "#e04f16", "#12b76a", "#7a5af8", "#c11574", "#0e9384", "#b54708",
  "#444ce7", "#667085", "#dc6803", "#099250", "#6172f3", "#ee46bc", "#155eef"];

const app = () => document.getElementById("app");

/** Makes an HTML element with attributes and children (strings become text). */
function h(tag, attrs, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === null || v === undefined || v === false) continue;
    if (k.startsWith("on")) el.addEventListener(k.slice(2), v);
    else el.setAttribute(k, v === true ? "" : String(v));
  }
  for (const c of children.flat()) {
    if (c === null || c === undefined) continue;
    el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return el;
}

/** Makes an SVG element. */
function s(tag, attrs, ...children) {
  const el = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v !== null && v !== undefined) el.setAttribute(k, String(v));
  }
  for (const c of children.flat()) {
    if (c === null || c === undefined) continue;
    el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return el;
}

/** GETs an API path; a refused request throws its message. */
async function api(path) {
  const response = await fetch(path);
  const body = await response.json().catch(() => ({ error: response.statusText }));
  if (!response.ok) throw new Error(body.error || response.statusText);
  return body;
}

function fmt(x, digits = 4) {
  if (x === null || x === undefined) return "";
  if (typeof x !== "number") return String(x);
  if (Number.isInteger(x)) return String(x);
  return x.toFixed(digits);
}

function q(params) {
  const u = new URLSearchParams();
  for (const [k, v] of Object.entries(params)) if (v !== null && v !== undefined && v !== "") u.set(k, v);
  const text = u.toString();
  return text ? "?" + text : "";
}

function crumbs(...links) {
  const nav = document.getElementById("crumbs");
  nav.replaceChildren(...links.flatMap((l, i) => [i ? " › " : "", l]));
}

function table(columns, rows, attrs) {
  return h("table", attrs || {},
    h("thead", {}, h("tr", {}, columns.map((c) => h("th", { class: c.num ? "num" : null }, c.title)))),
    h("tbody", {}, rows.map((r) => h("tr", r.attrs || {},
      columns.map((c) => h("td", { class: c.num ? "num" : null }, c.cell(r)))))));
}

function showError(e) {
  app().replaceChildren(h("p", { class: "error", id: "error" }, String(e.message || e)));
}

// ---------------------------------------------------------------------------------------------
// The chart: trends (or readings) over t as SVG, hover for values, lines toggled on and off.

/**
 * Draws lines over x = 1 … n (or the given xs). `lines`: {name, values, kind: "mean" | "object"
 * | "series", color, peak: {t, value}}. Returns {svg, setVisible(name, on)}.
 */
function chart({ lines, title, yLabel, xLabel = "t", xs = null, width = 900, height = 420, id = null }) {
  const m = { left: 64, right: 20, top: title ? 30 : 12, bottom: 40 };
  const n = Math.max(0, ...lines.map((l) => l.values.length));
  const xAt = xs || Array.from({ length: n }, (_, i) => i + 1);
  const all = lines.flatMap((l) => l.values.filter((v) => v !== null && Number.isFinite(v)));
  let lo = all.length ? Math.min(...all) : 0;
  let hi = all.length ? Math.max(...all) : 1;
  if (lo === hi) { lo -= 1; hi += 1; }
  const pad = (hi - lo) * 0.08;
  lo -= pad; hi += pad;
  const x0 = xAt.length ? xAt[0] : 0, x1 = xAt.length ? xAt[xAt.length - 1] : 1;
  const X = (x) => m.left + (x1 === x0 ? 0.5 : (x - x0) / (x1 - x0)) * (width - m.left - m.right);
  const Y = (y) => m.top + (1 - (y - lo) / (hi - lo)) * (height - m.top - m.bottom);
  const svg = s("svg", { class: "chart", id, width, height, viewBox: `0 0 ${width} ${height}`, role: "img" });
  if (title) svg.append(s("text", { class: "title", x: m.left, y: 18 }, title));
  // Axes and ticks.
  const axis = s("g", { class: "axis" });
  const step = niceStep(hi - lo, Math.max(2, Math.min(6, Math.floor((height - m.top - m.bottom) / 28))));
  for (let v = Math.ceil(lo / step) * step; v <= hi; v += step) {
    const y = Y(v);
    axis.append(s("line", { x1: m.left, x2: width - m.right, y1: y, y2: y, stroke: "#eaecf0" }));
    axis.append(s("text", { x: m.left - 6, y: y + 4, "text-anchor": "end" }, fmt(Math.round(v / step) * step, decimals(step))));
  }
  if (lo < 0 && hi > 0) axis.append(s("line", { x1: m.left, x2: width - m.right, y1: Y(0), y2: Y(0), stroke: "#98a2b3" }));
  // x ticks: every time point (t), or round values of a recording's times, ~70 px apart.
  const room = Math.max(2, Math.floor((width - m.left - m.right) / (xs ? 70 : 40)));
  let ticks;
  if (xs) {
    const xstep = niceStep(x1 - x0 || 1, room);
    ticks = [];
    for (let v = Math.ceil(x0 / xstep) * xstep; v <= x1 + 1e-9; v += xstep) ticks.push(Math.round(v / xstep) * xstep);
    ticks = ticks.map((v) => [v, fmt(v, decimals(xstep))]);
  } else {
    const every = Math.max(1, Math.ceil(xAt.length / room));
    ticks = xAt.filter((_, i) => i % every === 0).map((x) => [x, String(x)]);
  }
  for (const [x, label] of ticks) {
    axis.append(s("line", { x1: X(x), x2: X(x), y1: height - m.bottom, y2: height - m.bottom + 4 }));
    axis.append(s("text", { x: X(x), y: height - m.bottom + 16, "text-anchor": "middle" }, label));
  }
  axis.append(s("line", { x1: m.left, x2: width - m.right, y1: height - m.bottom, y2: height - m.bottom }));
  axis.append(s("line", { x1: m.left, x2: m.left, y1: m.top, y2: height - m.bottom }));
  axis.append(s("text", { x: (m.left + width - m.right) / 2, y: height - 6, "text-anchor": "middle" }, xLabel));
  if (yLabel) axis.append(s("text", { x: 14, y: (m.top + height - m.bottom) / 2, "text-anchor": "middle", transform: `rotate(-90 14 ${(m.top + height - m.bottom) / 2})` }, yLabel));
  svg.append(axis);
  // Lines: objects first (thin, grey), then the rest.
  const paths = new Map();
  const placed = []; // the peak labels' y, so that labels at the same t do not overlap
  const order = [...lines].sort((a, b) => (a.kind === "object" ? 0 : 1) - (b.kind === "object" ? 0 : 1));
  for (const l of order) {
    let d = "", pen = false;
    l.values.forEach((v, i) => {
      if (v === null || !Number.isFinite(v)) { pen = false; return; }
      d += `${pen ? "L" : "M"}${X(xAt[i]).toFixed(1)},${Y(v).toFixed(1)}`;
      pen = true;
    });
    const object = l.kind === "object";
    const p = s("path", {
      d, fill: "none", class: l.kind, "data-name": l.name,
      stroke: l.color || (object ? "#98a2b3" : COLORS[0]),
      "stroke-width": object ? 1 : 2.5, "stroke-opacity": object ? 0.55 : 1,
      "data-peak-t": l.peak ? l.peak.t : null,
    }, s("title", {}, l.name));
    svg.append(p);
    paths.set(l.name, p);
    if (l.peak && l.peak.t !== null && l.peak.value !== null) {
      const px = X(xAt[l.peak.t - 1]), py = Y(l.peak.value);
      svg.append(s("circle", { cx: px, cy: py, r: 5, fill: l.color || COLORS[0], stroke: "#fff", "stroke-width": 1.5, class: "peak" }));
      const right = px < width - 220;
      let ly = py - 9;
      while (placed.some((p) => Math.abs(p.x - px) < 160 && Math.abs(p.y - ly) < 14)) ly += ly < py ? -14 : 14;
      if (ly < m.top + 10) ly = py + 20;
      placed.push({ x: px, y: ly });
      svg.append(s("text", { class: "peak-label", x: px + (right ? 9 : -9), y: ly, "text-anchor": right ? "start" : "end" },
        `${l.peakName ? l.peakName + ": " : ""}peak t = ${l.peak.t}, ${fmt(l.peak.value, 3)}`));
    }
  }
  // Hover: a guide at the nearest x and the values of the visible lines there.
  const guide = s("line", { y1: m.top, y2: height - m.bottom, stroke: "#1d2330", "stroke-dasharray": "3 3", visibility: "hidden" });
  svg.append(guide);
  const overlay = s("rect", { x: m.left, y: m.top, width: width - m.left - m.right, height: height - m.top - m.bottom, fill: "transparent" });
  const tip = document.getElementById("tooltip");
  overlay.addEventListener("mousemove", (ev) => {
    const box = svg.getBoundingClientRect();
    const px = (ev.clientX - box.left) * (width / box.width);
    let best = 0;
    xAt.forEach((x, i) => { if (Math.abs(X(x) - px) < Math.abs(X(xAt[best]) - px)) best = i; });
    guide.setAttribute("x1", X(xAt[best])); guide.setAttribute("x2", X(xAt[best]));
    guide.setAttribute("visibility", "visible");
    const py = (ev.clientY - box.top) * (height / box.height);
    const shown = lines.filter((l) => paths.get(l.name).getAttribute("visibility") !== "hidden"
      && l.values[best] !== null && l.values[best] !== undefined);
    const main = shown.filter((l) => l.kind !== "object");
    const near = shown.filter((l) => l.kind === "object")
      .sort((a, b) => Math.abs(Y(a.values[best]) - py) - Math.abs(Y(b.values[best]) - py)).slice(0, 5);
    tip.replaceChildren(h("b", {}, `${xLabel} = ${fmt(xAt[best], 2)}`),
      ...[...main, ...near].map((l) => h("div", {}, `${l.name}: ${fmt(l.values[best])}`)));
    tip.hidden = false;
    tip.style.left = ev.clientX + 14 + "px";
    tip.style.top = ev.clientY + 10 + "px";
  });
  overlay.addEventListener("mouseleave", () => { tip.hidden = true; guide.setAttribute("visibility", "hidden"); });
  svg.append(overlay);
  return {
    svg,
    setVisible(name, on) { const p = paths.get(name); if (p) p.setAttribute("visibility", on ? "visible" : "hidden"); },
  };
}

function niceStep(range, ticks) {
  const raw = range / ticks;
  const mag = Math.pow(10, Math.floor(Math.log10(raw)));
  const f = raw / mag;
  return (f < 1.5 ? 1 : f < 3 ? 2 : f < 7 ? 5 : 10) * mag;
}

function decimals(step) {
  return Math.max(0, -Math.floor(Math.log10(step)));
}

// ---------------------------------------------------------------------------------------------
// Pages.

/** `/`: the datasets and runs (what `dfr datasets` and `dfr runs` show), and the reports. */
async function home() {
  crumbs();
  const [datasets, runs, reports] = await Promise.all([api("/api/datasets"), api("/api/runs"), api("/api/reports")]);
  const stages = (r) => r.plugins.map((p, i) => {
    const params = ((r.parameters || [])[i] || {}).params || {};
    const set = Object.entries(params).map(([k, v]) => `${k}=${typeof v === "string" ? v : JSON.stringify(v)}`).join(" ");
    return h("div", {}, h("b", {}, `${p.name} ${p.version}`), set ? h("span", { class: "params" }, " " + set) : null);
  });
  app().replaceChildren(
    h("h1", {}, "Datasets"),
    datasets.length ? table([
      { title: "name", cell: (d) => d.name },
      { title: "objects", num: true, cell: (d) => d.objects },
      { title: "sensors", num: true, cell: (d) => d.sensors },
      { title: "classes", num: true, cell: (d) => d.classes },
      { title: "lengths", num: true, cell: (d) => `${d.min_length}–${d.max_length}` },
      { title: "format", cell: (d) => d.format },
      { title: "imported", cell: (d) => d.imported_at },
    ], datasets.map((d) => ({ ...d, attrs: { "data-dataset": d.name } })), { id: "datasets" })
      : h("p", { class: "muted" }, "no datasets: add one with dfr import FILE or dfr simulate mira"),
    h("h1", {}, "Runs"),
    runs.length ? table([
      { title: "id", num: true, cell: (r) => r.id },
      { title: "explore", cell: (r) => r.output === "trends" && r.status === "done" ? h("a", { href: `/runs/${r.id}` }, "peak map") : "" },
      { title: "kind", cell: (r) => r.kind },
      { title: "dataset", cell: (r) => r.dataset },
      { title: "output", cell: (r) => r.output || "" },
      { title: "stages (plugin version: parameters)", cell: stages },
      { title: "status", cell: (r) => r.error ? `${r.status}: ${r.error}` : r.status },
      { title: "created (UTC)", cell: (r) => r.created.replace("T", " ").split(".")[0] },
      { title: "seconds", num: true, cell: (r) => fmt(r.duration_seconds, 2) },
    ], runs.map((r) => ({ ...r, attrs: { "data-run": r.id } })), { id: "runs" })
      : h("p", { class: "muted" }, "no runs: make one with dfr mine DATASET"),
    h("h1", {}, "Study reports"),
    reports.length ? h("ul", { id: "reports" }, reports.map((r) => h("li", {}, h("a", { href: `/reports/${encodeURIComponent(r.name)}` }, r.name))))
      : h("p", { class: "muted" }, "none given: dfr serve --report DIR shows the report dfr experiment DATASET --report DIR wrote"),
  );
}

/** `/runs/ID[?class=C&t=T]`: the peak map; a cell lists the pairs peaking there. */
async function peakPage(run, params) {
  crumbs(h("a", { href: "/" }, "workspace"), h("a", { href: `/runs/${run}` }, `run ${run}`));
  const map = await api(`/api/runs/${run}/peaks`);
  const cells = new Map(map.cells.map((c) => [`${c.class}\u0000${c.t}`, c]));
  const top = Math.max(1e-9, ...map.cells.map((c) => c.weight));
  const pairsBox = h("div", { id: "pairs" }, h("p", { class: "muted" }, "click a cell to list the pairs whose class trend peaks there"));
  const ts = Array.from({ length: map.last_t }, (_, i) => i + 1);
  const select = async (td, cls, t) => {
    document.querySelectorAll("#peakmap td.selected").forEach((x) => x.classList.remove("selected"));
    td.classList.add("selected");
    history.replaceState(null, "", `/runs/${run}${q({ class: cls, t })}`);
    pairsBox.replaceChildren(h("p", { class: "muted" }, "loading…"));
    try {
      const rows = await api(`/api/runs/${run}/trends${q({ class: cls, peak_at: t })}`);
      pairsBox.replaceChildren(
        h("h2", {}, `${rows.length} pairs of ${cls} peaking at t = ${t}`),
        table([
          { title: "pair", cell: (r) => h("a", { href: `/runs/${run}/trend${q({ class: cls, pair: `${r.a},${r.b}` })}` }, `${r.a} / ${r.b}`) },
          { title: "peak value", num: true, cell: (r) => fmt(r.peak_value) },
          { title: "support", num: true, cell: (r) => fmt(r.support, 3) },
          { title: "objects", num: true, cell: (r) => r.objects },
          { title: "compare", cell: (r) => h("a", { href: `/runs/${run}/compare${q({ pair: `${r.a},${r.b}` })}` }, "across classes") },
        ], rows.map((r) => ({ ...r, attrs: { "data-pair": `${r.a},${r.b}` } })), { id: "pair-list" }));
    } catch (e) {
      pairsBox.replaceChildren(h("p", { class: "error" }, e.message));
    }
  };
  let chosen = null;
  const grid = table(
    [{ title: "class", cell: (cls) => h("a", { href: `/runs/${run}/trend${q({ class: cls, top: 5 })}` }, cls) },
      ...ts.map((t) => ({ title: `t = ${t}`, cell: () => "" }))],
    [], { id: "peakmap" });
  const body = grid.querySelector("tbody");
  for (const cls of map.classes) {
    const tr = h("tr", { "data-class": cls }, h("th", { class: "class" }, h("a", { href: `/runs/${run}/trend${q({ class: cls, top: 5 })}` }, cls)));
    for (const t of ts) {
      const c = cells.get(`${cls}\u0000${t}`);
      const share = c ? c.weight / top : 0;
      const td = h("td", {
        class: "cell" + (share > 0.55 ? " light" : ""), "data-class": cls, "data-t": t,
        "data-pairs": c ? c.pairs : 0, "data-weight": c ? c.weight.toFixed(4) : 0,
        title: c ? `${cls}, t = ${t}: ${c.pairs} pairs, support ${fmt(c.weight, 2)}` : `${cls}, t = ${t}: none`,
        onclick: (ev) => select(ev.currentTarget, cls, t),
      }, c ? c.pairs : "");
      td.style.background = c ? `rgba(31, 95, 191, ${(0.08 + 0.92 * share).toFixed(3)})` : "#fff";
      tr.append(td);
      if (params.get("class") === cls && params.get("t") === String(t)) chosen = [td, cls, t];
    }
    body.append(tr);
  }
  grid.querySelector("thead th").textContent = "class \\ peak t";
  app().replaceChildren(
    h("h1", {}, `Run ${run}: peak map`),
    h("p", { class: "muted", id: "peak-summary" },
      `${map.classes.length} classes × t = 1…${map.last_t}; each cell: the pairs whose class-mean ${map.value_label} trend peaks there (number), shaded by their summed support.`),
    grid, pairsBox);
  if (chosen) await select(...chosen);
}

/** `/runs/ID/trend?class=C&pair=A,B` or `?class=C&top=K`: the trend view. */
async function trendPage(run, params) {
  const cls = params.get("class"), pair = params.get("pair"), top = params.get("top");
  crumbs(h("a", { href: "/" }, "workspace"), h("a", { href: `/runs/${run}` }, `run ${run}`), h("span", {}, "trend"));
  const map = await api(`/api/runs/${run}/peaks`);
  const controls = h("form", { class: "controls", method: "get", action: `/runs/${run}/trend` },
    h("label", {}, "class ", h("select", { name: "class" }, h("option", { value: "" }, "(all: compare)"),
      map.classes.map((c) => h("option", { value: c, selected: c === cls }, c)))),
    h("label", {}, "pair ", h("input", { type: "text", name: "pair", value: pair || "", placeholder: "A,B" })),
    h("label", {}, "or top ", h("input", { type: "number", name: "top", min: 1, value: top || "", placeholder: "K" })),
    h("button", { type: "submit" }, "show"));
  if (!cls || (!pair && !top)) {
    app().replaceChildren(h("h1", {}, `Run ${run}: trend view`), controls,
      h("p", { class: "muted" }, "choose a class and a pair (A,B), or a class and K for its K strongest pairs"));
    return;
  }
  if (pair) {
    // The mean trend (an index read) is drawn at once; the objects' trends when they come.
    const rows = await api(`/api/runs/${run}/trends${q({ class: cls, pair })}`);
    const mean = rows[0];
    if (!mean) throw new Error(`run ${run} has no class trend of ${pair} in ${cls}`);
    const draw = (curves) => {
      const lines = (curves ? curves.curves : []).map((c) => ({ name: c.object_id, values: c.values, kind: "object" }));
      lines.push({ name: `${cls} mean`, values: mean.mean_trend, kind: "mean", color: COLORS[1], peak: { t: mean.peak_t, value: mean.peak_value } });
      const c = chart({ lines, id: "trend", title: `${mean.a} / ${mean.b} during ${cls}`, yLabel: map.value_label });
      const toggles = !curves ? h("div", { class: "objects muted" }, "loading the objects' trends…") : h("div", { class: "objects", id: "object-toggles" },
        h("label", {}, h("input", { type: "checkbox", checked: true, id: "all-objects", onchange: (ev) => {
          for (const box of document.querySelectorAll("#object-toggles input[data-object]")) {
            box.checked = ev.target.checked; c.setVisible(box.dataset.object, box.checked);
          }
        } }), h("b", {}, `all ${curves.curves.length} objects`)),
        curves.curves.map((o) => h("label", {}, h("input", { type: "checkbox", checked: true, "data-object": o.object_id,
          onchange: (ev) => c.setVisible(o.object_id, ev.target.checked) }), " ",
          h("a", { href: `/runs/${run}/compare${q({ pair: `${mean.a},${mean.b}`, object: o.object_id })}` }, o.object_id))));
      app().replaceChildren(h("h1", {}, `Run ${run}: ${mean.a} / ${mean.b} during ${cls}`), controls,
        h("p", { id: "summary" }, `Mean ${map.value_label} trend of ${mean.objects} objects: peak at t = ${mean.peak_t} (${fmt(mean.peak_value)}), support ${fmt(mean.support, 3)}.`,
          curves && curves.truncated ? ` Showing ${curves.curves.length} of ${curves.objects} objects.` : "",
          " ", h("a", { href: `/runs/${run}/compare${q({ pair: `${mean.a},${mean.b}` })}` }, "compare across classes")),
        h("div", { class: "row" }, c.svg, toggles));
    };
    draw(null);
    draw(await api(`/api/runs/${run}/curves${q({ class: cls, pair })}`));
    return;
  }
  const rows = await api(`/api/runs/${run}/trends${q({ class: cls, top })}`);
  const lines = rows.map((r, i) => ({ name: `${r.a} / ${r.b}`, values: r.mean_trend, kind: "mean", color: COLORS[i % COLORS.length],
    peak: { t: r.peak_t, value: r.peak_value } }));
  const c = chart({ lines, id: "trend", title: `the ${rows.length} strongest pairs during ${cls}`, yLabel: map.value_label });
  const legend = h("div", { class: "legend", id: "legend" }, rows.map((r, i) => h("label", {},
    h("input", { type: "checkbox", checked: true, onchange: (ev) => c.setVisible(`${r.a} / ${r.b}`, ev.target.checked) }),
    h("span", { class: "swatch", "data-color": COLORS[i % COLORS.length] }),
    h("a", { href: `/runs/${run}/trend${q({ class: cls, pair: `${r.a},${r.b}` })}` }, `${r.a} / ${r.b}`),
    ` (peak t = ${r.peak_t}, ${fmt(r.peak_value, 3)})`)));
  legend.querySelectorAll(".swatch").forEach((sw) => { sw.style.background = sw.dataset.color; });
  app().replaceChildren(h("h1", {}, `Run ${run}: the ${rows.length} strongest pairs during ${cls}`), controls,
    h("p", { id: "summary" }, `Mean ${map.value_label} trends of ${cls}, strongest |peak value| first.`), legend, c.svg);
}

/** `/runs/ID/compare?pair=A,B[&object=O]`: one pair across classes; an object's readings. */
async function comparePage(run, params) {
  const pair = params.get("pair"), object = params.get("object");
  crumbs(h("a", { href: "/" }, "workspace"), h("a", { href: `/runs/${run}` }, `run ${run}`), h("span", {}, "compare"));
  if (!pair) {
    app().replaceChildren(h("h1", {}, `Run ${run}: compare`), h("form", { class: "controls", method: "get" },
      h("label", {}, "pair ", h("input", { type: "text", name: "pair", placeholder: "A,B" })), h("button", { type: "submit" }, "compare")));
    return;
  }
  const map = await api(`/api/runs/${run}/peaks`);
  const rows = (await api(`/api/runs/${run}/trends${q({ pair })}`)).sort((a, b) => a.class.localeCompare(b.class));
  const lines = rows.map((r, i) => ({ name: r.class, values: r.mean_trend, kind: "mean", color: COLORS[i % COLORS.length] }));
  const c = chart({ lines, id: "compare", title: `${rows[0] ? `${rows[0].a} / ${rows[0].b}` : pair}: class means`, yLabel: map.value_label, width: 640, height: 400 });
  const legend = h("div", { class: "legend" }, rows.map((r, i) => h("label", {},
    h("input", { type: "checkbox", checked: true, onchange: (ev) => c.setVisible(r.class, ev.target.checked) }),
    h("span", { class: "swatch", "data-color": COLORS[i % COLORS.length] }), r.class)));
  legend.querySelectorAll(".swatch").forEach((sw) => { sw.style.background = sw.dataset.color; });
  const peaks = table([
    { title: "class", cell: (r) => h("a", { href: `/runs/${run}/trend${q({ class: r.class, pair: `${r.a},${r.b}` })}` }, r.class) },
    { title: "peak t", num: true, cell: (r) => r.peak_t },
    { title: "peak value", num: true, cell: (r) => fmt(r.peak_value) },
    { title: "support", num: true, cell: (r) => fmt(r.support, 3) },
    { title: "objects", num: true, cell: (r) => r.objects },
  ], rows.map((r) => ({ ...r, attrs: { "data-class": r.class } })), { id: "compare-table" });
  const objectBox = h("div", { id: "object" });
  const curves = await api(`/api/runs/${run}/curves${q({ pair, limit: 50 })}`);
  const picker = h("select", { id: "object-picker", onchange: (ev) => {
    history.replaceState(null, "", `/runs/${run}/compare${q({ pair, object: ev.target.value })}`);
    showObject(ev.target.value);
  } }, h("option", { value: "" }, "(an object)"), curves.curves.map((o) => h("option", { value: o.object_id, selected: o.object_id === object }, `${o.object_id} (${o.class})`)));
  const showObject = async (id) => {
    if (!id) { objectBox.replaceChildren(); return; }
    objectBox.replaceChildren(h("p", { class: "muted" }, "loading…"));
    try {
      const o = await api(`/api/runs/${run}/objects/${encodeURIComponent(id)}${q({ pair })}`);
      const classRow = rows.find((r) => r.class === o.class);
      const trendLines = o.trends.map((values, i) => ({ name: `${id}: ${o.pairs[i]}`, values, kind: "mean", color: COLORS[1] }));
      if (classRow) trendLines.push({ name: `${o.class} mean`, values: classRow.mean_trend, kind: "mean", color: COLORS[0], peak: { t: classRow.peak_t, value: classRow.peak_value } });
      const trendChart = chart({ lines: trendLines, id: "object-trend", title: `${id}'s trend beside the ${o.class} mean`, yLabel: map.value_label, width: 640, height: 300 });
      const key = h("div", { class: "legend" }, trendLines.map((l) => h("span", {}, h("span", { class: "swatch", "data-color": l.color }), l.name)));
      key.querySelectorAll(".swatch").forEach((sw) => { sw.style.background = sw.dataset.color; });
      const wanted = new Set(o.pairs[0] ? o.pairs[0].split(",") : []);
      const sensors = [...o.sensors].sort((a, b) => (wanted.has(b.sensor) ? 1 : 0) - (wanted.has(a.sensor) ? 1 : 0));
      objectBox.replaceChildren(
        h("h2", {}, `Object ${o.object_id} (${o.class}, dataset ${o.dataset}): raw readings beside its trend`),
        key, trendChart.svg,
        h("h2", {}, `Its raw readings (the pair's sensors first)`),
        h("div", { class: "small-multiples", id: "readings" }, sensors.map((r, i) => chart({
          lines: [{ name: r.sensor, values: r.values, kind: "series", color: wanted.has(r.sensor) ? COLORS[1] : COLORS[(i + 2) % COLORS.length] }],
          xs: o.t, xLabel: "time", title: `${r.sensor}${r.states ? " (" + r.states.join(", ") + ")" : ""}`, width: 360, height: 170,
        }).svg)));
    } catch (e) {
      objectBox.replaceChildren(h("p", { class: "error" }, e.message));
    }
  };
  app().replaceChildren(h("h1", {}, `Run ${run}: ${rows[0] ? `${rows[0].a} / ${rows[0].b}` : pair} across classes`),
    legend, h("div", { class: "row" }, c.svg, peaks),
    h("h2", {}, "An object's raw readings beside its trends"), h("div", { class: "controls" }, picker), objectBox);
  if (object) await showObject(object);
}

/** Markdown (the report's subset: headings, tables, lists, code, paragraphs) as HTML nodes. */
function markdown(text, figureOf) {
  const out = [];
  const lines = text.split("\n");
  const inline = (t) => {
    const frag = document.createDocumentFragment();
    const re = /!\[([^\]]*)\]\(([^)]+)\)|\*\*([^*]+)\*\*|`([^`]+)`/g;
    let last = 0, mm;
    while ((mm = re.exec(t))) {
      frag.append(t.slice(last, mm.index));
      if (mm[2] !== undefined) {
        const src = figureOf(mm[2]);
        frag.append(src ? h("img", { src, alt: mm[1] }) : mm[0]);
      } else if (mm[3] !== undefined) frag.append(h("b", {}, mm[3]));
      else frag.append(h("code", {}, mm[4]));
      last = re.lastIndex;
    }
    frag.append(t.slice(last));
    return frag;
  };
  for (let i = 0; i < lines.length; i++) {
    const line = lines[i];
    if (/^#{1,6} /.test(line)) {
      const level = Math.min(6, line.match(/^#+/)[0].length + 1);
      out.push(h(`h${level}`, {}, inline(line.replace(/^#+ /, ""))));
    } else if (line.startsWith("|")) {
      const rows = [];
      while (i < lines.length && lines[i].startsWith("|")) rows.push(lines[i++]);
      i--;
      const cells = (r) => r.replace(/^\|/, "").replace(/\|$/, "").split("|").map((c) => c.trim());
      const body = rows.filter((r, k) => k !== 1 || !/^\|[\s:|-]+\|$/.test(r));
      const [head, ...rest] = body;
      out.push(h("table", {}, h("thead", {}, h("tr", {}, cells(head).map((c) => h("th", {}, inline(c))))),
        h("tbody", {}, rest.map((r) => h("tr", {}, cells(r).map((c) => h("td", {}, inline(c))))))));
    } else if (line.startsWith("```")) {
      const code = [];
      while (++i < lines.length && !lines[i].startsWith("```")) code.push(lines[i]);
      out.push(h("pre", {}, code.join("\n")));
    } else if (/^\s*[-*] /.test(line)) {
      const items = [];
      while (i < lines.length && /^\s*[-*] /.test(lines[i])) items.push(lines[i++].replace(/^\s*[-*] /, ""));
      i--;
      out.push(h("ul", {}, items.map((t) => h("li", {}, inline(t)))));
    } else if (line.trim()) {
      out.push(h("p", {}, inline(line)));
    }
  }
  return out;
}

/** `/reports/NAME`: a study report (Table I analogue, per-class accuracy, t-tests, figures). */
async function reportPage(name) {
  crumbs(h("a", { href: "/" }, "workspace"), h("span", {}, `report ${name}`));
  const r = await api(`/api/reports/${encodeURIComponent(name)}`);
  const figure = (file) => `/api/reports/${encodeURIComponent(name)}/figures/${encodeURIComponent(file)}`;
  const figureOf = (src) => {
    const base = src.split("/").pop().replace(/\.(png|svg)$/, ".svg");
    return r.figures.includes(base) ? figure(base) : null;
  };
  const body = markdown(r.markdown, figureOf);
  const shown = new Set([...r.markdown.matchAll(/\]\(([^)]+)\)/g)].map((mm) => mm[1].split("/").pop().replace(/\.png$/, ".svg")));
  const rest = r.figures.filter((f) => !shown.has(f));
  app().replaceChildren(h("div", { class: "report", id: "report" }, ...body,
    rest.length ? h("h2", {}, "Figures") : null, rest.map((f) => h("div", {}, h("img", { src: figure(f), alt: f })))));
}

async function route() {
  const path = location.pathname.replace(/\/+$/, "") || "/";
  const params = new URLSearchParams(location.search);
  let m;
  try {
    if (path === "/") await home();
    else if ((m = path.match(/^\/runs\/([^/]+)$/))) await peakPage(m[1], params);
    else if ((m = path.match(/^\/runs\/([^/]+)\/trend$/))) await trendPage(m[1], params);
    else if ((m = path.match(/^\/runs\/([^/]+)\/compare$/))) await comparePage(m[1], params);
    else if ((m = path.match(/^\/reports\/([^/]+)$/))) await reportPage(decodeURIComponent(m[1]));
    else throw new Error(`no page ${path}`);
    document.body.dataset.ready = "1";
  } catch (e) {
    showError(e);
    document.body.dataset.ready = "error";
  }
}

document.addEventListener("DOMContentLoaded", route);
