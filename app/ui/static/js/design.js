// The design page: a K_D slider over a rig's precomputed sweep (POST /rigs/{id}/design-sweep,
// cached as an analysis). Every slider move redraws from the loaded arrays, no request.
import { api, boot, el, fmt, plot, plotError, setupSession, showError } from "./common.js";

const rigId = boot.rig_id;
const $ = (id) => document.getElementById(id);
let S = null;           // the sweep
let idx = 0;            // current grid index
let pending = boot.state || null;
window.__latencies = [];
const LABELS = { tool_bending: "tool bending", tool_bending_conjugate: "tool bending", pitching: "pitching",
  pitching_conjugate: "pitching" };

function nearest(kd) {
  let best = 0;
  for (let i = 1; i < S.kd_Ns_per_m.length; i++)
    if (Math.abs(S.kd_Ns_per_m[i] - kd) < Math.abs(S.kd_Ns_per_m[best] - kd)) best = i;
  return best;
}

function polesAt(i) {
  return S.branches.map((b, j) => ({ j, label: b.label, re: b.real[i], im: b.imag[i] }));
}
function zetaOf(p) { const m = Math.hypot(p.re, p.im); return m > 0 ? -p.re / m : 1; }

function reqMet(i) {
  const zmin = Number($("zeta-min").value) || 0, floor = Number($("bmax-floor").value) || 0;
  const z = Math.min(...polesAt(i).map(zetaOf));
  return { damping: z >= zmin, bmax: S.b_max[i] >= floor, zmin: z };
}

function drawBand() {
  const n = S.kd_Ns_per_m.length, stops = [];
  for (let i = 0; i < n; i++) {
    const r = reqMet(i), c = r.damping && r.bmax ? "#2da44e" : (r.damping || r.bmax ? "#d4a72c" : "#cf222e");
    stops.push(`${c} ${(100 * i / n).toFixed(3)}% ${(100 * (i + 1) / n).toFixed(3)}%`);
  }
  $("req-band").style.background = `linear-gradient(to right, ${stops.join(",")})`;
}

function vline(x, color, dash, name) {
  return { type: "line", x0: x, x1: x, yref: "paper", y0: 0, y1: 1, line: { color, dash, width: 1.5 }, name };
}

function markers() {
  return [vline(S.kd_base, "#6e7781", "dot"), vline(S.kd_opt, "#8250df", "dash"), vline(S.kd_for_max_b_max, "#bf3989", "dashdot")];
}
const MARK_NOTE = "dotted: base K_D · dashed: optimal damping · dash-dot: b_max optimum";

function frfMag(i) { return S.frf.real[i].map((re, k) => Math.hypot(re, S.frf.imag[i][k])); }
function frfPhase(i) {
  let prev = null;
  return S.frf.real[i].map((re, k) => {
    let p = Math.atan2(S.frf.imag[i][k], re) * 180 / Math.PI;
    if (prev !== null) { while (p - prev > 180) p -= 360; while (p - prev < -180) p += 360; }
    prev = p; return p;
  });
}
function coneShapes(zmin) {
  const R = S.radius_rad_s, s = Math.sqrt(Math.max(0, 1 - zmin * zmin));
  const x = -zmin * R, y = s * R;
  return [{ type: "path", path: `M 0 0 L ${x} ${y} L ${R * 0.05} ${y} L ${R * 0.05} ${-y} L ${x} ${-y} Z`,
    fillcolor: "rgba(207,34,46,0.07)", line: { color: "rgba(207,34,46,0.6)", width: 1, dash: "dot" } }];
}

