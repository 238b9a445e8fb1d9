// Shared helpers of the dashboard pages: API calls, the header, formatting, live events.
"use strict";

// Every call carries the login cookie (same origin) and the header that tells the server
// it comes from the dashboard's own pages; without a valid login it goes to the login page.
async function api(path, options = {}) {
  const init = { credentials: "same-origin", ...options,
                 headers: { "Content-Type": "application/json", "X-Requested-With": "reprdice",
                            ...(options.headers || {}) } };
  if (init.body && typeof init.body !== "string") init.body = JSON.stringify(init.body);
  const response = await fetch(path, init);
  if (response.status === 401 && !options.noLoginRedirect) {
    location.href = `/ui/login.html?next=${encodeURIComponent(location.pathname + location.search)}`;
  }
  const text = await response.text();
  const body = text ? JSON.parse(text) : null;
  if (!response.ok) {
    const error = new Error((body && typeof body.detail === "string") ? body.detail : `HTTP ${response.status}`);
    error.status = response.status; error.body = body;
    throw error;
  }
  return body;
}

function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs)) {
    if (value === null || value === undefined || value === false) continue;
    if (key.startsWith("on")) node.addEventListener(key.slice(2), value);
    else if (key === "class") node.className = value;
    else if (key === "html") node.innerHTML = value;
    else node.setAttribute(key, value === true ? "" : value);
  }
  for (const child of children.flat()) {
    if (child === null || child === undefined || child === false) continue;
    node.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return node;
}

// A pretrain job's --set list as [field, value] pairs; a value may itself hold "=".
function setPairs(items) {
  return (items || []).map((item) => { const at = item.indexOf("="); return at < 0 ? [item, ""] : [item.slice(0, at), item.slice(at + 1)]; });
}

function statusBadge(status) { return el("span", { class: `status ${status}` }, status); }

function fmtTime(iso) {
  if (!iso) return "";
  const date = new Date(iso.endsWith("Z") || iso.includes("+") ? iso : iso + "Z");
  return date.toLocaleString();
}

function fmtDuration(startIso, endIso) {
  if (!startIso) return "";
  const parse = (s) => new Date(s.endsWith("Z") || s.includes("+") ? s : s + "Z");
  const seconds = ((endIso ? parse(endIso) : new Date()) - parse(startIso)) / 1000;
  if (seconds < 60) return `${seconds.toFixed(0)} s`;
  if (seconds < 3600) return `${(seconds / 60).toFixed(1)} min`;
  return `${(seconds / 3600).toFixed(1)} h`;
}

function fmtNumber(value, digits = 4) {
  if (value === null || value === undefined) return "";
  if (typeof value !== "number") return String(value);
  return Math.abs(value) >= 1e5 || (Math.abs(value) < 1e-3 && value !== 0)
    ? value.toExponential(2) : Number(value.toPrecision(digits)).toString();
}

function fmtBytes(n) {
  const units = ["B", "KB", "MB", "GB"];
  let i = 0;
  while (n >= 1024 && i < units.length - 1) { n /= 1024; i++; }
  return `${n.toFixed(i ? 1 : 0)} ${units[i]}`;
}

function progressBar(job) {
  if (!job.total_steps) return "";
  const fraction = Math.min(1, (job.progress_step || 0) / job.total_steps);
  return el("span", { class: "progress", title: `${job.progress_step || 0} / ${job.total_steps}` },
            el("span", { style: `width:${(fraction * 100).toFixed(1)}%` }));
}

function renderHeader(active) {
  const links = [["index", "Runs"], ["compare", "Compare"], ["launch", "Launch"], ["datasets", "Datasets"]];
  const health = el("span", { class: "health", id: "health" }, "");
  const user = el("span", { class: "user", id: "user" }, "");
  document.body.prepend(el("header", {},
    el("span", { class: "brand" }, "reprdice"),
    el("nav", {}, links.map(([page, label]) =>
      el("a", { href: `/ui/${page}.html`, class: page === active ? "active" : null }, label))),
    health, user));
  api("/api/session").then((s) => {
    if (!s.auth) return;
    user.replaceChildren(`${s.user}${s.can_write ? "" : " (read-only)"} · `,
      el("a", { href: "#", onclick: async (e) => {
        e.preventDefault(); await api("/api/session", { method: "DELETE" });
        location.href = "/ui/login.html";
      } }, "log out"));
  }).catch(() => {});
  const update = () => api("/api/health").then((h) => {
    health.textContent = `v${h.version} · ${h.database} · jobs on ${h.executor} · ${h.running} running · ${h.queued} queued · ${h.workers} worker(s)`;
  }).catch(() => { health.textContent = "server unreachable"; });
  update();
  setInterval(() => { if (document.visibilityState === "visible") update(); }, 5000);
}

// Server-sent job events; the callback gets each changed job's {id, status, progress_step, ...}.
function onJobEvents(callback) {
  const source = new EventSource("/api/events");
  source.onmessage = (message) => callback(JSON.parse(message.data));
  return source;
}

// Calls fn at most every ms milliseconds; a call in between is deferred, with its own
// (latest) arguments, to the end of the interval.
function throttle(fn, ms) {
  let timer = null, pendingArgs = null;
  return (...args) => {
    if (timer) { pendingArgs = args; return; }
    fn(...args);
    timer = setTimeout(function flush() {
      timer = null;
      if (pendingArgs) { const next = pendingArgs; pendingArgs = null; fn(...next); timer = setTimeout(flush, ms); }
    }, ms);
  };
}

