// The model page: pole table, Bode with overlays, Nyquist of the cutting channel with
// Re = min Re G and b_max, mode shapes along the beam for rig models.
import { api, boot, el, fmt, plot, plotError, setupSession, showError, table } from "./common.js";

const $ = (id) => document.getElementById(id);
const modelId = boot.model_id;
let M = null, W = null;
let overlays = [];   // [{kind: "model"|"measurement", id}]

function unwrap(ph) {
  const out = []; let prev = null;
  for (let p of ph) { if (prev !== null) { while (p - prev > 180) p -= 360; while (p - prev < -180) p += 360; } out.push(p); prev = p; }
  return out;
}

function omegaRange(poles) {
  const wn = poles.map((p) => p.omega_n_rad_s).filter((w) => w > 1e-6).sort((a, b) => a - b);
  if (!wn.length) return [0.1, 1000];
  return [Math.max(1e-3, wn[0] / 5), 3 * wn[Math.min(5, wn.length - 1)]];
}

async function frf(id, output, input, omega) {
  const r = await api("POST", `/models/${id}/frequency-response`, { omega_rad_s: omega, outputs: [output], inputs: [input] });
  return r.channels[0];
}

async function drawBode() {
  const out = $("bode-output").value, inp = $("bode-input").value;
  const traces = [], ptraces = [];
  try {
    const ch = await frf(modelId, out, inp, W);
    traces.push({ x: W, y: ch.magnitude, mode: "lines", name: M.name });
    ptraces.push({ x: W, y: unwrap(ch.phase_deg), mode: "lines", name: M.name });
  } catch (e) { plotError("plot-mag", e, "Frequency response"); return; }
  for (const o of overlays) {
    try {
      if (o.kind === "model") {
        const other = await api("GET", `/models/${o.id}`);
        const ch = await frf(o.id, out, inp, W);
        traces.push({ x: W, y: ch.magnitude, mode: "lines", name: `model ${o.id}: ${other.name}`, line: { dash: "dash" } });
        ptraces.push({ x: W, y: unwrap(ch.phase_deg), mode: "lines", name: `model ${o.id}`, line: { dash: "dash" } });
      } else {
        const m = await api("GET", `/measurements/${o.id}`);
        const ch = m.channels.find((c) => c.output === out && c.input === inp);
        if (!ch) { showError(new Error(`measurement ${o.id} has no channel ${out}/${inp}`), "Overlay"); continue; }
        if (JSON.stringify(m.units) !== JSON.stringify(M.units))
          showError(new Error(`measurement ${o.id} is in ${JSON.stringify(m.units)}, the model in ${JSON.stringify(M.units)}: magnitudes differ by the unit factor`), "Overlay units");
        if (ch.std) {
          traces.push({ x: m.omega_rad_s, y: ch.magnitude.map((v, i) => v + ch.std[i]), mode: "lines", line: { width: 0 }, showlegend: false, name: "noise +" });
          traces.push({ x: m.omega_rad_s, y: ch.magnitude.map((v, i) => Math.max(v - ch.std[i], v * 1e-3)), mode: "lines", fill: "tonexty",
            fillcolor: "rgba(191,57,137,0.15)", line: { width: 0 }, name: `noise band (± std)` });
        }
        traces.push({ x: m.omega_rad_s, y: ch.magnitude, mode: "markers", marker: { size: 4 }, name: `measurement ${o.id}: ${m.name}` });
        ptraces.push({ x: m.omega_rad_s, y: unwrap(ch.phase_deg), mode: "markers", marker: { size: 4 }, name: `measurement ${o.id}` });
      }
    } catch (e) { showError(e, `Overlay ${o.kind} ${o.id}`); }
  }
  const unit = `${M.units.length || "m"}/${M.units.force || "N"}`;
  await plot("plot-mag", traces, { title: { text: `|G| ${out}/${inp}` }, xaxis: { title: "ω (rad/s)", type: "log" }, yaxis: { title: `|G| (${unit})`, type: "log" } });
  await plot("plot-phase", ptraces, { title: { text: `phase ${out}/${inp}` }, xaxis: { title: "ω (rad/s)", type: "log" }, yaxis: { title: "phase (deg)" } });
}