async function drawStatic() {
  const tr = S.branches.map((b) => ({ x: b.real, y: b.imag, mode: "lines", name: b.label ? LABELS[b.label] : "other branch",
    showlegend: !!b.label && !b.label.endsWith("conjugate"), line: { width: b.label ? 2 : 1,
    color: b.label && b.label.startsWith("tool") ? "#0b5cad" : b.label && b.label.startsWith("pitching") ? "#1a7f37" : "#8c959f" } }));
  tr.push({ x: S.open_loop_poles.map((p) => p.real), y: S.open_loop_poles.map((p) => p.imag), mode: "markers", name: "K_D = 0",
    marker: { symbol: "x-thin-open", size: 9, color: "#57606a" } });
  tr.push({ x: S.zeros.map((p) => p.real), y: S.zeros.map((p) => p.imag), mode: "markers", name: "zeros",
    marker: { symbol: "circle-open", size: 10, color: "#24292f" } });
  if (S.pinning_zero) tr.push({ x: [S.pinning_zero.real, S.pinning_zero.real], y: [S.pinning_zero.imag, -S.pinning_zero.imag],
    mode: "markers", name: "pinning zero", marker: { symbol: "star-open", size: 14, color: "#bf3989" } });
  const ib = S.kd_Ns_per_m.indexOf(S.kd_base), pb = polesAt(ib);
  // the moving traces start with the base design's data: a trace drawn empty gets no legend entry
  tr.push({ x: pb.map((p) => p.re), y: pb.map((p) => p.im), mode: "markers", name: "poles at K_D", marker: { symbol: "x", size: 11, color: "#cf222e" } });
  const R = S.radius_rad_s;
  const tool = S.branches.find((b) => b.label === "tool_bending");
  const xmin = Math.min(...S.branches.flatMap((b) => b.real).filter((v) => v > -R));
  await plot("plot-locus", tr, { title: { text: "Root locus over K_D" }, xaxis: { title: "Re s (1/s)", range: [Math.max(xmin * 1.1, -R), R * 0.05] },
    yaxis: { title: "Im s (rad/s)", range: [-R, R] }, shapes: coneShapes(Number($("zeta-min").value) || 0),
    annotations: tool ? [{ x: tool.real[0], y: tool.imag[0], text: "tool", showarrow: true, ax: 30, ay: -20 }] : [] });
  await plot("plot-zeta", [{ x: S.kd_Ns_per_m, y: S.tool_zeta, mode: "lines", name: "tool-mode ζ" },
    { x: [S.kd_base], y: [S.tool_zeta[ib]], mode: "markers", name: "current", marker: { size: 10, color: "#cf222e" } }],
    { title: { text: "Tool-mode damping vs K_D" }, xaxis: { title: "K_D (N s/m)" }, yaxis: { title: "ζ" }, shapes: markers(),
      annotations: [{ xref: "paper", yref: "paper", x: 0, y: 1.08, showarrow: false, text: MARK_NOTE, font: { size: 10 } }] });
  await plot("plot-bmax", [{ x: S.kd_Ns_per_m, y: S.b_max, mode: "lines", name: "b_max" },
    { x: [S.kd_base], y: [S.b_max[ib]], mode: "markers", name: "current", marker: { size: 10, color: "#cf222e" } }],
    { title: { text: `b_max vs K_D (${S.b_max_unit})` }, xaxis: { title: "K_D (N s/m)" }, yaxis: { title: `b_max (${S.b_max_unit})` },
      shapes: markers() });
  const w = S.frf.omega_rad_s;
  let lo = Infinity, hi = 0;
  let plo = Infinity, phi = -Infinity;
  S.kd_Ns_per_m.forEach((_, i) => {
    for (const v of frfMag(i)) { if (v > 0) { lo = Math.min(lo, v); hi = Math.max(hi, v); } }
    for (const v of frfPhase(i)) { plo = Math.min(plo, v); phi = Math.max(phi, v); }
  });
  await plot("plot-frf", [{ x: w, y: frfMag(ib), mode: "lines", name: "base K_D", line: { color: "#afb8c1" } },
    { x: w, y: frfMag(ib), mode: "lines", name: "current K_D", line: { color: "#0b5cad" } },
    { x: w, y: frfPhase(ib), mode: "lines", name: "phase, base", yaxis: "y2", line: { color: "#afb8c1", dash: "dot" }, showlegend: false },
    { x: w, y: frfPhase(ib), mode: "lines", name: "phase", yaxis: "y2", line: { color: "#1a7f37", dash: "dot" } }],
    { title: { text: `FRF ${S.frf.output}/${S.frf.input} (${S.frf.unit})` }, xaxis: { title: "ω (rad/s)", type: "log", anchor: "y2" },
      yaxis: { title: `|G| (${S.frf.unit})`, type: "log", domain: [0.42, 1], range: [Math.log10(lo) - 0.1, Math.log10(hi) + 0.1] },
      yaxis2: { title: "phase (deg)", domain: [0, 0.36], range: [plo - 10, phi + 10] } });
  const n = S.lobes.spindle_speed_rpm;
  await plot("plot-lobes", [{ x: n, y: S.lobes.b_lim[ib], mode: "lines", name: "base K_D", line: { color: "#afb8c1" }, connectgaps: false },
    { x: n, y: S.lobes.b_lim[ib], mode: "lines", name: "stability boundary", fill: "tozeroy", fillcolor: "rgba(45,164,78,0.12)", line: { color: "#0b5cad" } },
    { x: [n[0], n[n.length - 1]], y: [S.b_max[ib], S.b_max[ib]], mode: "lines", name: "b_max asymptote", line: { dash: "dash", color: "#cf222e" } }],
    { title: { text: `Turning lobes (K_f b, ${S.lobes.b_lim_unit}); stable below` }, xaxis: { title: "spindle speed (rev/min)", type: "log" },
      yaxis: { title: `K_f b (${S.lobes.b_lim_unit})`, range: [0, 4 * Math.max(...S.b_max)] } });
}

