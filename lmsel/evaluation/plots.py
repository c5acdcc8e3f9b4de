"""Figures (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

import atexit
import contextlib
import contextvars
import io
import json
import logging
import os
import shutil
import tempfile
from pathlib import Path


def _quiet_matplotlib_setup() -> None:
    """Before matplotlib is imported: lmsel draws with Agg whatever MPLBACKEND says (a bad
    one made the import raise), and where matplotlib's config folder cannot be made or
    written (HOME or MPLCONFIGDIR a file, /nonexistent in a service) it gets a temporary
    one, rather than printing two warnings beside lmsel's output."""
    os.environ.pop("MPLBACKEND", None)
    folder = os.environ.get("MPLCONFIGDIR")  # a file or /dev/null there made the same warnings
    if not folder:
        base = os.environ.get("XDG_CONFIG_HOME") or os.path.join(os.path.expanduser("~"), ".config")
        folder = os.path.join(base, "matplotlib")
    try:
        os.makedirs(folder, exist_ok=True)
        usable = os.path.isdir(folder) and os.access(folder, os.W_OK | os.X_OK)
    except OSError:
        usable = False
    if not usable:
        temporary = tempfile.mkdtemp(prefix="lmsel-matplotlib-")
        os.environ["MPLCONFIGDIR"] = temporary
        atexit.register(shutil.rmtree, temporary, ignore_errors=True)  # 40 KB left per run


_quiet_matplotlib_setup()
# a config folder that is writable but on a full disk: matplotlib logs "Could not save
# font_manager cache" through Python's last-resort handler, a warning beside lmsel's output
logging.getLogger("matplotlib").setLevel(logging.ERROR)
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Ellipse  # noqa: E402

from lmsel.io import atomic_write  # noqa: E402
from lmsel.tasks import EpisodeResult  # noqa: E402


def _ellipse(mean_xy, cov_xy, sigmas: float = 2.0, **style) -> Ellipse:
    values, vectors = np.linalg.eigh(cov_xy)
    values = np.clip(values, 0.0, None)
    angle = np.degrees(np.arctan2(vectors[1, 1], vectors[0, 1]))
    width, height = 2 * sigmas * np.sqrt(values[::-1])
    return Ellipse(mean_xy, width, height, angle=angle, **style)


# Inside figures_deferred(): where the figures drawn go, as (path, write) items
_deferred: contextvars.ContextVar[list | None] = contextvars.ContextVar("deferred", default=None)


@contextlib.contextmanager
def figures_deferred():
    """Within the block, a figure is drawn but not written: its PNG's (path, write) item is
    appended to the list yielded, for ``io.atomic_write_all`` with a command's other outputs
    (so that a full disk leaves all of them as they were, not some)."""
    items: list = []
    token = _deferred.set(items)
    try:
        yield items
    finally:
        _deferred.reset(token)


def _save_png(fig, path: str | Path, dpi: int, metadata: dict | None = None) -> Path:
    """Write the figure atomically, ``metadata`` in the PNG's text chunks, and close it
    (inside :func:`figures_deferred`: its bytes, kept for the block's caller to write)."""
    text = {
        key: value if isinstance(value, str) else json.dumps(value, default=str)
        for key, value in (metadata or {}).items()
    }
    path = Path(path)
    deferred = _deferred.get()
    if deferred is None:
        atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=dpi, metadata=text))
    else:
        png = io.BytesIO()
        fig.savefig(png, format="png", dpi=dpi, metadata=text)
        data = png.getvalue()
        deferred.append((path, lambda tmp: tmp.write_bytes(data)))
    plt.close(fig)
    return path