function query(name) { return new URLSearchParams(location.search).get(name); }

const PALETTE = ["#2f6fde", "#e4572e", "#17a398", "#f3a712", "#8e44ad", "#5d6d7e", "#c0392b",
                 "#27ae60", "#d35400", "#2c3e50"];

// Exponential moving average with bias correction (as TensorBoard smooths).
function smooth(values, weight) {
  if (!weight) return values;
  let last = 0, count = 0;
  return values.map((v) => {
    if (v === null || !isFinite(v)) return v;
    last = last * weight + (1 - weight) * v; count++;
    return last / (1 - Math.pow(weight, count));
  });
}

// Metric keys in display order: evaluation first, then the rest by name; wall time is an axis.
function orderKeys(keys) {
  const shown = keys.filter((k) => k !== "wall_time_s").sort();
  return [...shown.filter((k) => k.startsWith("eval/")), ...shown.filter((k) => !k.startsWith("eval/"))];
}

const PLOT_CONFIG = { responsive: true, displaylogo: false };

// The charts' colours, read from the page's theme (style.css's variables), so a chart
// follows the system's light or dark scheme as the page does. Flat plotly attribute
// names, as Plotly.relayout takes them.
function plotTheme() {
  const css = getComputedStyle(document.documentElement);
  const v = (name) => css.getPropertyValue(name).trim();
  const theme = { paper_bgcolor: v("--panel"), plot_bgcolor: v("--panel"), "font.color": v("--ink"),
                  "modebar.bgcolor": "rgba(0,0,0,0)", "modebar.color": v("--muted"), "modebar.activecolor": v("--ink") };
  for (const axis of ["xaxis", "yaxis"])
    Object.assign(theme, { [`${axis}.gridcolor`]: v("--grid"), [`${axis}.zerolinecolor`]: v("--line"),
                           [`${axis}.linecolor`]: v("--line") });
  return theme;
}

// The flat names as the nested layout object Plotly.react takes.
function nested(flat) {
  const out = {};
  for (const [path, value] of Object.entries(flat)) {
    const parts = path.split(".");
    let node = out;
    for (const part of parts.slice(0, -1)) node = node[part] ||= {};
    node[parts[parts.length - 1]] = value;
  }
  return out;
}

function plotLayout(title, xTitle, yTitle) {
  const theme = nested(plotTheme());
  return { ...theme, title: { text: title, font: { size: 13 } }, uirevision: "keep",
           margin: { l: 55, r: 12, t: 34, b: 42 },
           xaxis: { ...theme.xaxis, title: { text: xTitle } },
           yaxis: { ...theme.yaxis, ...(yTitle ? { title: { text: yTitle } } : {}) },
           legend: { orientation: "h", y: -0.25, font: { size: 11 } }, hovermode: "x unified" };
}

// When the system switches between light and dark, the charts already drawn follow.
matchMedia("(prefers-color-scheme: dark)").addEventListener("change", () => {
  if (typeof Plotly === "undefined") return;
  const theme = plotTheme();
  document.querySelectorAll(".js-plotly-plot").forEach((div) => Plotly.relayout(div, theme));
});

function fmtSeconds(seconds) {
  return seconds < 60 ? `${seconds.toFixed(0)} s` : seconds < 3600 ? `${(seconds / 60).toFixed(1)} min`
    : `${(seconds / 3600).toFixed(1)} h`;
}

// Time left of a running job: the server's estimate at its measured rate (eta_s, steps
// done over the time since it started). A record that carries none (a sweep's cell) gets
// the same rate worked out here.
function eta(job) {
  let left = job.eta_s;
  if (left === undefined) {
    if (job.status !== "running" || !job.started_at || !job.total_steps || !job.progress_step) return "";
    const parse = (s) => new Date(s.endsWith("Z") || s.includes("+") ? s : s + "Z");
    const elapsed = (new Date() - parse(job.started_at)) / 1000;
    left = elapsed > 0 ? elapsed / job.progress_step * Math.max(0, job.total_steps - job.progress_step) : null;
  }
  return left === null || !isFinite(left) ? "" : `${fmtSeconds(left)} left`;
}

// Notes as markdown-lite: the text is escaped first, then headings, bold, italics, code
// and list items are marked up; no HTML of the user's ever reaches the page.
function renderNotes(text) {
  const escape = (s) => s.replace(/&/g, "&amp;").replace(/</g, "&lt;").replace(/>/g, "&gt;")
                         .replace(/"/g, "&quot;").replace(/'/g, "&#39;");
  const inline = (s) => escape(s).replace(/`([^`]+)`/g, "<code>$1</code>")
    .replace(/\*\*([^*]+)\*\*/g, "<strong>$1</strong>").replace(/\*([^*]+)\*/g, "<em>$1</em>");
  const out = [];
  let list = false;
  for (const line of (text || "").split("\n")) {
    const item = line.match(/^\s*[-*]\s+(.*)$/);
    if (item) { if (!list) { out.push("<ul>"); list = true; } out.push(`<li>${inline(item[1])}</li>`); continue; }
    if (list) { out.push("</ul>"); list = false; }
    const heading = line.match(/^(#{1,3})\s+(.*)$/);
    if (heading) out.push(`<h${heading[1].length + 2}>${inline(heading[2])}</h${heading[1].length + 2}>`);
    else if (line.trim()) out.push(`<p>${inline(line)}</p>`);
  }
  if (list) out.push("</ul>");
  return out.join("");
}
