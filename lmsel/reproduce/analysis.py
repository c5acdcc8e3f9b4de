"""From stored pieces to every number of the reproduction, and a verdict per claim.

The tests are the paper's where it names them, and scipy.stats' throughout
(lmsel.evaluation.stats):

* a learned policy against a heuristic: one-sample t-test of the runs' mean errors against the
  heuristic's mean error on the same test episodes (Fig. 3, Fig. 4's dashed line);
* one learned policy against another: Welch's two-sample t-test of the runs' means;
* compressed against uncompressed: paired t-test over the runs (run r's network against run
  r's k-NN policy, on the same episodes);
* the lab's ten trials of each policy: Welch's two-sample t-test over trials, as the paper's
  "t-test" over ten trials each; the paired test over the shared worlds is reported beside it.

"Better" means significantly lower error at alpha = 0.05; "not different" means p >= 0.05.
"""

from __future__ import annotations

import io
import json

import numpy as np

from lmsel.compression.network import parameter_count
from lmsel.evaluation.stats import one_sample_test, paired_test, summarize, two_sample_test
from lmsel.features import FEATURE_SETS, PAPER_SETS
from lmsel.reproduce.pieces import decisions_of, load_episodes
from lmsel.reproduce.plan import (
    EVICTION_RULES,
    FIG4_LETTERS,
    GOAL_CAPACITY,
    GRID_CELLS,
    NETWORK,
    ORACLE,
    PLANNER,
    POLICY_FEATURES,
    REPLACING_KNN,
    STRONG_BASELINES,
    Plan,
    grid_label,
    knn_label,
)
from lmsel.reproduce.store import Store

ALPHA = 0.05
PAPER_LAB = {"learned": (0.50, 0.08), "equidistant": (0.66, 0.07)}  # mean +- std [m]


def _episodes(store: Store, blocks) -> dict[str, np.ndarray]:
    parts = [load_episodes(store.read("evaluate", b.key)["episodes.npz"]) for b in blocks]
    return {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}


def _group(store: Store, runs) -> dict:
    """A policy over its runs (``runs``: one list of blocks per run; a heuristic has one)."""
    episodes = [_episodes(store, blocks) for blocks in runs]
    errors = np.array([e["errors"] for e in episodes])
    run_means = errors.mean(axis=1)
    learned = len(runs) > 1
    summary = summarize(run_means if learned else errors[0])
    return {
        "runs": len(runs),
        "episodes": int(errors.shape[1]),
        "run_means": run_means.tolist(),
        "mean_error": summary.mean,
        "std": summary.std,
        "ci95": list(summary.ci95),
        "ci95_across": "runs" if learned else "episodes",
        "failures": int(sum((~e["success"]).sum() for e in episodes)),
        "mean_integrated": float(np.mean([e["integrated"].mean() for e in episodes])),
        **(
            {"mean_evicted": float(np.mean([e["evicted"].mean() for e in episodes]))}
            if all("evicted" in e for e in episodes)
            else {}
        ),
        "_errors": errors,
    }


def _public(group: dict) -> dict:
    return {k: v for k, v in group.items() if not k.startswith("_")}


def _row(claim_id, figure, statement, test, verdict, **detail) -> dict:
    return {
        "id": claim_id,
        "figure": figure,
        "claim": statement,
        **test.to_dict(),
        "verdict": "reproduced" if verdict else "not reproduced",
        **detail,
    }


def _better(test) -> bool:
    return test.p_value < ALPHA and test.mean_difference < 0