def plot_episode(
    result: EpisodeResult, config, path: str | Path, title: str, metadata: dict
) -> Path:
    """True and estimated trajectories, all landmarks (integrated ones marked), and 2-sigma
    pose covariance ellipses along the way. ``metadata`` goes into the PNG's text chunks."""
    trace = result.trace
    if trace is None:
        raise ValueError("the episode was run without record=True")
    world = config.world
    fig, ax = plt.subplots(figsize=(11, 6.2), constrained_layout=True)
    _frame(ax, world, trace.true_pose[:, :2], trace.est_pose[:, :2])
    ax.add_patch(plt.Rectangle((0, 0), world.width, world.height, fill=False, lw=0.8, color="0.6"))
    lm = trace.landmarks
    ax.scatter(lm[:, 0], lm[:, 1], s=18, c="0.65", marker="^", label=f"landmarks (N={len(lm)})")
    if trace.integrated_ids:
        chosen = lm[trace.integrated_ids]
        ax.scatter(
            chosen[:, 0],
            chosen[:, 1],
            s=70,
            facecolors="none",
            edgecolors="tab:green",
            linewidths=1.6,
            marker="o",
            label=f"integrated ({len(chosen)} of capacity {config.filter.capacity})",
        )
    ax.plot(*trace.true_pose[:, :2].T, color="black", lw=1.6, label="true trajectory")
    ax.plot(*trace.est_pose[:, :2].T, color="tab:red", lw=1.2, ls="--", label="estimate")
    every = max(1, len(trace.est_pose) // 15)
    for k in range(0, len(trace.est_pose), every):
        ax.add_patch(
            _ellipse(
                trace.est_pose[k, :2],
                trace.pose_cov[k, :2, :2],
                fill=False,
                color="tab:blue",
                lw=0.9,
            )
        )
    ax.plot([], [], color="tab:blue", lw=0.9, label="2-sigma pose covariance")
    for name, point in (("A", world.start), ("B", world.goal)):
        ax.plot(*point, marker="*", ms=14, color="tab:orange", mec="black")
        ax.annotate(name, point, xytext=(6, 6), textcoords="offset points", fontsize=12)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    outcome = "reached" if result.success else "FAILED (step cap)"
    ax.set_title(f"{title}: error {result.error:.2f} m, {result.steps} steps, {outcome}")
    ax.legend(loc="best", fontsize=8, framealpha=0.9)
    return _save_png(fig, path, 110, metadata)


# Beyond this ratio of width to height (or the reverse) equal axes leave a strip of pixels.
MAX_EQUAL_ASPECT = 6.0


def _frame(ax, world, *paths: np.ndarray) -> None:
    """Limits holding the world and every path (a trajectory may leave the world: it used
    to be clipped at its edge), 1 m around; equal axes unless the frame is so long and thin
    that they would leave a strip (a 100 x 2 m world)."""
    points = np.vstack([[[0.0, 0.0], [world.width, world.height]], *paths])
    points = points[np.isfinite(points).all(axis=1)]
    low, high = points.min(axis=0) - 1.0, points.max(axis=0) + 1.0
    ax.set_xlim(low[0], high[0])
    ax.set_ylim(low[1], high[1])
    width, height = high - low
    if max(width / height, height / width) <= MAX_EQUAL_ASPECT:
        ax.set_aspect("equal")


# Fig. 6/8: the feature pairs a decision log is projected onto, by name.
PROJECTIONS = (("d_est", "m"), ("phi", "d_l"))


def plot_projections(panels: list[tuple[str, np.ndarray, np.ndarray]], names, path, title: str):
    """Fig. 6/8 style: logged (state, action) pairs projected onto the feature pairs of
    ``PROJECTIONS`` that the set holds (the paper's dimensions 1-2 and 3-4), one row per
    policy. ``panels`` holds (label, states (n, d), actions (n,) bool)."""
    names = list(names)
    pairs = [(names.index(a), names.index(b)) for a, b in PROJECTIONS if a in names and b in names]
    fig, axes = plt.subplots(
        len(panels),
        len(pairs),
        figsize=(5.2 * len(pairs), 4.4 * len(panels)),
        squeeze=False,
        constrained_layout=True,
    )
    for row, (label, states, actions) in enumerate(panels):
        for col, (i, j) in enumerate(pairs):
            ax = axes[row, col]
            for accept, color, text in (
                (False, "tab:red", "reject"),
                (True, "tab:green", "accept"),
            ):
                chosen = states[actions == accept]
                ax.scatter(
                    chosen[:, i],
                    chosen[:, j],
                    s=3,
                    alpha=0.25,
                    color=color,
                    label=f"{text} ({len(chosen)})",
                    rasterized=True,
                )
            ax.set_xlim(-0.02, 1.02)
            ax.set_ylim(-0.02, 1.02)
            ax.set_xlabel(f"{names[i]} (normalised)")
            ax.set_ylabel(f"{names[j]} (normalised)")
            ax.set_title(f"{label}: dimensions {i + 1}-{j + 1}")
            ax.legend(loc="upper right", markerscale=4, fontsize=8)
    fig.suptitle(title)
    return _save_png(fig, path, 100)


def plot_comparison(
    groups: dict[str, list[tuple[str, float, tuple[float, float]]]],
    path,
    title: str,
    xlabel: str = "mean error [m] (mean over runs, 95% CI)",
    metadata: dict | None = None,
):
    """Fig. 3/7 style: per panel (task), policies as the mean error with 95% CIs.
    ``groups`` maps a panel title to [(policy label, mean, (low, high)), ...]."""
    fig, axes = plt.subplots(
        len(groups), 1, figsize=(6.5, 2.6 * len(groups)), squeeze=False, constrained_layout=True
    )
    for ax, (panel, rows) in zip(axes[:, 0], groups.items(), strict=True):
        labels = [r[0] for r in rows]
        means = np.array([r[1] for r in rows])
        low = means - np.array([r[2][0] for r in rows])
        high = np.array([r[2][1] for r in rows]) - means
        y = np.arange(len(rows))
        ax.barh(y, means, xerr=[low, high], color="0.75", edgecolor="black", capsize=5)
        ax.set_yticks(y, labels)
        ax.invert_yaxis()
        ax.set_xlabel(xlabel)
        ax.set_title(panel)
        ax.set_xlim(0, max(means + high) * 1.15)
        for yi, (mean, top) in enumerate(zip(means, means + high, strict=True)):
            ax.text(top, yi, f"  {mean:.3f}", va="center", fontsize=8)
    fig.suptitle(title)
    return _save_png(fig, path, 110, metadata)


def plot_replay(
    segment, landmarks: np.ndarray, runs: dict, path: str | Path, title: str, metadata: dict
) -> Path:
    """A real-data segment: the Vicon trajectory, and the estimate of each named run (for
    example the learned policy and odometry alone), with the true landmarks."""
    fig, ax = plt.subplots(figsize=(6.5, 8), constrained_layout=True)
    ax.set_aspect("equal")
    ax.scatter(landmarks[:, 0], landmarks[:, 1], s=30, c="0.6", marker="^", label="landmarks")
    true_xy = np.vstack([segment.initial_pose[:2], segment.true_xy])
    ax.plot(*true_xy.T, color="black", lw=1.8, label="true (Vicon)")
    colours = plt.cm.tab10(np.linspace(0, 1, 10))
    for index, (label, result) in enumerate(runs.items()):
        color = colours[index % len(colours)]
        est = np.vstack([segment.initial_pose[:2], result.est_xy])
        ax.plot(*est.T, color=color, lw=1.2, ls="--", label=f"{label}: {result.error:.3f} m")
    start = segment.selection_periods
    ax.scatter(*segment.true_xy[start - 1], s=60, marker="x", c="black", zorder=5,
               label="end of selection")  # fmt: skip
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.legend(loc="best", fontsize=8)
    return _save_png(fig, path, 110, metadata)


def plot_grid(
    cells: dict,
    trained: list,
    tested: list,
    equidistant: dict,
    path,
    title: str,
    metadata: dict | None = None,
):
    """Fig. 4 style: the mean error over runs of every (trained on, tested in) pair as a
    table of colours, with the std over runs, equidistant's error per test scenario below,
    and the cells significantly better than equidistant outlined (the paper's dashed line).

    ``cells[(train, test)]`` = (mean, std, significant); ``equidistant[test]`` = mean."""
    from matplotlib.patches import Rectangle

    means = np.array([[cells[(r, c)][0] for c in tested] for r in trained])
    fig, ax = plt.subplots(
        figsize=(1.45 * len(tested) + 3.2, 0.75 * len(trained) + 2.4), constrained_layout=True
    )
    image = ax.imshow(means, cmap="viridis_r", aspect="auto")
    for i, row in enumerate(trained):
        for j, col in enumerate(tested):
            mean, std, significant = cells[(row, col)]
            shade = image.norm(mean)
            ax.text(
                j,
                i,
                f"{mean:.2f}\n\u00b1{std:.2f}",
                ha="center",
                va="center",
                fontsize=8,
                color="white" if shade > 0.55 else "black",
            )
            if significant:
                ax.add_patch(
                    Rectangle(
                        (j - 0.47, i - 0.47),
                        0.94,
                        0.94,
                        fill=False,
                        edgecolor="red",
                        linewidth=2.0,
                        linestyle="--",
                    )
                )
    ax.set_xticks(
        range(len(tested)),
        [f"N={n}, M={m}\nequidistant {equidistant[(n, m)]:.2f}" for n, m in tested],
        fontsize=8,
    )
    ax.set_yticks(range(len(trained)), [f"N={n}, M={m}" for n, m in trained], fontsize=8)
    ax.set_xlabel("tested in (equidistant's mean error [m] below)")
    ax.set_ylabel("trained in")
    fig.colorbar(image, ax=ax, label="mean error over runs [m]")
    ax.set_title(
        f"{title}\nmean \u00b1 std over runs; red dashed: significantly better "
        "than equidistant (one-sample t, alpha = 0.05)",
        fontsize=9,
    )
    return _save_png(fig, path, 110, metadata)


def plot_error_against_horizon(reports: list[dict], path, title: str, metadata: dict) -> Path:
    """Real data: each policy's mean error against the window length, with the 95% CIs of
    the reports (``lmsel realdata --horizon``'s, one per horizon: block CIs)."""
    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    horizons = np.array([r["horizon_seconds"] for r in reports], dtype=float)
    labels = list(dict.fromkeys(row["policy"] for r in reports for row in r["results"]))
    spread = 0.012 * (len(labels) - 1)
    for index, label in enumerate(labels):
        rows = [next((x for x in r["results"] if x["policy"] == label), None) for r in reports]
        means = np.array([x["mean"] if x else np.nan for x in rows])
        low = np.array([x["ci95"][0] if x else np.nan for x in rows])
        high = np.array([x["ci95"][1] if x else np.nan for x in rows])
        # side by side on a log axis: a constant factor apart, so no bar hides another
        offset = np.exp(-spread / 2 + 0.012 * index) if len(labels) > 1 else 1.0
        ax.errorbar(horizons * offset, means, yerr=[means - low, high - means], marker="o",
                    ms=4, capsize=3, lw=1.2, label=Path(label).name)  # fmt: skip
    ax.set_xscale("log")
    ax.set_xticks(horizons, [f"{h:g}" for h in horizons])
    ax.minorticks_off()
    ax.set_xlabel("horizon (window length) [s]")
    ax.set_ylabel("mean position error after selection [m] (95% block CI)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return _save_png(fig, path, 110, metadata)