async function drawNyquist() {
  const out = M.outputs.includes("y_t") ? "y_t" : $("bode-output").value;
  const inp = M.inputs.includes("w") ? "w" : $("bode-input").value;
  const [lo, hi] = [W[0], W[W.length - 1]];
  const dense = Array.from({ length: 1200 }, (_, i) => lo * (hi / lo) ** (i / 1199));
  let ch;
  try { ch = await frf(modelId, out, inp, dense); } catch (e) { plotError("plot-nyquist", e, "Nyquist"); return; }
  const traces = [{ x: ch.real, y: ch.imag, mode: "lines", name: `${out}/${inp}` }];
  const layout = { title: { text: `Nyquist ${out}/${inp}` }, xaxis: { title: "Re G" }, yaxis: { title: "Im G" }, shapes: [] };
  try {
    const s = await api("POST", `/models/${modelId}/stability`, { output: out, input: inp, envelope_points: 2 });
    layout.shapes.push({ type: "line", x0: s.min_real_part, x1: s.min_real_part, yref: "paper", y0: 0, y1: 1, line: { color: "#cf222e", dash: "dash" } });
    const b = $("bmax-line");
    b.replaceChildren(`min Re G = ${fmt(s.min_real_part)} at ${fmt(s.chatter_frequency_rad_s)} rad/s, so b_max = −1/(2 min Re G) = `,
      el("output", { id: "model-bmax", dataset: { value: String(s.b_max) } }, fmt(s.b_max, 6)), ` ${s.b_max_unit}`);
  } catch (e) { showError(e, "b_max", $("bmax-line")); }
  await plot("plot-nyquist", traces, layout);
}

async function drawModes() {
  if (!M.rig_id || M.source !== "fe") return;
  try {
    const [modes, rig] = await Promise.all([api("GET", `/rigs/${M.rig_id}/modes?count=4`), api("GET", `/rigs/${M.rig_id}`)]);
    $("modes-fig").hidden = false;
    const traces = modes.modes.map((m) => ({ x: m.positions_m, y: m.deflection, mode: "lines+markers", marker: { size: 3 },
      name: `mode ${m.index}: ${fmt(m.omega_n_rad_s, 4)} rad/s (${m.kind})` }));
    const shapes = [], annotations = []; let x = 0, last = null, start = 0; let k = 0;
    const segs = rig.document.segments;
    segs.forEach((s, i) => {
      if (s.part !== last && last !== null) {
        shapes.push({ type: "rect", x0: start, x1: x, yref: "paper", y0: 0, y1: 1, fillcolor: k % 2 ? "rgba(11,92,173,0.06)" : "rgba(26,127,55,0.06)", line: { width: 0 } });
        annotations.push({ x: (start + x) / 2, yref: "paper", y: 1.02, text: last, showarrow: false, font: { size: 9 } });
        start = x; k++;
      }
      last = s.part; x += s.length_m;
      if (i === segs.length - 1) {
        shapes.push({ type: "rect", x0: start, x1: x, yref: "paper", y0: 0, y1: 1, fillcolor: k % 2 ? "rgba(11,92,173,0.06)" : "rgba(26,127,55,0.06)", line: { width: 0 } });
        annotations.push({ x: (start + x) / 2, yref: "paper", y: 1.02, text: last, showarrow: false, font: { size: 9 } });
      }
    });
    await plot("plot-modes", traces, { title: { text: "Mode shapes along the beam (parts shaded)", y: 0.97 }, margin: { t: 60 },
      xaxis: { title: "position from the base (m)" }, yaxis: { title: "deflection (max |.| = 1)" }, shapes, annotations });
  } catch (e) { showError(e, "Mode shapes"); }
}