def analyse(plan: Plan, store: Store) -> dict:
    """Every number of the reproduction and the claims' verdicts, from the stored pieces.

    The result's sections in order: ``claims`` (in the order of the figures below), ``fig3``,
    ``grid``, ``fig7``, ``projections``, ``baselines`` (issue 15, when planned),
    ``replacement`` (issue 17, when planned), ``lab``."""
    claims: list[dict] = []
    results: dict = {"claims": claims}
    results["fig3"], fig3_claims = _fig3(plan, store)
    claims += fig3_claims
    results["grid"] = {}
    for task in plan.tasks:
        results["grid"][task] = _grid_rows(plan, store, task)
        claims += _grid_claims(task, results["grid"][task])
    results["fig7"], fig7_claims = _fig7(plan, store)
    claims += fig7_claims
    results["projections"] = _projections(plan, store)
    if plan.baselines:
        results["baselines"], baseline_claims = _baselines(plan, store)
        claims += baseline_claims
    if plan.replacement:
        results["replacement"], replacement_claims = _replacement(plan, store)
        claims += replacement_claims
    results["lab"], lab_claims = _lab(plan, store)
    claims += lab_claims
    return results


def _fig3(plan: Plan, store: Store) -> tuple[dict, list[dict]]:
    """Fig. 3: every policy's errors, and the claims: each k-NN policy against equidistant
    (the paper's 4-D policy first), 4-D against 2-D, 5-D against 4-D, 4-D against the
    information-gain baseline."""
    fig3 = {label: _group(store, runs) for label, runs in plan.fig3.items()}
    equidistant = fig3["equidistant"]["mean_error"]
    knn = {f: fig3[knn_label(f)] for f in PAPER_SETS}
    claims = []
    for f in (POLICY_FEATURES, *(f for f in PAPER_SETS if f != POLICY_FEATURES)):
        test = one_sample_test(knn[f]["run_means"], equidistant)
        claims.append(
            _row(
                f"fig3-{f}d-vs-equidistant",
                "Fig. 3",
                f"{f}-D k-NN is significantly better than equidistant",
                test,
                _better(test),
            )
        )
    c2 = two_sample_test(knn[4]["run_means"], knn[2]["run_means"])
    claims.append(
        _row(
            "fig3-4d-vs-2d",
            "Fig. 3",
            "4-D k-NN is significantly better than 2-D k-NN",
            c2,
            _better(c2),
        )
    )
    c3 = two_sample_test(knn[5]["run_means"], knn[4]["run_means"])
    claims.append(
        _row(
            "fig3-5d-vs-4d",
            "Fig. 3",
            "5-D k-NN is not different from 4-D k-NN (not even at alpha = 0.25)",
            c3,
            c3.p_value >= 0.25,
            significant_at_alpha_005=bool(c3.p_value < ALPHA),
        )
    )
    gain = one_sample_test(knn[4]["run_means"], fig3["information-gain"]["mean_error"])
    claims.append(
        _row(
            "fig3-4d-vs-information-gain",
            "Fig. 3 (lmsel's addition)",
            "4-D k-NN is significantly better than the information-gain baseline",
            gain,
            _better(gain),
        )
    )
    for name in (n for n in STRONG_BASELINES if n in fig3):
        first_block = plan.fig3[name][0][0]  # every block tunes alike: the same inputs
        fig3[name]["tuning"] = json.loads(store.read("evaluate", first_block.key)["tuning.json"])
        test = one_sample_test(knn[4]["run_means"], fig3[name]["mean_error"])
        claims.append(
            _row(
                f"fig3-4d-vs-{name}",
                "Fig. 3 (issue 15)",
                f"4-D k-NN is significantly better than the tuned {name} baseline",
                test,
                _better(test),
            )
        )
    return {label: _public(g) for label, g in fig3.items()}, claims


def _grid_rows(plan: Plan, store: Store, task: str) -> dict:
    """Fig. 4a/4b, one task: every (trained, tested) pair of cells against equidistant in
    the tested cell (one-sample t-test of the run means), by grid_label."""
    equidistant_of = {c: _group(store, [plan.grid_equidistant[task][c]]) for c in GRID_CELLS}
    rows = {}
    for trained in GRID_CELLS:
        for tested in GRID_CELLS:
            group = _group(store, plan.grid[task][(trained, tested)])
            heuristic = equidistant_of[tested]
            test = one_sample_test(group["run_means"], heuristic["mean_error"])
            rows[grid_label(trained, tested)] = {
                "trained": list(trained),
                "tested": list(tested),
                **_public(group),
                "equidistant": heuristic["mean_error"],
                "equidistant_ci95": heuristic["ci95"],
                "test": test.to_dict(),
                "significantly_better": _better(test),
            }
    return rows


