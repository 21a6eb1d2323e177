const KEY = "hrcd-token";
let token = sessionStorage.getItem(KEY);
const fromHash = new URLSearchParams(location.hash.slice(1)).get("token");
if (fromHash) { token = fromHash; sessionStorage.setItem(KEY, token); history.replaceState(null, "", "/"); }
if (!token) { token = prompt("Station token (printed by hrcd station, or in its token file):") || "";
  sessionStorage.setItem(KEY, token); }
const $ = (id) => document.getElementById(id);
async function api(path, body) {
  const opts = {headers: {"Authorization": "Bearer " + token}};
  if (body) { opts.method = "POST"; opts.headers["Content-Type"] = "application/json";
    opts.body = JSON.stringify(body); }
  const r = await fetch(path, opts);
  const data = await r.json().catch(() => ({}));
  if (r.status === 401) { sessionStorage.removeItem(KEY); $("error").textContent = "wrong token: reload the page"; }
  if (!r.ok) throw new Error(data.detail || r.statusText);
  return data;
}
let view = null;
async function post(ev) {
  try { await api("/api/events", ev); $("error").textContent = ""; refresh(); }
  catch (e) { $("error").textContent = e.message; }
}
function doing(state, role) { const a = state.active.find((x) => x.role === role); return a ? a.task : null; }
function draw(state, next) {
  view = {state, next};
  for (const role of ["human", "robot"]) {
    const now = doing(state, role);
    $(role + "-now").textContent = state.finished ? "finished" : (now ? "doing " + now : "free");
    const n = next[role];
    $(role + "-next").textContent = n.task ? (n.action === "start" ? "next: " + n.task + " (start now)"
      : "next: " + n.task + " (wait)") : "";
  }
  const h = next.human, hNow = doing(state, "human"), rNow = doing(state, "robot");
  $("human-start").style.display = h.action === "start" ? "" : "none";
  $("human-start").textContent = "Start " + (h.task || "");
  $("human-done").style.display = hNow ? "" : "none";
  $("human-done").textContent = "Done " + (hNow || "");
  $("robot-fail").style.display = rNow ? "" : "none";
  const blockable = rNow || (next.robot.task);
  $("robot-blocked").style.display = blockable && !state.finished ? "" : "none";
  $("next-pack").style.display = state.finished ? "" : "none";
  $("pack").textContent = state.pack;
  $("time").textContent = state.time;
  $("so-far").textContent = state.objective_so_far.toFixed(1);
  $("planned").textContent = state.plan ? state.plan.objective.toFixed(1) : state.objective_so_far.toFixed(1);
  $("first").textContent = state.first_plan_objective.toFixed(1);
  const g = $("gantt"); g.innerHTML = "";
  if (state.plan) {
    const t0 = state.time, span = Math.max(1, state.plan.makespan - t0);
    for (const e of state.plan.schedule) {
      const d = document.createElement("div");
      d.className = "bar " + e.role;
      d.style.left = (100 * (e.start - t0) / span) + "%";
      d.style.width = (100 * (e.end - e.start) / span) + "%";
      d.title = e.task + " " + e.start + "–" + e.end; d.textContent = e.task;
      g.appendChild(d);
    }
  }
  $("changes").innerHTML = "";
  for (const c of state.changes) { const li = document.createElement("li"); li.textContent = c; $("changes").appendChild(li); }
}
async function refresh() {
  try {
    const [state, human, robot] = await Promise.all([api("/api/state"),
      api("/api/next?role=human"), api("/api/next?role=robot")]);
    draw(state, {human, robot});
  } catch (e) { $("error").textContent = e.message; }
}
$("human-start").onclick = () => post({role: "human", task: view.next.human.task, event: "start"});
$("human-done").onclick = () => post({role: "human", task: doing(view.state, "human"), event: "done"});
$("robot-fail").onclick = () => post({role: "robot", task: doing(view.state, "robot"), event: "fail",
  screw: parseInt($("screw").value || "0", 10)});
$("robot-blocked").onclick = () => post({role: "human", event: "blocked",
  task: doing(view.state, "robot") || view.next.robot.task});
$("next-pack").onclick = async () => {
  try { await api("/api/packs", {}); $("error").textContent = ""; refresh(); }
  catch (e) { $("error").textContent = e.message; }
};
refresh(); setInterval(refresh, 1000);
