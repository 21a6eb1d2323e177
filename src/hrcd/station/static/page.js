const KEY = "hrcd-token";
let token = sessionStorage.getItem(KEY);
const fromHash = new URLSearchParams(location.hash.slice(1)).get("token");
if (fromHash) { token = fromHash; sessionStorage.setItem(KEY, token); history.replaceState(null, "", "/"); }
if (!token) { token = prompt("Station token (printed by hrcd station, or in its token file):") || "";
  sessionStorage.setItem(KEY, token); }
const $ = (id) => document.getElementById(id);
const TEAM = PAGE.team, TASKS = PAGE.tasks;
const HUMANS = TEAM.filter((a) => a.kind === "human");
const name = (id) => (TASKS[id] ? TASKS[id].name : id);
function clock(steps) {  // steps as minutes and seconds, from the product's step_seconds
  const s = Math.round(steps * PAGE.step);
  return s < 60 ? s + " s" : Math.floor(s / 60) + " min " + String(s % 60).padStart(2, "0") + " s";
}
function show(el, before, task, after) {  // "before <name> (id) after", the id in small print
  el.textContent = before;
  if (task) {
    el.append(name(task));
    const small = document.createElement("small"); small.textContent = " " + task; el.append(small);
  }
  if (after) el.append(after);
}
function todo(state, task) {  // what a human does with a task a robot failed on
  const f = state.faulty.find((x) => x.task === task);
  if (!f) return "";
  const screws = TASKS[task] && TASKS[task].screws;
  return screws ? " — verify, then remove the " + f.screws_left + " remaining screw" + (f.screws_left > 1 ? "s" : "")
    : " — verify, then finish it";
}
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
const who = (x) => x.agent || x.role;
function doing(state, id) { const a = state.active.find((x) => who(x) === id); return a ? a.task : null; }
function draw(state, next) {
  view = {state, next};
  for (const a of TEAM) {
    const now = doing(state, a.id), n = next[a.id];
    const tool = state.tools && state.tools[a.id] ? " [" + state.tools[a.id] + "]" : "";
    if (state.finished) show($(a.id + "-now"), "finished");
    else if (now) show($(a.id + "-now"), "doing ", now, tool);
    else show($(a.id + "-now"), "free" + tool);
    if (n.task) show($(a.id + "-next"), "next: ", n.task,
      (n.action === "start" ? " (start now)" : " (wait)") + (a.kind === "human" ? todo(state, n.task) : ""));
    else $(a.id + "-next").textContent = "";
    if (a.kind === "human") {
      $(a.id + "-start").style.display = n.action === "start" ? "" : "none";
      $(a.id + "-start").textContent = "Start " + (n.task ? name(n.task) : "");
      $(a.id + "-done").style.display = now ? "" : "none";
      $(a.id + "-done").textContent = "Done " + (now ? name(now) : "");
    } else {
      $(a.id + "-fail").style.display = now ? "" : "none";
      $(a.id + "-blocked").style.display = (now || n.task) && !state.finished ? "" : "none";
    }
  }
  $("next-pack").style.display = state.finished ? "" : "none";
  $("label-pack").style.display = state.version === 0 && !state.serial && !state.finished ? "" : "none";
  $("pack").textContent = state.pack;
  $("serial").textContent = state.serial ? "— serial " + state.serial : "";
  $("time").textContent = clock(state.time);
  const alerts = state.faulty.map((f) => "Robot failure: " + name(f.task) + " waits for a human ("
    + f.screws_left + (TASKS[f.task] && TASKS[f.task].screws ? " screws left)" : " unit left)"));
  if (state.blocked.length) alerts.push("No robot does " + state.blocked.map(name).join(", ") + " on this pack");
  $("alert").textContent = alerts.join(" · ");
  $("alert").style.display = alerts.length ? "block" : "none";
  $("so-far").textContent = state.objective_so_far.toFixed(1);
  $("planned").textContent = state.plan ? state.plan.objective.toFixed(1) : state.objective_so_far.toFixed(1);
  $("first").textContent = state.first_plan_objective.toFixed(1);
  const g = $("gantt"); g.innerHTML = "";
  g.style.height = (8 + 36 * TEAM.length) + "px";
  if (state.plan) {
    const t0 = state.time, span = Math.max(1, state.plan.makespan - t0);
    const lane = (id) => Math.max(0, TEAM.findIndex((a) => a.id === id));
    const bar = (cls, id, start, end, text) => {
      const d = document.createElement("div");
      d.className = "bar " + cls;
      d.style.top = (4 + 36 * lane(id)) + "px";
      d.style.left = (100 * (start - t0) / span) + "%";
      d.style.width = (100 * (end - start) / span) + "%";
      d.title = text + ": " + clock(start) + " – " + clock(end); d.textContent = text;
      g.appendChild(d);
    };
    for (const e of state.plan.schedule) bar(e.role, who(e), e.start, e.end, name(e.task));
    for (const c of state.plan.tool_changes || []) bar("change", c.agent, c.start, c.end, "→ " + c.tool);
  }
  $("changes").innerHTML = "";
  for (const c of state.changes) { const li = document.createElement("li"); li.textContent = c; $("changes").appendChild(li); }
  $("recent").innerHTML = "";
  for (const r of state.recent || []) {  // who sent each event: the credential's name
    const li = document.createElement("li"); li.className = "recent";
    show(li, clock(r.time) + " · " + r.agent + " " + r.event + " ", r.task, " — sent by " + (r.sender || "?"));
    $("recent").appendChild(li);
  }
}
async function refresh() {
  try {
    const [state, ...nexts] = await Promise.all([api("/api/state"),
      ...TEAM.map((a) => api("/api/next?agent=" + encodeURIComponent(a.id)))]);
    const next = {}; TEAM.forEach((a, i) => { next[a.id] = nexts[i]; });
    draw(state, next);
  } catch (e) { $("error").textContent = e.message; }
}
for (const a of TEAM) {
  if (a.kind === "human") {
    $(a.id + "-start").onclick = () => post({agent: a.id, task: view.next[a.id].task, event: "start"});
    $(a.id + "-done").onclick = () => post({agent: a.id, task: doing(view.state, a.id), event: "done"});
  } else {
    $(a.id + "-fail").onclick = () => post({agent: a.id, task: doing(view.state, a.id), event: "fail",
      screw: parseInt($(a.screw).value || "0", 10)});
    $(a.id + "-blocked").onclick = () => post({agent: HUMANS.length ? HUMANS[0].id : a.id, event: "blocked",
      task: doing(view.state, a.id) || view.next[a.id].task});
  }
}
async function pack() {
  const serial = $("serial-in").value.trim();
  try { await api("/api/packs", serial ? {serial} : {}); $("serial-in").value = "";
    $("error").textContent = ""; refresh(); }
  catch (e) { $("error").textContent = e.message; }
}
$("next-pack").onclick = pack;
$("label-pack").onclick = pack;
refresh(); setInterval(refresh, 1000);