let drawing = Promise.resolve();

// Data-only update of some traces (axes fixed): Plotly's animate path without a redraw is
// several times faster than restyle, which rebuilds the whole figure.
function fast(id, data, traces) {
  // a newer update interrupts this one and Plotly rejects its promise (with undefined):
  // that frame is superseded, not failed
  return Plotly.animate(id, { data, traces }, { transition: { duration: 0 }, frame: { duration: 0, redraw: false }, mode: "immediate" })
    .catch((e) => { if (e !== undefined) throw e; });
}

async function update(i, t0) {
  idx = Math.max(0, Math.min(S.kd_Ns_per_m.length - 1, i));
  const kd = S.kd_Ns_per_m[idx];
  const slider = $("kd-slider");
  slider.value = String(idx);
  slider.setAttribute("aria-valuetext", `K_D ${fmt(kd, 6)} N s/m, b_max ${fmt(S.b_max[idx])} ${S.b_max_unit}`);
  $("kd-input").value = String(kd);
  const out = $("kd-value"); out.textContent = fmt(kd, 6); out.dataset.kd = String(kd); out.dataset.index = String(idx);
  const z = $("zeta-value"); z.textContent = fmt(S.tool_zeta[idx], 5); z.dataset.value = String(S.tool_zeta[idx]);
  const b = $("bmax-value"); b.textContent = fmt(S.b_max[idx], 6); b.dataset.value = String(S.b_max[idx]);
  $("wc-value").textContent = fmt(S.chatter_frequency_rad_s[idx], 6);
  const r = reqMet(idx), rv = $("req-value");
  rv.textContent = `damping ${r.damping ? "met" : "not met"} (min ζ ${fmt(r.zmin, 3)}), b_max floor ${r.bmax ? "met" : "not met"}`;
  rv.className = r.damping && r.bmax ? "met" : "unmet";
  const poles = polesAt(idx);
  const tb = $("pole-table").querySelector("tbody");
  tb.replaceChildren(...poles.map((p) => el("tr", { dataset: { real: String(p.re), imag: String(p.im) } },
    el("td", { text: p.label ? p.label.replace(/_/g, " ") : `branch ${p.j + 1}` }),
    el("td", { class: "num", text: fmt(p.re, 7) }), el("td", { class: "num", text: fmt(p.im, 7) }),
    el("td", { class: "num", text: fmt(Math.hypot(p.re, p.im), 6) }), el("td", { class: "num", text: fmt(zetaOf(p), 4) }))));
  const nLocus = S.branches.length + 2 + (S.pinning_zero ? 1 : 0);
  const lob = S.lobes.spindle_speed_rpm;
  drawing = Promise.all([
    fast("plot-locus", [{ x: poles.map((p) => p.re), y: poles.map((p) => p.im) }], [nLocus]),
    fast("plot-zeta", [{ x: [kd], y: [S.tool_zeta[idx]] }], [1]),
    fast("plot-bmax", [{ x: [kd], y: [S.b_max[idx]] }], [1]),
    fast("plot-frf", [{ x: S.frf.omega_rad_s, y: frfMag(idx) }, { x: S.frf.omega_rad_s, y: frfPhase(idx) }], [1, 3]),
    fast("plot-lobes", [{ x: lob, y: S.lobes.b_lim[idx] }, { x: [lob[0], lob[lob.length - 1]], y: [S.b_max[idx], S.b_max[idx]] }], [1, 2]),
  ]);
  await drawing;
  document.body.dataset.kdIndex = String(idx);
  if (t0 !== undefined) requestAnimationFrame(() => {
    window.__latencies.push(performance.now() - t0);
    document.body.dataset.painted = String(window.__latencies.length);
  });
}

