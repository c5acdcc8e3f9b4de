"""The reproduction's PNG figures, drawn from results (and, for Fig. 6/8, the logged decisions).

Every PNG carries the lmsel version, the seed and the sizes in its text chunks."""

from __future__ import annotations

from pathlib import Path

from lmsel.evaluation.plots import plot_comparison, plot_grid, plot_projections
from lmsel.features import FEATURE_SETS
from lmsel.reproduce.pieces import decisions_of
from lmsel.reproduce.plan import GRID_CAPACITIES, GRID_LANDMARKS, Plan
from lmsel.reproduce.store import Store


def _bars(groups: dict, labels) -> list:
    return [(label, groups[label]["mean_error"], tuple(groups[label]["ci95"])) for label in labels]


def draw(plan: Plan, store: Store, results: dict, folder: Path, metadata: dict) -> list[str]:
    """Write every figure into ``folder``; returns their file names."""
    folder.mkdir(parents=True, exist_ok=True)
    sizes = plan.sizes
    paths = []
    fig3 = results["fig3"]
    paths.append(
        plot_comparison(
            {"single-goal, N = 50, M = 10": _bars(fig3, fig3)},
            folder / "fig3.png",
            f"Fig. 3: {sizes.runs} runs x {sizes.train_episodes} training episodes, "
            f"{sizes.test_episodes} test episodes",
            xlabel="mean final error [m]; 95% CI over runs (k-NN) or episodes (heuristics)",
            metadata=metadata,
        )
    )
    cells = [(n, m) for n in GRID_LANDMARKS for m in GRID_CAPACITIES]
    for task, name in (("single-goal", "fig4a.png"), ("round-trip", "fig4b.png")):
        rows = results["grid"][task]
        grid, equidistant = {}, {}
        for row in rows.values():
            trained, tested = tuple(row["trained"]), tuple(row["tested"])
            grid[(trained, tested)] = (row["mean_error"], row["std"], row["significantly_better"])
            equidistant[tested] = row["equidistant"]
        error = "final error" if task == "single-goal" else "mean error along the trip"
        paths.append(
            plot_grid(
                grid,
                cells,
                cells,
                equidistant,
                folder / name,
                f"Fig. 4{name[4]}: {task}, 4-D k-NN, {error}; {sizes.runs} runs, "
                f"{sizes.grid_test_episodes} test episodes per run and scenario",
                metadata=metadata,
            )
        )
    fig7 = {}
    for task, r in results["fig7"].items():
        fig7[f"{task}, N = 50, M = 5"] = [
            ("k-NN (uncompressed)", r["knn"]["mean_error"], tuple(r["knn"]["ci95"])),
            ("network (19 parameters)", r["network"]["mean_error"], tuple(r["network"]["ci95"])),
        ]
    paths.append(
        plot_comparison(
            fig7,
            folder / "fig7.png",
            f"Fig. 7: compressed against uncompressed ({sizes.runs} runs, "
            f"{sizes.test_episodes} test episodes)",
            metadata=metadata,
        )
    )
    names = FEATURE_SETS[4]  # Fig. 6/8 show the 4-D policy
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
    lab = results["lab"]
    paths.append(
        plot_comparison(
            {
                f"{lab['trials']['learned']['episodes']} trials (the paper's protocol, run 0)": [
                    (
                        "k-NN, trained in simulation",
                        lab["trials"]["learned"]["mean_error"],
                        tuple(lab["trials"]["learned"]["ci95"]),
                    ),
                    (
                        "equidistant",
                        lab["trials"]["equidistant"]["mean_error"],
                        tuple(lab["trials"]["equidistant"]["ci95"]),
                    ),
                ],
                f"check: {lab['check']['learned']['episodes']} episodes": [
                    (
                        f"k-NN, {lab['check']['learned']['runs']} runs",
                        lab["check"]["learned"]["mean_error"],
                        tuple(lab["check"]["learned"]["ci95"]),
                    ),
                    (
                        "equidistant",
                        lab["check"]["equidistant"]["mean_error"],
                        tuple(lab["check"]["equidistant"]["ci95"]),
                    ),
                ],
            },
            folder / "lab.png",
            "Sec. 6.2: lab scenario (2.5 m x 5 m, 0.1 rad/m bias)",
            xlabel="mean final error [m], 95% CI (over trials, runs or episodes)",
            metadata=metadata,
        )
    )
    return [p.name for p in paths]
