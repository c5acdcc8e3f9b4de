"""The reproduction's PNG figures, drawn from results (and, for Fig. 6/8, the logged decisions).

Every PNG carries the lmsel version, the seed and the sizes in its text chunks."""

from __future__ import annotations

from pathlib import Path

from lmsel.evaluation.plots import plot_comparison, plot_grid, plot_projections
from lmsel.features import FEATURE_SETS
from lmsel.reproduce.pieces import decisions_of
from lmsel.reproduce.plan import (
    COMPRESSED_SCENARIO,
    FIG3_SCENARIO,
    FIG4_LETTERS,
    GRID_CELLS,
    POLICY_FEATURES,
    Plan,
    Sizes,
)
from lmsel.reproduce.store import Store


def _bars(groups: dict, labels) -> list:
    return [(label, groups[label]["mean_error"], tuple(groups[label]["ci95"])) for label in labels]


def _scenario(cell) -> str:
    return f"N = {cell[0]}, M = {cell[1]}"


def draw(plan: Plan, store: Store, results: dict, folder: Path, metadata: dict) -> list[str]:
    """Write every figure into ``folder``; returns their file names."""
    folder.mkdir(parents=True, exist_ok=True)
    sizes = plan.sizes
    paths = [_fig3(results, sizes, folder, metadata)]
    paths += [_fig4(results, task, sizes, folder, metadata) for task in plan.tasks]
    paths.append(_fig7(results, sizes, folder, metadata))
    paths += _projections(plan, store, sizes, folder)
    if "baselines" in results:
        paths.append(_baselines(results, sizes, folder, metadata))
    if "replacement" in results:
        paths.append(_replacement(results, sizes, folder, metadata))
    paths.append(_lab(results, folder, metadata))
    return [p.name for p in paths]


def _baselines(results: dict, sizes: Sizes, folder: Path, metadata: dict) -> Path:
    """baselines.png: per scenario, every policy of issue 15's comparison with its 95% CI."""
    panels = {
        label: _bars(r["policies"], r["policies"]) for label, r in results["baselines"].items()
    }
    return plot_comparison(
        panels,
        folder / "baselines.png",
        f"Strong baselines and the hindsight oracle: {sizes.runs} runs, "
        f"{sizes.test_episodes} test episodes",
        xlabel="mean error [m]; 95% CI over runs (learned) or episodes",
        metadata=metadata,
    )


def _replacement(results: dict, sizes: Sizes, folder: Path, metadata: dict) -> Path:
    """replacement.png: per scenario, accept-only against replacement, learned and fixed
    rules, with 95% CIs."""
    panels = {
        label: _bars(r["policies"], r["policies"])
        for label, r in results["replacement"]["scenarios"].items()
    }
    return plot_comparison(
        panels,
        folder / "replacement.png",
        f"Replacement (issue 17): {sizes.runs} runs, {sizes.test_episodes} test episodes",
        xlabel="mean error [m]; 95% CI over runs (learned) or episodes",
        metadata=metadata,
    )


def _fig3(results: dict, sizes: Sizes, folder: Path, metadata: dict) -> Path:
    """fig3.png: every policy's mean error with its 95% CI."""
    fig3 = results["fig3"]
    return plot_comparison(
        {f"single-goal, {_scenario(FIG3_SCENARIO)}": _bars(fig3, fig3)},
        folder / "fig3.png",
        f"Fig. 3: {sizes.runs} runs x {sizes.train_episodes} training episodes, "
        f"{sizes.test_episodes} test episodes",
        xlabel="mean final error [m]; 95% CI over runs (k-NN) or episodes (heuristics)",
        metadata=metadata,
    )


