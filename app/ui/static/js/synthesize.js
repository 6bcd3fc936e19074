// The synthesis page: method and bounds, a table of designs (b_max, norms, peak effort,
// verified), the closed-loop poles of each; every design is stored as a controller.
import { api, boot, el, fmt, plot, setupSession, showError, table } from "./common.js";

const $ = (id) => document.getElementById(id);
const modelId = boot.model_id;
const designs = [];
let M = null;
const MAX_BODE_STATES = 80;

// G(jw) = C (jwI - A)^-1 B for one input column and output row, by complex Gaussian
// elimination with partial pivoting (small models only).
function solveFrf(A, b, c, d, omega) {
  const n = A.length;
  return omega.map((w) => {
    const re = A.map((row) => row.map((v) => -v)), im = A.map((row, i) => row.map((_, j) => (i === j ? w : 0)));
    const xr = b.slice(), xi = b.map(() => 0);
    for (let k = 0; k < n; k++) {
      let piv = k, best = -1;
      for (let i = k; i < n; i++) { const m = Math.hypot(re[i][k], im[i][k]); if (m > best) { best = m; piv = i; } }
      [re[k], re[piv]] = [re[piv], re[k]]; [im[k], im[piv]] = [im[piv], im[k]];
      [xr[k], xr[piv]] = [xr[piv], xr[k]]; [xi[k], xi[piv]] = [xi[piv], xi[k]];
      const pr = re[k][k], pi = im[k][k], den = pr * pr + pi * pi;
      for (let i = k + 1; i < n; i++) {
        const fr = (re[i][k] * pr + im[i][k] * pi) / den, fi = (im[i][k] * pr - re[i][k] * pi) / den;
        for (let j = k; j < n; j++) {
          re[i][j] -= fr * re[k][j] - fi * im[k][j]; im[i][j] -= fr * im[k][j] + fi * re[k][j];
        }
        xr[i] -= fr * xr[k] - fi * xi[k]; xi[i] -= fr * xi[k] + fi * xr[k];
      }
    }
    for (let k = n - 1; k >= 0; k--) {
      let sr = xr[k], si = xi[k];
      for (let j = k + 1; j < n; j++) { sr -= re[k][j] * xr[j] - im[k][j] * xi[j]; si -= re[k][j] * xi[j] + im[k][j] * xr[j]; }
      const pr = re[k][k], pi = im[k][k], den = pr * pr + pi * pi;
      xr[k] = (sr * pr + si * pi) / den; xi[k] = (si * pr - sr * pi) / den;
    }
    let gr = d, gi = 0;
    for (let k = 0; k < n; k++) { gr += c[k] * xr[k]; gi += c[k] * xi[k]; }
    return [gr, gi];
  });
}

// The closed loop of a static design u = K y (the synthesis convention), from the
// disturbance to the performance output.
function closedLoop(d) {
  const K = d.controller.K, yin = d.controller.inputs, uout = d.controller.outputs;
  const iu = uout.map((u) => M.inputs.indexOf(u)), iy = yin.map((y) => M.outputs.indexOf(y));
  if (!K || iu.includes(-1) || iy.includes(-1)) return null;
  const n = M.A.length, A = M.A.map((r) => r.slice());
  for (let a = 0; a < iu.length; a++) for (let b = 0; b < iy.length; b++) {
    if (M.D[iy[b]][iu[a]] !== 0) return null;  // a direct feedthrough y <- u is not drawn
    for (let i = 0; i < n; i++) for (let j = 0; j < n; j++) A[i][j] += M.B[i][iu[a]] * K[a][b] * M.C[iy[b]][j];
  }
  return A;
}

async function drawBode() {
  if (!designs.length || !M) return;
  const wIdx = M.inputs.indexOf("w") >= 0 ? M.inputs.indexOf("w") : 0;
  const oIdx = M.outputs.indexOf("y_t") >= 0 ? M.outputs.indexOf("y_t") : 0;
  const wn = designs.flatMap((d) => d.closed_loop_poles.map((p) => Math.hypot(p[0], p[1]))).filter((v) => v > 1e-6);
  const lo = Math.max(1e-2, Math.min(...wn) / 5), hi = Math.max(...wn) * 3;
  const omega = Array.from({ length: 300 }, (_, i) => lo * (hi / lo) ** (i / 299));
  const b = M.B.map((r) => r[wIdx]), c = M.C[oIdx], dd = M.D[oIdx][wIdx];
  const traces = [{ x: omega, y: solveFrf(M.A, b, c, dd, omega).map(([r, i]) => Math.hypot(r, i)), mode: "lines", name: "open loop (the model)", line: { color: "#afb8c1" } }];
  for (const d of designs) {
    const A = closedLoop(d);
    if (!A) continue;
    traces.push({ x: omega, y: solveFrf(A, b, c, dd, omega).map(([r, i]) => Math.hypot(r, i)), mode: "lines", name: `controller ${d.controller_id} (${d.method})` });
  }
  await plot("plot-bode", traces, { title: { text: `Closed-loop |G| ${M.outputs[oIdx]}/${M.inputs[wIdx]}` }, xaxis: { title: "ω (rad/s)", type: "log" }, yaxis: { title: "|G|", type: "log" } });
  document.body.dataset.bode = String(designs.length);
}
const list = (s) => s.split(/[,\s]+/).map((x) => x.trim()).filter(Boolean);
const num = (id) => ($(id).value === "" ? undefined : Number($(id).value));

