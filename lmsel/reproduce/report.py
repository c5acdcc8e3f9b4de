"""report.md: one row per claim of the paper, the numbers behind each figure, and how the
result was made (config, seeds, version, sizes, wall times)."""

from __future__ import annotations

from lmsel.config import to_toml
from lmsel.reproduce.plan import FIG4_LETTERS, GRID_CELLS, grid_label

SEEDS = (
    "One root seed S. Training run r, episode i: SeedSequence(S, spawn_key=(TRAINING=1, r, i)); "
    "test episode i: (EVALUATION=0, 0, i), the same worlds and noise for every policy of a "
    "scenario; calibration rollouts (N_visible, R_prior, the information-gain threshold): "
    "(CALIBRATION=2, 0, i); compression and Fig. 6/8 rollouts of run r: (DECISION_LOG=3, r, i). "
    "Disjoint by construction."
)


def _p(p: float) -> str:
    return f"{p:.2g}" if p >= 1e-4 else f"{p:.1e}"


def _ci(group: dict) -> str:
    low, high = group["ci95"]
    return f"{group['mean_error']:.3f} [{low:.3f}, {high:.3f}]"


def render(record: dict, base, lab) -> str:
    """The report of ``record`` (what results.json holds); ``base``, ``lab``: the configs."""
    results, sizes = record["results"], record["sizes"]
    claims = results["claims"]
    reproduced = sum(c["verdict"] == "reproduced" for c in claims)
    lines = [
        f"# lmsel reproduce: the paper's experiments ({record['mode']})",
        "",
        f"lmsel {record['lmsel_version']} (code {record['code_fingerprint'][:12]}), seed "
        f"{record['seed']}, engine `{record['engine']}` ({record['scalar']}) for training, "
        "learned policies and heuristics (information gain runs on the numpy engine), backend: "
        f"{record['timing']['backend']}.",
        "",
        f"Written by: `{record['command']}` (the invocations that computed the pieces are "
        "under Time).",
        "",
        f"Sizes: {sizes['runs']} runs x {sizes['train_episodes']} training episodes per "
        f"policy; {sizes['test_episodes']} test episodes (Fig. 3, 7); "
        f"{sizes['grid_test_episodes']} per run and test scenario (Fig. 4); "
        f"{sizes['rollouts']} logged rollouts per compression (Fig. 6-8)"
        + (
            f", then CMA-ES {sizes['search_generations']} generations x 12 candidates x "
            f"{sizes['search_episodes']} decision-log episodes and a guard of "
            f"{sizes['guard_episodes']}"
            if "search_generations" in sizes
            else ""
        )
        + "; lab: "
        f"{sizes['lab_trials']} trials, then {sizes['lab_check_episodes']} episodes per run"
        + (
            ""
            if sizes.get("strong_baselines", True)
            else "; without Fig. 3's strong baselines (spread, track-length, anticipatory: "
            "their tuning takes minutes; the full run has them)"
        )
        + (
            ""
            if sizes.get("planner", True) or not sizes.get("strong_baselines", True)
            else "; without the online planner in issue 15's comparison (2 x 16 rollouts per "
            "decision; the full run has it)"
        )
        + (
            ""
            if sizes.get("replacement", True)
            else "; without issue 17's replacement comparison (--replacement adds it; its "
            "replacing k-NN learns on the numpy engine)"
        )
        + (
            "."
            if sizes.get("round_trip", True)
            else "; single-goal only: no Fig. 4b and no round-trip half of Fig. 7 "
            "(round-trip episodes are the dearest; the full run has them)."
        ),
        "",
        "## Claims",
        "",
        f"**{reproduced} of {len(claims)} reproduced.**",
        "",
        "| # | figure | claim | test | statistic | mean difference [m] | p | verdict |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for i, c in enumerate(claims, 1):
        verdict = "reproduced" if c["verdict"] == "reproduced" else "**not reproduced**"
        lines.append(
            f"| {i} | {c['figure']} | {c['claim']} | {c['test']} | {c['statistic']:+.2f} | "
            f"{c['mean_difference']:+.3f} | {_p(c['p_value'])} | {verdict} |"
        )
    failed = [c for c in claims if c["verdict"] != "reproduced"]
    if failed:
        lines += ["", "Not reproduced, plainly:", ""]
        for c in failed:
            lines.append(f"- {c['figure']}: {c['claim']}: {_why(c)}")
    lines += _fig3(results) + _grid(results, sizes) + _fig7(results) + _projections(results)
    lines += _baselines(results, record.get("section_worker_seconds", {}).get("baselines"))
    lines += _replacement(results, record.get("section_worker_seconds", {}).get("replacement"))
    lines += _lab(results) + _timing(record) + _config(base, lab)
    return "\n".join(lines) + "\n"


def _why(c: dict) -> str:
    if "worst_run" in c:
        return (
            f"{c['test']}; the worst is run {c['worst_run']} (network - k-NN "
            f"{c['mean_difference']:+.3f} m, p = {_p(c['p_value'])})."
        )
    if "cells" in c:
        return (
            f"{c['cells_significant']} of {c['cells']} cells are significantly better; not: "
            f"{', '.join(c['cells_not_significant'])}. The weakest is {c['weakest_cell']} "
            f"(difference {c['mean_difference']:+.3f} m, p = {_p(c['p_value'])})."
        )
    if c["id"] == "fig3-5d-vs-4d":
        return (
            f"p = {_p(c['p_value'])}: the difference ({c['mean_difference']:+.3f} m) is "
            "significant at alpha = 0.25"
            + (" and at 0.05." if c.get("significant_at_alpha_005") else ", not at 0.05.")
        )
    direction = "higher" if c["mean_difference"] > 0 else "lower"
    return (
        f"the error is {abs(c['mean_difference']):.3f} m {direction} "
        f"(t = {c['statistic']:+.2f}, p = {_p(c['p_value'])})."
    )


def _fig3(results: dict) -> list[str]:
    lines = [
        "",
        "## Fig. 3: single-goal, N = 50, M = 10",
        "",
        "![Fig. 3](figures/fig3.png)",
        "",
        "| policy | mean final error [m], 95% CI | CI across | failures |",
        "|---|---|---|---|",
    ]
    for label, g in results["fig3"].items():
        across = f"{g['runs']} runs" if g["ci95_across"] == "runs" else f"{g['episodes']} episodes"
        lines.append(f"| {label} | {_ci(g)} | {across} | {g['failures']} |")
    tuned = [(label, g["tuning"]) for label, g in results["fig3"].items() if "tuning" in g]
    if tuned:
        lines += ["", "Tuned on calibration episodes (never test episodes), lowest mean error:", ""]
        for label, t in tuned:
            chosen = ", ".join(f"{k} = {v:g}" for k, v in t["chosen"].items())
            lines.append(
                f"- {label}: {chosen} (of {len(t['grid'])} grid points, "
                f"{t['episodes']} calibration episodes each)"
            )
    return lines


def _grid(results: dict, sizes: dict) -> list[str]:
    cells = GRID_CELLS
    lines = []
    for task in results["grid"]:
        letter, rows = FIG4_LETTERS[task], results["grid"][task]
        lines += [
            "",
            f"## Fig. 4{letter}: generalisation, {task}, 4-D k-NN",
            "",
            f"![Fig. 4{letter}](figures/fig4{letter}.png)",
            "",
            "Mean error over runs +- std; `*`: significantly better than equidistant "
            "(one-sample t-test of the run means, alpha = 0.05).",
            "",
        ]
        lines += _grid_table(rows, lambda r: f"{r['mean_error']:.3f} +- {r['std']:.3f}")
        # every row tested in a cell holds that cell's equidistant error: the first one's
        equidistant = [rows[grid_label(cells[0], tested)]["equidistant"] for tested in cells]
        lines.append("| equidistant | " + " | ".join(f"{e:.3f}" for e in equidistant) + " |")
    return lines


def _fig7(results: dict) -> list[str]:
    lines = [
        "",
        "## Fig. 7: compressed against uncompressed, N = 50, M = 5",
        "",
        "![Fig. 7](figures/fig7.png)",
        "",
        "| task | k-NN [m], 95% CI over runs | network [m] | network - k-NN | paired t | p |",
        "|---|---|---|---|---|---|",
    ]
    for task, r in results["fig7"].items():
        t = r["paired_over_runs"]
        lines.append(
            f"| {task} | {_ci(r['knn'])} | {_ci(r['network'])} | {t['mean_difference']:+.3f} | "
            f"{t['statistic']:+.2f} | {_p(t['p_value'])} |"
        )
    lines += [
        "",
        "Per run, on the same test episodes (95% CI of network - k-NN over episodes; lost / "
        "better: beyond it), with the compression's own decision-log measurements: the "
        "search's mean error from the distilled start to its end, and the guard's verdict.",
        "",
        "| task | run | k-NN [m] | network [m] | network - k-NN, 95% CI | verdict | "
        "search (decision-log) [m] | guard |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for task, r in results["fig7"].items():
        for row, fit in zip(r.get("per_run", []), r["fits"], strict=False):
            low, high = row["ci95"]
            search = (
                f"{fit['search_start_error']:.3f} -> {fit['search_final_error']:.3f}"
                if "search_start_error" in fit
                else "-"
            )
            lines.append(
                f"| {task} | {row['run']} | {row['knn']:.3f} | {row['network']:.3f} | "
                f"{row['minus_knn']:+.3f} [{low:.3f}, {high:.3f}] | {row['verdict']} | "
                f"{search} | {fit.get('guard_verdict', '-')} |"
            )
    lines += ["", "Network fits to the logged k-NN decisions (per run):", ""]
    for task, r in results["fig7"].items():
        accuracy = ", ".join(f"{f['train_accuracy']:.3f}" for f in r["fits"])
        lines.append(f"- {task}: accuracy {accuracy}")
    return lines


def _baselines(results: dict, own: dict | None) -> list[str]:
    """Issue 15's comparison, one table per scenario, and what its own pieces cost."""
    if "baselines" not in results:
        return []
    lines = [
        "",
        "## Against the strong baselines and the hindsight oracle (issue 15)",
        "",
        "![Baselines](figures/baselines.png)",
        "",
        "The oracle is the fortified hindsight rollout over k-NN run 0 (it reruns each test "
        "episode on its own seed: a ceiling, not a competitor). Gap closed: (M-first - "
        "policy) / (M-first - oracle). Paired t-tests over the test episodes, learned - other "
        "(a learned policy's error per episode is its runs' mean). The planner, where "
        "present, is the online Monte-Carlo planner over network run 0: per decision, 16 "
        "futures drawn from the robot's belief, each finished on the c engine with accept and "
        "with reject, the better mean return taken (lmsel.native.planner). Memory on the "
        "robot: what the decision needs beyond the filter's state, in float32 (the k-NN's "
        "points and returns, the network's parameters, anticipatory's information matrix at "
        "its tuned horizon); the compute per decision is a benchmark, not part of a "
        "reproduction: benchmarks/bench_selector.py, in the README.",
    ]
    lines += _own_cost(own)
    for label, r in results["baselines"].items():
        knn, network = r["paired"]
        lines += [
            "",
            f"### {label}",
            "",
            f"| policy | mean error [m], 95% CI | CI across | gap closed | {knn} - policy, p | "
            f"{network} - policy, p | memory on the robot |",
            "|---|---|---|---|---|---|---|",
        ]
        for name, g in r["policies"].items():
            gap = "-" if g["gap_closed"] is None else f"{g['gap_closed']:.1%}"
            tests = [
                "-" if name not in r["paired"][mine] else _difference(r["paired"][mine][name])
                for mine in (knn, network)
            ]
            memory = _bytes(g.get("robot_bytes"))
            lines.append(
                f"| {name} | {_ci(g)} | {_across(g)} | {gap} | {tests[0]} | {tests[1]} | {memory} |"
            )
        if "planner_vs_base" in r:
            lines += [
                "",
                "The planner against its own base, network run 0 (paired, planner - base): "
                f"{_difference(r['planner_vs_base'])}.",
            ]
        lines += _tuned(r["policies"])
    return lines


def _bytes(count: int | None) -> str:
    """A decision's memory on the robot, as the table gives it."""
    if count is None:
        return "no robot's"
    return "none" if count == 0 else f"{count:,} B"


def _across(group: dict) -> str:
    """What a policy's CI is across: its runs (learned) or its episodes."""
    if group["ci95_across"] == "runs":
        return f"{group['runs']} runs"
    return f"{group['episodes']} ep."


def _tuned(policies: dict) -> list[str]:
    """The line naming what calibration chose for the tuned policies of a table."""
    tuned = [(n, g["tuning"]) for n, g in policies.items() if "tuning" in g]
    if not tuned:
        return []
    chosen = "; ".join(
        f"{n}: " + ", ".join(f"{k} = {v:g}" for k, v in t["chosen"].items()) for n, t in tuned
    )
    return ["", f"Tuned on calibration episodes: {chosen}."]


def _own_cost(own: dict | None) -> list[str]:
    """What a section added after the paper's costs by itself, as stored."""
    if not own:
        return []
    return [
        "",
        f"This section's own pieces (those no other section needs): {own['pieces']}, "
        f"{own['worker_seconds']:.0f} worker-seconds as stored.",
    ]


def _replacement(results: dict, own: dict | None) -> list[str]:
    """Issue 17's comparison, one table per scenario, and what its own pieces cost."""
    if "replacement" not in results:
        return []
    lines = [
        "",
        "## Replacement (issue 17)",
        "",
        "![Replacement](figures/replacement.png)",
        "",
        "In a full filter (while selection is allowed) the replacing k-NN decides whether to "
        "forget the landmark farthest behind for the new one (trained with --replacement "
        "behind, on the numpy engine); the rules evict-oldest, evict-behind and evict-quality "
        "are M-first while a slot is free and a tuned eviction rule after. Paired t-tests over "
        "the test episodes, replacing k-NN - other (a learned policy's error per episode is "
        "its runs' mean). The issue's goals are claims at M = 5; M = 10 is reported beside.",
        *_own_cost(own),
    ]
    for label, r in results["replacement"]["scenarios"].items():
        (mine,) = r["paired"]
        lines += [
            "",
            f"### {label}",
            "",
            f"| policy | mean error [m], 95% CI | CI across | evicted per episode | "
            f"{mine} - policy, p |",
            "|---|---|---|---|---|",
        ]
        for name, g in r["policies"].items():
            evicted = f"{g['mean_evicted']:.2f}" if "mean_evicted" in g else "-"
            test = "-" if name not in r["paired"][mine] else _difference(r["paired"][mine][name])
            lines.append(f"| {name} | {_ci(g)} | {_across(g)} | {evicted} | {test} |")
        lines += _tuned(r["policies"])
    return lines + _replacement_grid(results["replacement"]["grid"])


def _replacement_grid(grid: dict) -> list[str]:
    """Fig. 4's grid for the replacing k-NN: per task, its error against the accept-only
    k-NN's in every (trained, tested) pair."""
    lines = []
    for task, rows in grid.items():
        lines += [
            "",
            f"### Generalisation, {task}: replacing k-NN (accept-only k-NN)",
            "",
            "Mean error over runs, the accept-only 4-D k-NN of the same cells in brackets, on "
            "Fig. 4's test episodes; `*`: the replacing policy significantly better (paired "
            "over episodes, alpha = 0.05).",
            "",
        ]
        lines += _grid_table(rows, lambda r: f"{r['mean_error']:.3f}", " ({accept_only:.3f})")
    return lines


def _grid_table(rows: dict, entry, suffix: str = "") -> list[str]:
    """A Fig. 4 table: trained cells down, tested cells across; each cell ``entry(row)``, a
    ``*`` when significantly better, then ``suffix`` formatted with the row."""
    cells = GRID_CELLS
    lines = [
        "| trained in \\ tested in | " + " | ".join(f"N={n}, M={m}" for n, m in cells) + " |",
        "|---" * (len(cells) + 1) + "|",
    ]
    for trained in cells:
        entries = []
        for tested in cells:
            r = rows[grid_label(trained, tested)]
            star = "*" if r["significantly_better"] else ""
            entries.append(entry(r) + star + suffix.format(**r))
        lines.append(f"| N={trained[0]}, M={trained[1]} | " + " | ".join(entries) + " |")
    return lines


def _difference(test: dict) -> str:
    return f"{test['mean_difference']:+.3f} ({_p(test['p_value'])})"


def _projections(results: dict) -> list[str]:
    lines = [
        "",
        "## Fig. 6 and Fig. 8: the policies, projected",
        "",
        "Logged decisions of run 0 (N = 50, M = 5), on dimensions 1-2 (d_est, m) and 3-4 "
        "(phi, d_l), normalised.",
        "",
    ]
    for task, r in results["projections"].items():
        suffix = "" if task == "single-goal" else "-round-trip"
        lines += [
            f"- {task}: k-NN {r['knn']['decisions']} decisions, "
            f"{r['knn']['accept_share']:.1%} accepted; network {r['network']['decisions']} "
            f"decisions, {r['network']['accept_share']:.1%} accepted.",
            "",
            f"![Fig. 6, {task}](figures/fig6{suffix}.png)",
            f"![Fig. 8, {task}](figures/fig8{suffix}.png)",
            "",
        ]
    return lines


def _lab(results: dict) -> list[str]:
    lab = results["lab"]
    t, c = lab["trials"], lab["check"]
    learned, heuristic = t["learned"], t["equidistant"]
    return [
        "",
        "## Sec. 6.2: the lab scenario",
        "",
        "A 2.5 m x 5 m area, 20 ceiling markers seen within 1.5 m, a rotational bias of "
        "0.1 rad/m (lmsel/data/lab.toml); the single-goal N = 50, M = 5 policy trained in "
        "the standard simulation, tested with M = 5.",
        "",
        "![lab](figures/lab.png)",
        "",
        "| | learned [m], mean +- std | equidistant [m] | test | p |",
        "|---|---|---|---|---|",
        "| paper (real robot, 10 trials each) | 0.50 +- 0.08 | 0.66 +- 0.07 | t-test | < 0.05 |",
        f"| lmsel, {learned['episodes']} trials each (run 0) | {learned['mean_error']:.3f} +- "
        f"{learned['std']:.3f} | {heuristic['mean_error']:.3f} +- {heuristic['std']:.3f} | "
        f"Welch t = {t['welch']['statistic']:+.2f} (paired t = {t['paired']['statistic']:+.2f})"
        f" | {_p(t['welch']['p_value'])} (paired {_p(t['paired']['p_value'])}) |",
        f"| lmsel, {c['learned']['runs']} runs x {c['learned']['episodes']} episodes | "
        f"{_ci(c['learned'])} (95% CI over runs) | {_ci(c['equidistant'])} | one-sample t = "
        f"{c['test']['statistic']:+.2f} | {_p(c['test']['p_value'])} |",
        "",
        "The paper's numbers are from its real robot; these are from a simulation of its "
        "setting, so only the comparison, not the metres, is the claim.",
    ]


def _timing(record: dict) -> list[str]:
    timing = record["timing"]
    lines = [
        "",
        "## Time",
        "",
        f"This invocation: {timing['wall_seconds']:.0f} s wall on {timing['backend']}. "
        "Worker seconds are summed over pieces (the work); wall span runs from the first "
        "piece of a phase started to its last finished (phases overlap). Stored: the worker "
        "seconds of every piece as it was computed, by whichever invocation.",
        "",
        "| phase | computed now | found in store | worker s (now) | wall span s (now) | "
        "worker s (stored) |",
        "|---|---|---|---|---|---|",
    ]
    for phase, p in timing["phases"].items():
        stored = record["stored_worker_seconds"].get(phase, 0.0)
        lines.append(
            f"| {phase} | {p['computed']} | {p['cached']} | {p['worker_seconds']:.0f} | "
            f"{p['wall_span_seconds']:.0f} | {stored:.0f} |"
        )
    lines.append(f"| analysis, figures, report | | | | {record['report_seconds']:.0f} | |")
    working = [h for h in record["invocations"] if any(p["computed"] for p in h["phases"].values())]
    if working:
        lines += [
            "",
            "Invocations that computed pieces (runs.jsonl): pieces computed and worker seconds",
            "per phase.",
            "",
            "| finished (UTC) | command | backend | wall s | training | compression | "
            "evaluation | calibration |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for h in working:
            cells = []
            for phase in ("training", "compression", "evaluation", "calibration"):
                p = h["phases"].get(phase, {"computed": 0, "worker_seconds": 0.0})
                cells.append(f"{p['computed']}, {p['worker_seconds']:.0f} s")
            lines.append(
                f"| {h['finished']} | `{h['command']}` | {h['backend']} | "
                f"{h['wall_seconds']:.0f} | " + " | ".join(cells) + " |"
            )
    return lines


def _config(base, lab) -> list[str]:
    return [
        "",
        "## Config and seeds",
        "",
        SEEDS,
        "",
        "Every scenario is this base config with N, M and the task set per experiment:",
        "",
        "```toml",
        to_toml(base).rstrip(),
        "```",
        "",
        "The lab scenario:",
        "",
        "```toml",
        to_toml(lab).rstrip(),
        "```",
    ]