def _fig4(results: dict, task: str, sizes: Sizes, folder: Path, metadata: dict) -> Path:
    """fig4a.png (single-goal) or fig4b.png (round-trip): the (trained, tested) grid."""
    letter = FIG4_LETTERS[task]
    grid, equidistant = {}, {}
    for row in results["grid"][task].values():
        trained, tested = tuple(row["trained"]), tuple(row["tested"])
        grid[(trained, tested)] = (row["mean_error"], row["std"], row["significantly_better"])
        equidistant[tested] = row["equidistant"]
    error = "final error" if task == "single-goal" else "mean error along the trip"
    return plot_grid(
        grid,
        GRID_CELLS,
        GRID_CELLS,
        equidistant,
        folder / f"fig4{letter}.png",
        f"Fig. 4{letter}: {task}, 4-D k-NN, {error}; {sizes.runs} runs, "
        f"{sizes.grid_test_episodes} test episodes per run and scenario",
        metadata=metadata,
    )


def _fig7(results: dict, sizes: Sizes, folder: Path, metadata: dict) -> Path:
    """fig7.png: per task, the k-NN policy against its compression."""
    fig7 = {}
    for task, r in results["fig7"].items():
        fig7[f"{task}, {_scenario(COMPRESSED_SCENARIO)}"] = [
            ("k-NN (uncompressed)", r["knn"]["mean_error"], tuple(r["knn"]["ci95"])),
            ("network (19 parameters)", r["network"]["mean_error"], tuple(r["network"]["ci95"])),
        ]
    return plot_comparison(
        fig7,
        folder / "fig7.png",
        f"Fig. 7: compressed against uncompressed ({sizes.runs} runs, "
        f"{sizes.test_episodes} test episodes)",
        metadata=metadata,
    )


def _projections(plan: Plan, store: Store, sizes: Sizes, folder: Path) -> list[Path]:
    """fig6[-round-trip].png and fig8[-round-trip].png: run 0's logged decisions, before and
    after compression, projected on their features' pairs (dimensions 1-2 and 3-4)."""
    names = FEATURE_SETS[POLICY_FEATURES]
    paths = []
    for task, pieces in plan.projections.items():
        suffix = "" if task == "single-goal" else "-round-trip"
        for figure, kind, label, piece in (
            ("fig6", "compress", "k-NN policy (uncompressed)", pieces["knn"]),
            ("fig8", "decisions", "19-parameter network (compressed)", pieces["network"]),
        ):
            states, actions = decisions_of(store.read(kind, piece.key)["decisions.npz"])
            paths.append(
                plot_projections(
                    [(label, states, actions)],
                    names,
                    folder / f"{figure}{suffix}.png",
                    f"{'Fig. 6' if figure == 'fig6' else 'Fig. 8'}: {label}, {task}, run 0, "
                    f"{sizes.rollouts} rollouts",
                )
            )
    return paths


def _lab(results: dict, folder: Path, metadata: dict) -> Path:
    """lab.png: the paper's trials (run 0) and lmsel's check (every run), each beside
    equidistant."""
    trials, check = results["lab"]["trials"], results["lab"]["check"]
    return plot_comparison(
        {
            f"{trials['learned']['episodes']} trials (the paper's protocol, run 0)": [
                (
                    "k-NN, trained in simulation",
                    trials["learned"]["mean_error"],
                    tuple(trials["learned"]["ci95"]),
                ),
                (
                    "equidistant",
                    trials["equidistant"]["mean_error"],
                    tuple(trials["equidistant"]["ci95"]),
                ),
            ],
            f"check: {check['learned']['episodes']} episodes": [
                (
                    f"k-NN, {check['learned']['runs']} runs",
                    check["learned"]["mean_error"],
                    tuple(check["learned"]["ci95"]),
                ),
                (
                    "equidistant",
                    check["equidistant"]["mean_error"],
                    tuple(check["equidistant"]["ci95"]),
                ),
            ],
        },
        folder / "lab.png",
        "Sec. 6.2: lab scenario (2.5 m x 5 m, 0.1 rad/m bias)",
        xlabel="mean final error [m], 95% CI (over trials, runs or episodes)",
        metadata=metadata,
    )