function getState() {
  return { page: "model", model_id: modelId, output: $("bode-output").value, input: $("bode-input").value, overlays };
}
let pendingState = null;
function applyState(st) {
  if (!M) { pendingState = st; return; }
  if (st.output && M.outputs.includes(st.output)) $("bode-output").value = st.output;
  if (st.input && M.inputs.includes(st.input)) $("bode-input").value = st.input;
  if (Array.isArray(st.overlays)) overlays = st.overlays.filter((o) => o && (o.kind === "model" || o.kind === "measurement") && Number.isInteger(o.id));
  drawBode();
}

async function main() {
  setupSession({ getState, applyState });
  try { M = await api("GET", `/models/${modelId}`); }
  catch (e) { showError(e, `Loading model ${modelId}`); $("model-title").textContent = ""; return; }
  $("model-title").textContent = `${M.name}: ${M.n_states} states, inputs ${M.inputs.join(", ")}, outputs ${M.outputs.join(", ")}, source ${M.source}. ${M.description || ""}`;
  $("model-links").replaceChildren(el("a", { href: `/ui/models/${modelId}/synthesize` }, "Synthesize a controller"),
    M.rig_id ? " · " : "", M.rig_id ? el("a", { href: `/ui/rigs/${M.rig_id}/design` }, `design page of rig ${M.rig_id}`) : "");
  for (const o of M.outputs) $("bode-output").append(el("option", { value: o }, o));
  for (const i of M.inputs) $("bode-input").append(el("option", { value: i }, i));
  if (M.outputs.includes("y_t")) $("bode-output").value = "y_t";
  if (M.inputs.includes("w")) $("bode-input").value = "w";
  try {
    const P = await api("GET", `/models/${modelId}/poles`);
    const shown = P.poles.filter((p) => p.imag >= 0).slice(0, 40);
    $("poles").replaceChildren(table([
      { label: "Re (1/s)", num: true, get: (p) => p.real }, { label: "Im (rad/s)", num: true, get: (p) => p.imag },
      { label: "ω_n (rad/s)", num: true, get: (p) => p.omega_n_rad_s }, { label: "ζ", num: true, get: (p) => p.zeta },
    ], shown, { id: "poles-table" }), el("p", { class: "hint" }, `${P.n_states} poles, ${P.stable ? "all stable" : "UNSTABLE"}; the lowest 40 of the upper half-plane listed.`));
    const [lo, hi] = omegaRange(P.poles);
    W = Array.from({ length: 600 }, (_, i) => lo * (hi / lo) ** (i / 599));
  } catch (e) { showError(e, "Poles"); W = Array.from({ length: 600 }, (_, i) => 0.1 * 1e4 ** (i / 599)); }
  try {
    const [models, meas] = await Promise.all([api("GET", "/models?limit=500"), api("GET", "/measurements?limit=500")]);
    for (const m of models.items) if (m.id !== modelId) $("overlay-model").append(el("option", { value: m.id }, `${m.id}: ${m.name}`));
    for (const m of meas.items) $("overlay-meas").append(el("option", { value: m.id }, `${m.id}: ${m.name}`));
  } catch (e) { showError(e, "Listing overlays"); }
  $("bode-output").addEventListener("change", drawBode);
  $("bode-input").addEventListener("change", drawBode);
  $("add-overlay").addEventListener("click", () => {
    if ($("overlay-model").value) overlays.push({ kind: "model", id: Number($("overlay-model").value) });
    if ($("overlay-meas").value) overlays.push({ kind: "measurement", id: Number($("overlay-meas").value) });
    drawBode();
  });
  $("clear-overlays").addEventListener("click", () => { overlays = []; drawBode(); });
  await drawBode();
  await Promise.all([drawNyquist(), drawModes()]);
  if (pendingState) { const st = pendingState; pendingState = null; applyState(st); }
  document.body.dataset.ready = "1";
}
main().catch((e) => showError(e, "The model page"));