def _grid_claims(task: str, rows: dict) -> list[dict]:
    """Fig. 4a/4b's claims over the cells of one task: in its own scenario, (single-goal)
    the N = 50, M = 5 policy everywhere, and every pair."""
    letter = FIG4_LETTERS[task]
    figure = f"Fig. 4{letter}"
    own = [rows[grid_label(c, c)] for c in GRID_CELLS]
    claims = [
        _count_row(
            f"fig4{letter}-own-scenario",
            figure,
            f"{task}: every policy is significantly better than equidistant in the scenario "
            "it was trained in",
            own,
        )
    ]
    if task == "single-goal":
        transfer = [rows[grid_label((50, 5), c)] for c in GRID_CELLS]
        claims.append(
            _count_row(
                "fig4a-n50-m5-everywhere",
                figure,
                "the policy trained at N = 50, M = 5 is significantly better than "
                "equidistant in all six test scenarios",
                transfer,
            )
        )
    everywhere = list(rows.values())
    claims.append(
        _count_row(
            f"fig4{letter}-generalisation",
            figure,
            f"{task}: policies generalise over N and M: significantly better than "
            "equidistant in every (training, test) pair (lmsel's strict reading of the "
            "paper's 'high degree of generalization')",
            everywhere,
        )
    )
    return claims


def _fig7(plan: Plan, store: Store) -> tuple[dict, list[dict]]:
    """Fig. 7, per task: the networks against their k-NN runs (paired over runs), the fits,
    and the claims: no loss, and (single-goal) the network better."""
    section, claims = {}, []
    for task in plan.fig7:
        knn_group = _group(store, plan.fig7[task]["knn"])
        network = _group(store, plan.fig7[task]["network"])
        test = paired_test(network["run_means"], knn_group["run_means"])
        worse = test.p_value < ALPHA and test.mean_difference > 0
        per_run = _per_run(network["_errors"], knn_group["_errors"])
        section[task] = {
            "knn": _public(knn_group),
            "network": _public(network),
            "paired_over_runs": {**test.to_dict(), "order": "network - k-NN"},
            "per_run": per_run,
            "fits": [_fit(store, c) for c in plan.compressions[task]],
        }
        lost = [r["run"] for r in per_run if r["verdict"] == "lost"]
        better = sum(r["verdict"] == "better" for r in per_run)
        worst = max(per_run, key=lambda r: r["minus_knn"])
        claims.append(
            _count_claim(
                f"fig7-{task}-every-run-not-worse",
                f"{task}: in every run the network is not worse than its k-NN beyond the "
                "run's 95% CI (issue 18)",
                f"paired over test episodes, per run ({len(lost)}/{len(per_run)} worse)",
                not lost,
                worst,
                runs_lost=lost,
            )
        )
        claims.append(
            _count_claim(
                f"fig7-{task}-most-runs-better",
                f"{task}: in at least 8 of 10 runs the network is better than its k-NN "
                "beyond the run's 95% CI (issue 18)",
                f"paired over test episodes, per run ({better}/{len(per_run)} better)",
                better >= 0.8 * len(per_run),
                worst,
                runs_better=better,
            )
        )
        claims.append(
            _row(
                f"fig7-{task}-no-loss",
                "Fig. 7",
                f"{task}: the compressed policy is not worse than the uncompressed one",
                test,
                not worse,
            )
        )
        if task == "single-goal":
            claims.append(
                _row(
                    "fig7-single-goal-compressed-better",
                    "Fig. 7",
                    "single-goal: the compressed policy is significantly better than the "
                    "uncompressed one",
                    test,
                    _better(test),
                )
            )
    return section, claims