function render() {
  $("designs").replaceChildren(table([
    { label: "Controller", get: (d) => d.controller_id }, { label: "Method", get: (d) => d.method },
    { label: "Verified", get: (d) => (d.verified ? "yes" : `no: ${d.reason}`) },
    { label: `b_max (${designs.length ? designs[0].metrics.b_max_unit : ""})`, num: true, get: (d) => d.metrics.b_max }, { label: "H∞", num: true, get: (d) => d.metrics.hinf },
    { label: "H2", num: true, get: (d) => d.metrics.h2 }, { label: "peak effort (u per w)", num: true, get: (d) => d.metrics.peak_control_per_cutting_force },
    { label: "tool ζ", num: true, get: (d) => d.metrics.tool_mode_zeta }, { label: "bound", num: true, get: (d) => d.bound },
  ], designs, { id: "designs-table" }));
  plot("plot-cl", designs.map((d) => ({ x: d.closed_loop_poles.map((p) => p[0]), y: d.closed_loop_poles.map((p) => p[1]),
    mode: "markers", name: `controller ${d.controller_id} (${d.method})`, marker: { symbol: "x", size: 8 } })),
  { title: { text: "Closed-loop poles of each design" }, xaxis: { title: "Re s (1/s)" }, yaxis: { title: "Im s (rad/s)" } });
  if (M && M.A.length <= MAX_BODE_STATES) drawBode();
  else $("bode-note").textContent = `The closed-loop Bode plot is drawn for models up to ${MAX_BODE_STATES} states (this one has ${M ? M.A.length : "?"}).`;
}

async function run(ev) {
  ev.preventDefault();
  const roles = { control: $("role-control").value.trim(), disturbance: list($("role-dist").value), performance: list($("role-perf").value) };
  if ($("role-meas").value.trim()) roles.measured = list($("role-meas").value);
  const constraints = {};
  if (num("c-damping") !== undefined) constraints.min_damping = num("c-damping");
  if (num("c-gain") !== undefined) constraints.max_control_gain = num("c-gain");
  if (num("c-hinf") !== undefined) constraints.max_control_hinf = num("c-hinf");
  $("run-syn").disabled = true; $("syn-status").textContent = "Solving the LMIs and verifying…";
  try {
    const r = await api("POST", `/models/${modelId}/synthesize`, { method: $("syn-method").value, roles, constraints });
    designs.push(r); render();
    $("syn-status").textContent = `Stored as controller ${r.controller_id} (${r.verified ? "verified" : "NOT verified"}).`;
  } catch (e) { $("syn-status").textContent = ""; showError(e, "Synthesis"); }
  finally { $("run-syn").disabled = false; }
}

async function main() {
  setupSession({
    getState: () => ({ page: "synthesize", model_id: modelId, method: $("syn-method").value, controller_ids: designs.map((d) => d.controller_id) }),
    applyState: async (st) => {
      if (st.method) $("syn-method").value = st.method;
      for (const id of st.controller_ids || []) {
        try { const c = await api("GET", `/controllers/${id}`); designs.push({ ...c.result, controller_id: c.id }); }
        catch (e) { showError(e, `Controller ${id}`); }
      }
      if (designs.length) render();
    },
  });
  try {
    const m = await api("GET", `/models/${modelId}`);
    M = m;
    $("model-title").replaceChildren(el("a", { href: `/ui/models/${m.id}` }, m.name), `: ${m.n_states} states, inputs ${m.inputs.join(", ")}, outputs ${m.outputs.join(", ")}.`);
  } catch (e) { showError(e, `Loading model ${modelId}`); }
  $("syn-form").addEventListener("submit", run);
  document.body.dataset.ready = "1";
}
main().catch((e) => showError(e, "The synthesis page"));
