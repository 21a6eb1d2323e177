"""``hrcd report DIR``: one self-contained HTML page for a training run or a comparison.

Everything is inside the file: figures are PNGs embedded as ``data:`` URIs, the style sheet
is inline, there is no script and no external link, so the page opens offline, can be
mailed, and renders the same anywhere. Sections: the product and its precedence graph, the
exact optimum (CP-SAT), the learned plan(s) with their gap, the learning curves, the Table 7
analogue (comparisons), and the Table 8 analogue (manual-only vs HRC).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from hrcd.basics.files import write_atomic
from hrcd.basics.numbers import fmt_num
from hrcd.basics.recipes import DEFAULT_RECIPE
from hrcd.env.replay import replay, stall_report
from hrcd.planning.line import LINE_PLAN_FILE
from hrcd.planning.plan import Plan, at_optimum, gap, names_agents
from hrcd.planning.solve import solve
from hrcd.product import Product
from hrcd.report.graph import precedence_graph
from hrcd.report.line_page import line_report
from hrcd.report.manual import manual_vs_hrc
from hrcd.report.many import many_products_report
from hrcd.report.parts import card, esc, figure, page, png, table
from hrcd.report.plots import comparison_curves, frame_strip, gantt_chart, learning_curve
from hrcd.report.text import (
    plan_summary,
    product_rows,
    product_title,
    step_rows,
    team_size_rows,
    team_step_rows,
)
from hrcd.runs import RunDir, RunError, read_comparison
from hrcd.runs.convergence import TABLE7_HEADER, table7_cells
from hrcd.runs.rundir import POOL_FILE
from hrcd.runs.simulation_dir import (
    SIMULATION_FIGURE,
    SIMULATION_FILE,
    SWEEP_FIGURE,
    read_simulation,
    read_simulation_product,
    read_sweep,
)
from hrcd.runs.sweep_dir import (
    TRIALS_FILE,
    best_configurations,
    best_line,
    counted,
    failed_trials,
    read_sweep_dir,
    sweep_cells,
)

__all__ = ["ReportError", "write_report"]


class ReportError(ValueError):
    """The directory is neither a run (hrcd train) nor a comparison (hrcd compare)."""


def _plan_section(product: Product, plan: Plan, title: str, optimum: float | None) -> str:
    to_optimum = ""
    if optimum is not None:
        cls = "ok" if at_optimum(plan.objective, optimum) else "bad"
        g = gap(plan.objective, optimum)
        to_optimum = f' — <span class="{cls}">gap to J* {g:.2%}</span>'
    if plan.tool_changes is not None:  # a team plan: one column per agent
        header = ["step", "time (s)", *(a.id for a in product.team)]
        rows: list[list[str]] = team_step_rows(product, plan)
    else:
        header = ["step", "time (s)", "human", "robot"]
        rows = [
            [str(k), f"{fmt_num(s)}–{fmt_num(e)}", h, r]
            for k, s, e, h, r in step_rows(product, plan)
        ]
    return (
        f"<h3>{esc(title)}</h3><p>{esc(plan_summary(product, plan))}{to_optimum}</p>"
        + figure(lambda p: gantt_chart(product, plan, p, title=title), f"Gantt chart: {title}")
        + table(header, rows)
    )


def _rollout_section(run: RunDir, product: Product, title: str) -> str:
    """Frames of the run's greedy rollout (its result's) in the grid world, walking included,
    replayed from the joint actions the run stored (runs from before they were: none)."""
    rollout = run.read_rollout()
    if rollout is None:
        return ""
    if rollout.actions and len(rollout.actions[0]) != len(product.team):
        raise RunError(
            f"{run.rollout_path}: joint actions of {len(rollout.actions[0])} agents, the "
            f"product has {len(product.team)}"
        )
    frames: list[np.ndarray] = []
    replay(product, rollout.actions, max_steps=rollout.max_steps, frames=frames)
    return (
        f"<h3>{esc(title)}</h3><p>The greedy rollout in the grid world itself, walking "
        "included (the plan above is that rollout's task order, retimed without walking). "
        "Grey: pending; yellow: ready; orange: active; red: faulty; pale green: done. "
        "Humans are blue squares, robots green ones.</p>"
        + figure(lambda p: frame_strip(frames, p), f"rollout: {title}")
    )


def _product_section(product: Product, optimum: Plan) -> str:
    header, rows = product_rows(product)
    return (
        f"<h2>Product</h2><p>{esc(product_title(product))}; {product.mode} precedence; "
        f"time_cost {fmt_num(product.time_cost)} per step of {fmt_num(product.step_seconds)} s."
        f"</p>{table(header, rows)}"
        "<h3>Precedence graph</h3><p>Tasks by precedence level, each coloured by who does "
        "it in the exact optimum, with its time steps (hrcd graph draws the same).</p>"
        + figure(lambda p: precedence_graph(product, p, optimum), "precedence graph")
        + "<h2>Exact optimum (OR-Tools CP-SAT)</h2>"
        + _plan_section(product, optimum, "Optimal plan" if optimum.optimal else "Best plan", None)
    )


def _manual_section(product: Product, plans: Sequence[tuple[str, Plan]]) -> str:
    header, rows = manual_vs_hrc(product, plans)
    return (
        "<h2>Manual-only vs human-robot collaboration (Table 8 analogue)</h2>"
        "<p>Manual only: every task by the human in a precedence order. Screw tasks: the "
        "working time spent on tasks with screws. Human share: the human's busy time over "
        "both agents' busy time.</p>" + table(header, rows)
    )


def _optimum(run: RunDir, product: Product) -> Plan:
    """The stored CP-SAT optimum; directories from before it was stored solve again."""
    return run.read_optimum(product) or solve(product)


def _run_report(directory: Path) -> tuple[str, str]:
    run = RunDir(directory)
    product = run.read_product()
    result = run.read_result()
    optimum = _optimum(run, product)
    cfg = run.read_config()
    metrics = run.read_metrics()
    learned = run.read_plan(product)
    rollout = run.read_rollout()
    algo, seed = result["algo"], result["seed"]
    conv = result["converged_episode"]
    cards = [
        card(fmt_num(optimum.objective), "J* (CP-SAT)"),
        card(fmt_num(learned.objective) if learned else "unfinished", f"learned plan J ({algo})"),
        card("—" if result["gap"] is None else f"{result['gap']:.2%}", "gap to J*"),
        card("not reached" if conv is None else f"{conv:,}", "episodes to J* (and stayed)"),
        card(f"{result['episodes']:,}", "episodes trained"),
        card(f"{result['wall_seconds']:.0f} s", "training wall time"),
    ]
    title = f"{product.name} — {algo}, seed {seed}"
    body = f"<h1>{esc(title)}</h1><p class='sub'>hrcd training run {esc(directory)}</p>"
    body += '<div class="cards">' + "".join(cards) + "</div>"
    body += _product_section(product, optimum)
    when = result.get("best_episode")
    policy = "" if when is None else f"the best evaluated policy, episode {when:,}; "
    body += f"<h2>Learned plan ({policy}greedy rollout, retimed, walking removed)</h2>"
    if learned is not None:
        label = f"Learned plan ({algo}, seed {seed})"
        body += _plan_section(product, learned, label, optimum.objective)
        body += _rollout_section(run, product, "The learned policy in the grid world")
    else:
        body += "<p class='bad'>The greedy rollout did not finish within the step limit"
        if rollout is not None:
            why = stall_report(product, rollout.actions, rollout.max_steps)
            body += f": {esc(why)}"
        body += ".</p>"
    last = run.read_plan(product, last=True)
    # the run ended on a worse policy than its best: show the last one's plan too
    worse = last is None or (
        learned is not None and not at_optimum(last.objective, learned.objective)
    )
    if "last_gap" in result and learned is not None and worse:
        body += "<h2>The last policy's plan</h2>"
        if last is None:
            body += "<p class='bad'>The last policy's greedy rollout did not finish.</p>"
        else:
            label = "The last policy's plan (hrcd plan --last)"
            body += _plan_section(product, last, label, optimum.objective)
    if metrics:
        body += "<h2>Learning curve</h2>" + figure(
            lambda p: learning_curve(metrics, optimum.objective, p, title=title), "learning curve"
        )
    plans = [("HRC optimum", optimum)] + ([(f"learned ({algo})", learned)] if learned else [])
    body += _manual_section(product, plans)
    settings = [[k, json.dumps(v)] for k, v in cfg.items()]
    body += "<h2>Training configuration</h2>" + table(["setting", "value"], settings)
    return title, body


def _comparison_report(directory: Path) -> tuple[str, str]:
    comp = read_comparison(directory)
    product = comp.product
    optimum = comp.optimum_plan or solve(product)
    algos = ", ".join(str(r["algo"]) for r in comp.table)
    title = f"{product.name} — comparison of {algos}"
    seeds = max(int(r["seeds"]) for r in comp.table)
    body = f"<h1>{esc(title)}</h1><p class='sub'>hrcd comparison {esc(directory)}: "
    body += f"{seeds} seeds per algorithm; budget {esc(_budget(comp.budget))}</p>"
    cards = [card(fmt_num(optimum.objective), "J* (CP-SAT)")]
    for r in comp.table:
        cards.append(
            card(
                f"{round(float(r['success_rate']) * int(r['seeds']))}/{r['seeds']}",
                f"{r['algo']}: seeds that reached J*",
            )
        )
    body += '<div class="cards">' + "".join(cards) + "</div>"
    body += _product_section(product, optimum)
    body += "<h2>Convergence over seeds (Table 7 analogue)</h2>"
    body += "<p>Median [inter-quartile range] over seeds. Episodes, env steps and seconds: "
    body += "until the greedy plan reached J* and stayed there, over the seeds that did. "
    body += "Stability: mean |J_episode − J*| of the training episodes after that point; "
    body += "late deviation: the same over the last quarter of each run's episodes. "
    body += "Final gap: the greedy plan at the end, over all seeds.</p>"
    body += table(TABLE7_HEADER, table7_cells(comp.table))
    body += "<h2>Learning curves (Fig. 9 analogue)</h2>"
    body += figure(
        lambda p: comparison_curves(comp.metrics, comp.optimum, p, title=product.name), "curves"
    )
    per_seed = [
        [
            s.algo,
            s.seed,
            "yes" if s.converged else "no",
            "—" if math.isnan(s.episodes) else f"{s.episodes:,.0f}",
            "—" if math.isnan(s.seconds) else f"{s.seconds:.1f}",
            "—" if math.isnan(s.stability) else f"{s.stability:.2f}",
            "—" if math.isnan(s.late_deviation) else f"{s.late_deviation:.2f}",
            "unfinished" if math.isinf(s.final_objective) else fmt_num(s.final_objective),
            "—" if math.isinf(s.final_gap) else f"{s.final_gap:.2%}",
        ]
        for s in comp.summaries
    ]
    body += "<h3>Every run</h3>" + table(
        [
            "algo",
            "seed",
            "reached J*",
            "episodes",
            "seconds",
            "stability",
            "late deviation",
            "final J",
            "gap",
        ],
        per_seed,
    )
    body += "<h2>Learned plans</h2>"
    plans: list[tuple[str, Plan]] = [("HRC optimum", optimum)]
    for algo in comp.metrics:
        best = _best_final_plan(
            comp.run_dir, product, [s.seed for s in comp.summaries if s.algo == algo], algo
        )
        if best is None:
            body += f"<p class='bad'>{esc(algo)}: no seed's greedy rollout finished.</p>"
            continue
        seed, learned = best
        label = f"{algo}, seed {seed} (the best of its seeds' plans)"
        body += _plan_section(product, learned, label, optimum.objective)
        caption = f"{algo}, seed {seed} in the grid world"
        body += _rollout_section(comp.run_dir(algo, seed), product, caption)
        plans.append((f"learned ({algo})", learned))
    body += _manual_section(product, plans)
    return title, body


def _sweep_report(directory: Path) -> tuple[str, str]:
    data = read_sweep_dir(directory)
    products = list(dict.fromkeys(t.product for t in data.trials))
    title = f"Sweep — {counted(len(data.trials), 'trial')} over {counted(len(products), 'product')}"
    done = sum(1 for o in data.outcomes.values() if o.get("status") == "finished")
    body = f"<h1>{esc(title)}</h1><p class='sub'>hrcd sweep {esc(directory)} on Ray Tune: "
    b = data.budget
    per = f"{b.get('episodes') or 'the default'} episodes"
    if b.get("seconds") is not None:
        per += f" or {b['seconds']} s"
    body += (
        f"{counted(len(data.configs), 'configuration')}; {esc(per)} and {b.get('cpus_per_trial')} "
    )
    body += f"CPU per trial{', ASHA' if b.get('asha') else ''}</p>"
    nodes = {o.get("node_id") for o in data.outcomes.values() if o.get("node_id")}
    cards = [
        card(f"{done}/{len(data.trials)}", "trials that ran their whole budget"),
        card(str(len(nodes)), "Ray nodes that ran them"),
    ]
    body += '<div class="cards">' + "".join(cards) + "</div>"
    body += "<h2>Per product, configuration and algorithm (Table 7 columns)</h2>"
    body += "<p>Median [inter-quartile range] over seeds, as in a comparison. <i>done</i>: "
    body += "trials that ran their whole budget; ASHA stops the others early.</p>"
    header, rows = sweep_cells(data)
    body += table(header, rows)
    body += "<h3>Best configuration</h3><ul>"
    body += "".join(f"<li>{esc(best_line(b))}</li>" for b in best_configurations(data.table))
    body += "</ul>"
    failed = failed_trials(data)
    if failed:
        body += "<h3>Failed trials</h3>" + table(["trial", "error"], failed)
    body += "<h2>Learning curves per product (median and IQR over seeds)</h2>"
    for product in products:
        curves: dict[str, list[list[dict[str, float]]]] = {}
        for t in data.trials:
            if t.product == product and t.key in data.summaries:
                curves.setdefault(f"{t.config} {t.algo}", []).append(
                    data.run_dir(t.key).read_metrics()
                )
        body += figure(_curves(curves, data.optima[product], product), f"curves of {product}")
    return title, body


def _curves(
    curves: dict[str, list[list[dict[str, float]]]], optimum: float, title: str
) -> Callable[[Path], None]:
    return lambda path: comparison_curves(curves, optimum, path, title=title)


def _budget(budget: dict[str, object]) -> str:
    episodes = budget.get("episodes")
    text = f"{episodes} episodes" if episodes else "the default episodes"
    if budget.get("seconds") is not None:
        text += f" or {budget['seconds']} s, whichever ends first,"
    text = f"{text} per run; {budget.get('jobs')} parallel jobs"
    if budget.get("recipe") not in (None, DEFAULT_RECIPE):
        text += f"; recipe {budget['recipe']}"
    settings = budget.get("settings")
    if isinstance(settings, dict) and settings:
        text += "; " + ", ".join(f"{k}={json.dumps(v)}" for k, v in sorted(settings.items()))
    return text


def _best_final_plan(
    run_dir: Callable[[str, int], RunDir], product: Product, seeds: Sequence[int], algo: str
) -> tuple[int, Plan] | None:
    """The seed whose plan (its run's best evaluated policy's) is best, and that plan."""
    best: tuple[int, Plan] | None = None
    for seed in seeds:
        plan = run_dir(algo, seed).read_plan(product)
        if plan is None:
            continue
        if best is None or plan.objective < best[1].objective:
            best = (seed, plan)
    return best


REPORT_SOLVE_SECONDS = 60.0
"""CP-SAT's time limit for a simulated product's optimum in its report."""
TEAM_SIZE_SECONDS = 10.0
"""CP-SAT's time limit per team composition in a report (the table says what is proven)."""