def _projections(plan: Plan, store: Store) -> dict:
    """Fig. 6, 8: how many decisions were logged behind each projection, and how many
    accepted."""
    section = {}
    for task, pieces in plan.projections.items():
        _, knn_actions = decisions_of(store.read("compress", pieces["knn"].key)["decisions.npz"])
        _, net_actions = decisions_of(
            store.read("decisions", pieces["network"].key)["decisions.npz"]
        )
        section[task] = {
            "knn": {"decisions": int(knn_actions.size), "accept_share": _share(knn_actions)},
            "network": {"decisions": int(net_actions.size), "accept_share": _share(net_actions)},
        }
    return section


def baseline_label(scenario) -> str:
    """A (task, N, M) of the baselines' comparison as the results name it."""
    task, landmarks, capacity = scenario
    return f"{task}, N={landmarks}, M={capacity}"


FLOAT32 = 4  # bytes per number on a small robot (the firmware's float build)


def _robot_bytes(name: str, group: dict, runs, store: Store, landmarks: int) -> int | None:
    """Bytes a policy's decision needs on the robot beyond the filter's own state, as float32
    numbers; None where no robot holds it (the oracle knows the future, the planner simulates
    2K of them). The k-NN: every stored point with its return (the runs' mean); the network:
    its parameters; anticipatory: its dense (3(H+1))^2 information matrix at the tuned H;
    track-length: a count and a last step per identity (uint8 + uint16), none at k = 1."""
    if name == knn_label(POLICY_FEATURES):
        numbers = []
        for blocks in runs:
            arrays = store.read("train", blocks[0].inputs["policy"].key)["policy.npz"]
            with np.load(io.BytesIO(arrays), allow_pickle=False) as data:
                numbers.append(data["points"].size + data["returns"].size)
        return round(float(np.mean(numbers))) * FLOAT32
    chosen = group.get("tuning", {}).get("chosen", {})
    if name == NETWORK:
        return parameter_count(len(FEATURE_SETS[POLICY_FEATURES])) * FLOAT32
    if name == "anticipatory":
        return (3 * (chosen["horizon"] + 1)) ** 2 * FLOAT32
    if name == "track-length":
        return 0 if chosen["k"] == 1 else 3 * landmarks
    if name in (ORACLE, PLANNER):
        return None
    return 0  # M-first, equidistant, random, spread: what the filter's state already holds


def _baselines(plan: Plan, store: Store) -> tuple[dict, list[dict]]:
    """Issue 15, per scenario: every policy's error, the share of the gap between M-first
    and the oracle it closes, paired tests (over test episodes; a learned policy's error is
    its runs' mean per episode) of the k-NN and of the network against every other policy,
    and the claims: both learned policies significantly better than each strong baseline,
    and each closing at least 80% of the gap."""
    section, claims = {}, []
    learned = (knn_label(POLICY_FEATURES), NETWORK)
    for scenario, policies in plan.baselines.items():
        label = baseline_label(scenario)
        groups = {name: _group(store, runs) for name, runs in policies.items()}
        m_first, oracle = groups["m-first"]["mean_error"], groups[ORACLE]["mean_error"]
        for name in (*STRONG_BASELINES, *((PLANNER,) if PLANNER in policies else ())):
            first_block = policies[name][0][0]
            record = store.read("evaluate", first_block.key)["tuning.json"]
            groups[name]["tuning"] = json.loads(record)
        span = m_first - oracle
        for name, group in groups.items():
            group["gap_closed"] = (m_first - group["mean_error"]) / span if span > 0 else None
            group["robot_bytes"] = _robot_bytes(name, group, policies[name], store, scenario[1])
        per_episode = {name: g["_errors"].mean(axis=0) for name, g in groups.items()}
        tests = {
            mine: {
                other: paired_test(per_episode[mine], per_episode[other]).to_dict()
                for other in groups
                if other != mine
            }
            for mine in learned
        }
        section[label] = {
            "policies": {name: _public(g) for name, g in groups.items()},
            "paired": tests,
            "order": "learned - other, paired over test episodes",
        }
        if PLANNER in policies:  # against its own base (network run 0), not the runs' mean
            section[label]["planner_vs_base"] = paired_test(
                groups[PLANNER]["_errors"][0], groups[NETWORK]["_errors"][0]
            ).to_dict()
        slug = label.replace(", ", "-").replace("=", "").lower()
        for mine in learned:
            kind = "network" if mine == NETWORK else "knn"
            claims.append(
                _beats_each(
                    f"baselines-{slug}-{kind}-beats-strong",
                    "Baselines (issue 15)",
                    f"{label}: the {mine} is significantly better (paired) than "
                    f"{', '.join(STRONG_BASELINES)}",
                    "baseline",
                    {name: tests[mine][name] for name in STRONG_BASELINES},
                )
            )
            gap = groups[mine]["gap_closed"]
            claims.append(
                {
                    "id": f"baselines-{slug}-{kind}-gap",
                    "figure": "Baselines (issue 15)",
                    "claim": f"{label}: the {mine} closes at least 80% of the gap between "
                    "M-first and the hindsight oracle",
                    **tests[mine][ORACLE],  # its statistic: the paired test against the oracle
                    "test": "gap closed = (M-first - policy) / (M-first - oracle): "
                    + ("undefined" if gap is None else f"{gap:.1%}"),
                    "verdict": "reproduced" if gap is not None and gap >= 0.8 else "not reproduced",
                }
            )
    return section, claims