function requirementsChanged() {
  drawBand();
  const floor = Number($("bmax-floor").value) || 0;
  const zmin = Number($("zeta-min").value) || 0;
  Plotly.relayout("plot-bmax", { shapes: [...markers(), { type: "rect", xref: "paper", x0: 0, x1: 1, y0: 0, y1: floor,
    fillcolor: "rgba(207,34,46,0.08)", line: { width: 0 } }] });
  Plotly.relayout("plot-zeta", { shapes: [...markers(), { type: "line", xref: "paper", x0: 0, x1: 1, y0: zmin, y1: zmin,
    line: { color: "#cf222e", dash: "dot" } }] });
  Plotly.relayout("plot-lobes", { shapes: [{ type: "line", xref: "paper", x0: 0, x1: 1, y0: floor, y1: floor, line: { color: "#bf3989", dash: "dot" } }] });
  Plotly.relayout("plot-locus", { shapes: coneShapes(zmin) });
  update(idx);
}

function getState() {
  return { page: "design", rig_id: rigId, kd_Ns_per_m: S ? S.kd_Ns_per_m[idx] : null, kd_index: idx,
    zeta_min: Number($("zeta-min").value), b_max_floor: Number($("bmax-floor").value), notes: $("notes").value };
}
// The inputs at once (they show even when the sweep cannot load, e.g. with a read-only token);
// K_D and the requirement bands once the sweep is there.
function applyState(st) {
  if (typeof st.zeta_min === "number") $("zeta-min").value = String(st.zeta_min);
  if (typeof st.b_max_floor === "number") $("bmax-floor").value = String(st.b_max_floor);
  if (typeof st.notes === "string") $("notes").value = st.notes;
  if (!S) { pending = st; return; }
  requirementsChanged();
  if (typeof st.kd_Ns_per_m === "number") update(nearest(st.kd_Ns_per_m));
}