def _simulated_product(product: Product) -> str:
    """A simulated product's own sections: the product, its exact optimum, manual-only
    against it (with its team), and for a team every smaller composition of it."""
    optimum = solve(product, REPORT_SOLVE_SECONDS)
    label = "HRC optimum, this team" if names_agents(product) else "HRC optimum"
    body = _product_section(product, optimum) + _manual_section(product, [(label, optimum)])
    if names_agents(product):
        from hrcd.planning.teamsizes import compare_teams

        header, rows = team_size_rows(product, compare_teams(product, TEAM_SIZE_SECONDS))
        body += (
            "<h2>Team sizes</h2><p>The exact optimum with every count of humans and robots up "
            "to this team's (hrcd solve --compare-teams): what a second robot is worth.</p>"
            + table(header, rows)
        )
    return body


def _uncertainty_section(directory: Path) -> str:
    """What ``hrcd simulate --out`` left in the directory: the table, the sweep, the
    histogram; empty if it holds no simulation."""
    sim = read_simulation(directory)
    if sim is None:
        return ""

    def num(x: float | None) -> str:
        return "—" if x is None else fmt_num(round(x, 2))

    rows = [
        [
            name,
            num(st["mean"]),
            num(st["ci95"]),
            num(st["p50"]),
            num(st["p95"]),
            num(st["makespan_mean"]),
            f"{100 * st['takeover_share']:.1f} %",
            f"{100 * st['finished_share']:.1f} %",
        ]
        for name, st in sim["strategies"].items()
    ]
    exact = sim.get("expected_optimum")
    body = (
        "<h2>Under uncertainty</h2>"
        f"<p>{int(sim['episodes']):,} episodes with the robot's failures × "
        f"{fmt_num(sim['fail_scale'])} (every strategy on the same draws, seed "
        f"{esc(sim.get('seed'))}). J* if nothing fails: "
        f"{fmt_num(sim['deterministic_objective'])}"
        + (f"; exact E[J]*: {exact:.2f}" if isinstance(exact, int | float) else "")
        + ". <i>static</i>: the deterministic optimum as planned, a faulty rest to the human "
        "first; <i>replan</i>: CP-SAT from the state after each failure; <i>optimal</i>: the "
        "exact expected-cost policy; <i>clairvoyant</i>: each draw solved knowing its failures "
        "(a lower bound).</p>"
        + table(
            ["strategy", "E[J]", "± 95 %", "p50", "p95", "makespan", "takeover share", "finished"],
            rows,
        )
    )
    if read_sweep(directory) is not None and (directory / SWEEP_FIGURE).exists():
        body += png(directory / SWEEP_FIGURE, "E[J] against the failure scale")
    if (directory / SIMULATION_FIGURE).exists():
        body += png(directory / SIMULATION_FIGURE, "histogram of J")
    return body


def write_report(directory: Path, out: Path | None = None) -> Path:
    """Write the report of a run, comparison or simulation directory; returns the HTML
    file's path."""
    if (directory / "compare.json").exists():
        title, body = _comparison_report(directory)
    elif (directory / TRIALS_FILE).exists():
        title, body = _sweep_report(directory)
    elif (directory / "result.json").exists():
        title, body = _run_report(directory)
    elif (directory / POOL_FILE).exists():
        title, body = many_products_report(directory)
    elif (directory / LINE_PLAN_FILE).exists():
        title, body = line_report(directory)
    elif (directory / SIMULATION_FILE).exists():
        sim = read_simulation(directory)
        title, body = f"Under uncertainty — {sim['product'] if sim else ''}", ""
        product = read_simulation_product(directory)
        if product is not None:
            body = _simulated_product(product)
    else:
        raise ReportError(
            f"{directory}: not a run (no result.json), run on many products (no "
            "products.json), comparison (no compare.json), sweep (no trials.json), "
            "simulation (no simulation.json) or line plan (no line_plan.json) directory"
        )
    body += _uncertainty_section(directory)
    path = out or directory / "report.html"
    write_atomic(path, page(title, body))
    return path