def _replacement(plan: Plan, store: Store) -> tuple[dict, list[dict]]:
    """Issue 17. ``scenarios``: per scenario, every policy's error (and evictions per
    episode), paired tests of the replacing k-NN against every other policy (a learned
    policy's error per episode is its runs' mean), the eviction rules' tuning, and at
    M = GOAL_CAPACITY the issue's goals as claims: at least 30% below the accept-only k-NN
    and significantly better than it, and significantly better than every eviction rule.
    ``grid``: Fig. 4's grid for the replacing k-NN (:func:`_replacement_grid`)."""
    scenarios, claims = {}, []
    for scenario, policies in plan.replacement.items():
        label = baseline_label(scenario)
        groups = {name: _group(store, runs) for name, runs in policies.items()}
        for name in EVICTION_RULES:
            record = store.read("evaluate", policies[name][0][0].key)["tuning.json"]
            groups[name]["tuning"] = json.loads(record)
        per_episode = {name: g["_errors"].mean(axis=0) for name, g in groups.items()}
        tests = {
            other: paired_test(per_episode[REPLACING_KNN], per_episode[other]).to_dict()
            for other in groups
            if other != REPLACING_KNN
        }
        scenarios[label] = {
            "policies": {name: _public(g) for name, g in groups.items()},
            "paired": {REPLACING_KNN: tests},
            "order": "replacing k-NN - other, paired over test episodes",
        }
        if scenario[2] != GOAL_CAPACITY:
            continue
        slug = label.replace(", ", "-").replace("=", "").lower()
        accept = knn_label(POLICY_FEATURES)
        test = tests[accept]
        reduction = 1.0 - groups[REPLACING_KNN]["mean_error"] / groups[accept]["mean_error"]
        claims.append(
            {
                "id": f"replacement-{slug}-below-accept-only",
                "figure": "Replacement (issue 17)",
                "claim": f"{label}: the replacing k-NN's mean error is at least 30% below the "
                "accept-only k-NN's, and significantly lower (paired)",
                **test,
                "test": f"paired t-test over test episodes; {reduction:.1%} below",
                "verdict": "reproduced"
                if reduction >= 0.3 and test["p_value"] < ALPHA and test["mean_difference"] < 0
                else "not reproduced",
            }
        )
        rules = EVICTION_RULES
        claims.append(
            _beats_each(
                f"replacement-{slug}-beats-rules",
                "Replacement (issue 17)",
                f"{label}: the replacing k-NN is significantly better (paired) than "
                f"{', '.join(rules)}",
                "rule",
                {name: tests[name] for name in rules},
            )
        )
    return {"scenarios": scenarios, "grid": _replacement_grid(plan, store)}, claims