async function main() {
  setupSession({ getState, applyState });
  try {
    const rig = await api("GET", `/rigs/${rigId}`);
    $("rig-title").textContent = `${rig.name} (rig ${rig.id}, version ${rig.version}): ${rig.description || ""}`;
  } catch (e) { showError(e, `Loading rig ${rigId}`); $("sweep-status").textContent = ""; return; }
  try {
    S = await api("POST", `/rigs/${rigId}/design-sweep`, {});
  } catch (e) {
    $("sweep-status").textContent = "";
    for (const id of ["plot-locus", "plot-zeta", "plot-bmax", "plot-frf", "plot-lobes"]) plotError(id, e, "The K_D sweep");
    return;
  }
  const a = S.analysis;
  $("sweep-status").textContent = `${S.kd_Ns_per_m.length} K_D values from ${fmt(S.kd_Ns_per_m[0])} to ` +
    `${fmt(S.kd_Ns_per_m[S.kd_Ns_per_m.length - 1])} N s/m (${a.cached ? "read from the store" : `computed in ${fmt(a.duration_ms / 1000, 3)} s`}; ` +
    `poles checked against a direct eig to ${fmt(S.direct_check_max_rel_error, 2)}). b_max rises from ${fmt(S.b_max_base)} at the base ` +
    `K_D ${fmt(S.kd_base)} to ${fmt(S.b_max_at_opt)} at the optimal-damping K_D ${fmt(S.kd_opt)} (${fmt(S.b_max_max)} at ${fmt(S.kd_for_max_b_max)}) ${S.b_max_unit}.`;
  $("bmax-unit").textContent = S.b_max_unit; $("floor-unit").textContent = S.b_max_unit;
  // a default goal between the base design and the optimum: the band shows where it is met
  if (!Number($("bmax-floor").value)) $("bmax-floor").value = String(Number((1.5 * S.b_max_base).toPrecision(2)));
  const slider = $("kd-slider");
  slider.max = String(S.kd_Ns_per_m.length - 1);
  for (const id of ["kd-slider", "kd-input", "go-base", "go-opt", "go-bmax", "store-model"]) $(id).disabled = false;
  await drawStatic();
  let t0;
  slider.addEventListener("keydown", (e) => { t0 = e.timeStamp; });
  slider.addEventListener("pointerdown", (e) => { t0 = e.timeStamp; });
  slider.addEventListener("input", (e) => { update(Number(slider.value), t0 ?? e.timeStamp); t0 = undefined; });
  $("kd-input").addEventListener("change", () => {
    const v = Number($("kd-input").value);
    if (!Number.isFinite(v)) { showError(new Error("K_D must be a number (N s/m)"), "K_D"); return; }
    update(nearest(v));
  });
  $("go-base").addEventListener("click", () => update(S.kd_Ns_per_m.indexOf(S.kd_base)));
  $("go-opt").addEventListener("click", () => update(S.kd_Ns_per_m.indexOf(S.kd_opt)));
  $("go-bmax").addEventListener("click", () => update(S.kd_Ns_per_m.indexOf(S.kd_for_max_b_max)));
  $("zeta-min").addEventListener("change", requirementsChanged);
  $("bmax-floor").addEventListener("change", requirementsChanged);
  $("store-model").addEventListener("click", async () => {
    const kd = S.kd_Ns_per_m[idx];
    try {
      const r = await api("POST", `/rigs/${rigId}/design-model`, { kd_Ns_per_m: kd });
      $("stored-model").replaceChildren("Stored as ", el("a", { href: `/ui/models/${r.model_id}`, id: "stored-model-link",
        dataset: { modelId: String(r.model_id), kd: String(kd) } }, `model ${r.model_id} (${r.name})`));
    } catch (e) { showError(e, "Storing the closed loop"); }
  });
  window.hilstabDesign = { setIndex: (i) => update(i, performance.now()), get index() { return idx; }, get sweep() { return S; } };
  await update(S.kd_Ns_per_m.indexOf(S.kd_base));
  requirementsChanged();
  if (pending) { const st = pending; pending = null; applyState(st); }
  document.body.dataset.ready = "1";
}

main().catch((e) => showError(e, "The design page"));
