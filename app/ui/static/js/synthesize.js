// The synthesis page: method and bounds, a table of designs (b_max, norms, peak effort,
// verified), the closed-loop poles of each; every design is stored as a controller.
import { api, boot, el, fmt, plot, setupSession, showError, table } from "./common.js";

const $ = (id) => document.getElementById(id);
const modelId = boot.model_id;
const designs = [];
const list = (s) => s.split(/[,\s]+/).map((x) => x.trim()).filter(Boolean);
const num = (id) => ($(id).value === "" ? undefined : Number($(id).value));

function render() {
  $("designs").replaceChildren(table([
    { label: "Controller", get: (d) => d.controller_id }, { label: "Method", get: (d) => d.method },
    { label: "Verified", get: (d) => (d.verified ? "yes" : `no: ${d.reason}`) },
    { label: "b_max", num: true, get: (d) => d.metrics.b_max }, { label: "H∞", num: true, get: (d) => d.metrics.hinf },
    { label: "H2", num: true, get: (d) => d.metrics.h2 }, { label: "peak effort (u per w)", num: true, get: (d) => d.metrics.peak_control_per_cutting_force },
    { label: "tool ζ", num: true, get: (d) => d.metrics.tool_mode_zeta }, { label: "bound", num: true, get: (d) => d.bound },
  ], designs, { id: "designs-table" }));
  plot("plot-cl", designs.map((d) => ({ x: d.closed_loop_poles.map((p) => p[0]), y: d.closed_loop_poles.map((p) => p[1]),
    mode: "markers", name: `controller ${d.controller_id} (${d.method})`, marker: { symbol: "x", size: 8 } })),
  { title: { text: "Closed-loop poles of each design" }, xaxis: { title: "Re s (1/s)" }, yaxis: { title: "Im s (rad/s)" } });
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
    $("model-title").replaceChildren(el("a", { href: `/ui/models/${m.id}` }, m.name), `: ${m.n_states} states, inputs ${m.inputs.join(", ")}, outputs ${m.outputs.join(", ")}.`);
  } catch (e) { showError(e, `Loading model ${modelId}`); }
  $("syn-form").addEventListener("submit", run);
  document.body.dataset.ready = "1";
}
main().catch((e) => showError(e, "The synthesis page"));