def _beats_each(claim_id: str, figure: str, statement: str, what: str, tests: dict) -> dict:
    """A claim that one policy is significantly better (paired) than each of several: its
    statistic the weakest test's (largest p), its verdict whether every test is."""
    better = [n for n, t in tests.items() if t["p_value"] < ALPHA and t["mean_difference"] < 0]
    weakest_name, weakest = max(tests.items(), key=lambda row: row[1]["p_value"])
    return {
        "id": claim_id,
        "figure": figure,
        "claim": statement,
        "test": f"paired t-test per {what} ({len(better)}/{len(tests)} significant; "
        f"weakest: {weakest_name})",
        "statistic": weakest["statistic"],
        "p_value": weakest["p_value"],
        "mean_difference": weakest["mean_difference"],
        "verdict": "reproduced" if len(better) == len(tests) else "not reproduced",
    }


def _replacement_grid(plan: Plan, store: Store) -> dict:
    """Fig. 4's grid for the replacing k-NN, per task and (trained, tested) pair of cells:
    its error, the accept-only k-NN's of the same cells on the same episodes, and the paired
    test of the two (each policy's error per episode the mean over its runs)."""
    grid = {}
    for task, cells in plan.replacement_grid.items():
        grid[task] = {}
        for (trained, tested), runs in cells.items():
            replacing = _group(store, runs)
            accept = _group(store, plan.grid[task][(trained, tested)])
            test = paired_test(replacing["_errors"].mean(axis=0), accept["_errors"].mean(axis=0))
            grid[task][grid_label(trained, tested)] = {
                "trained": list(trained),
                "tested": list(tested),
                **_public(replacing),
                "accept_only": accept["mean_error"],
                "test": test.to_dict(),  # replacing - accept-only
                "significantly_better": _better(test),
            }
    return grid


def _lab(plan: Plan, store: Store) -> tuple[dict, list[dict]]:
    """Sec. 6.2: the paper's trials, then lmsel's check on more episodes."""
    trials, trials_claim = _lab_trials(plan, store)
    check, check_claim = _lab_check(plan, store)
    return {"trials": trials, "check": check}, [trials_claim, check_claim]


def _lab_trials(plan: Plan, store: Store) -> tuple[dict, dict]:
    """The lab's trials of run 0 and of equidistant: Welch's test over trials (the paper's
    t-test), the paired one beside it, and the paper's numbers."""
    learned = _group(store, [plan.lab_trials["learned"]])
    heuristic = _group(store, [plan.lab_trials["equidistant"]])
    trial_errors = learned["_errors"][0], heuristic["_errors"][0]
    welch = two_sample_test(*trial_errors)
    section = {
        "learned": _public(learned),
        "equidistant": _public(heuristic),
        "welch": welch.to_dict(),
        "paired": paired_test(*trial_errors).to_dict(),
        "paper": {k: {"mean": m, "std": s} for k, (m, s) in PAPER_LAB.items()},
    }
    claim = _row(
        "lab-trials",
        "Sec. 6.2",
        f"lab scenario, {learned['episodes']} trials each: the learned policy is "
        "significantly better than equidistant (paper: 0.50 +- 0.08 m against "
        "0.66 +- 0.07 m)",
        welch,
        _better(welch),
        learned_mean=learned["mean_error"],
        learned_std=learned["std"],
        equidistant_mean=heuristic["mean_error"],
        equidistant_std=heuristic["std"],
    )
    return section, claim


def _lab_check(plan: Plan, store: Store) -> tuple[dict, dict]:
    """Every run in the lab on more episodes against equidistant (one-sample t-test)."""
    check = _group(store, plan.lab_check["learned"])
    check_heuristic = _group(store, [plan.lab_check["equidistant"]])
    check_test = one_sample_test(check["run_means"], check_heuristic["mean_error"])
    section = {
        "learned": _public(check),
        "equidistant": _public(check_heuristic),
        "test": check_test.to_dict(),
    }
    claim = _row(
        "lab-check",
        "Sec. 6.2 (lmsel's check)",
        f"lab scenario, every run on {check['episodes']} episodes: the learned policy is "
        "significantly better than equidistant",
        check_test,
        _better(check_test),
    )
    return section, claim


def _share(actions: np.ndarray) -> float:
    return float(actions.mean()) if actions.size else float("nan")


def _per_run(network: np.ndarray, knn: np.ndarray) -> list[dict]:
    """Run r's network against run r's k-NN on the same test episodes: the mean difference
    with its 95% t-interval over episodes, and "lost" / "better" / "tie" by that interval."""
    rows = []
    for run, (ours, theirs) in enumerate(zip(network, knn, strict=True)):
        difference = summarize(ours - theirs)
        low, high = difference.ci95
        test = paired_test(ours, theirs)  # the verdict comes from the interval
        statistic, p_value = test.statistic, test.p_value
        rows.append(
            {
                "run": run,
                "knn": float(theirs.mean()),
                "network": float(ours.mean()),
                "minus_knn": difference.mean,
                "ci95": [low, high],
                "statistic": statistic,
                "p_value": p_value,
                "verdict": "lost" if low > 0 else "better" if high < 0 else "tie",
            }
        )
    return rows


def _count_claim(claim_id, statement, test, verdict: bool, worst: dict, **detail) -> dict:
    """A claim counted over runs; its statistic is the worst run's paired t-test."""
    return {
        "id": claim_id,
        "figure": "Fig. 7",
        "claim": statement,
        "test": test,
        "statistic": worst["statistic"],
        "p_value": worst["p_value"],
        "mean_difference": worst["minus_knn"],
        "worst_run": worst["run"],
        "verdict": "reproduced" if verdict else "not reproduced",
        **detail,
    }


def _fit(store: Store, piece) -> dict:
    record = json.loads(store.read("compress", piece.key)["compressed.json"])
    training = record["training"]
    fit = {
        "train_accuracy": training["train_accuracy"],
        "decisions": training["decisions"],
        "sklearn_agreement": training["cross_check"].get("agreement_with_ours"),
    }
    if "search" in training:  # compressions since issue 18
        search, guard = training["search"], training.get("guard")
        fit |= {
            "weighting": training["weighting"],
            "search_evaluations": search["evaluations"],
            "search_start_error": search["start_error"],
            "search_final_error": search["final_error"],
        }
        if guard:
            fit |= {
                "guard_knn": guard["knn_mean"],
                "guard_distilled": guard["distilled"]["mean"],
                "guard_searched": guard["searched"]["mean"],
                "guard_verdict": guard["searched"]["verdict"],
            }
    return fit


def _count_row(claim_id, figure, statement, rows) -> dict:
    """A claim over many cells: reproduced when every cell is significantly better; the
    weakest cell's test is the row's statistic."""
    significant = sum(r["significantly_better"] for r in rows)
    total = len(rows)
    weakest = max(rows, key=lambda r: r["test"]["p_value"])
    test = weakest["test"]
    return {
        "id": claim_id,
        "figure": figure,
        "claim": statement,
        "test": f"one-sample t-test per cell ({significant}/{total} cells significant)",
        "statistic": test["statistic"],
        "p_value": test["p_value"],
        "mean_difference": test["mean_difference"],
        "weakest_cell": grid_label(weakest["trained"], weakest["tested"]),
        "cells_significant": significant,
        "cells": total,
        "cells_not_significant": [
            grid_label(r["trained"], r["tested"]) for r in rows if not r["significantly_better"]
        ],
        "verdict": "reproduced" if significant == total else "not reproduced",
    }


# The sections a part of the reproduction can be analysed by alone (scripts/reproduce_section.py):
# name -> (plan, store) -> (section results, claims)
SECTIONS = {"fig7": _fig7, "baselines": _baselines, "replacement": _replacement}
