"""``lmsel compress``: compress learned runs into 19-parameter networks."""

from __future__ import annotations

import argparse
import json
import time

from lmsel.cli.common import add_engine, add_jobs, episode_count, generations, rollouts
from lmsel.cli.output import Column, header, interval, row
from lmsel.errors import UserError

NAME = "compress"
ROLLOUTS = 1000  # greedy rollouts whose decisions are logged, by default

GUARD_COLUMNS = (
    Column("run", "<8"),
    Column("k-NN [m]", ">9", ".3f"),
    Column("distilled", ">10", ".3f"),
    Column("searched", ">10", ".3f"),
    Column("searched - k-NN, 95% CI", ">28"),
    Column("verdict", ">9"),
)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """The compress command's options."""
    from lmsel.compression.search import GUARD_EPISODES, SearchSettings
    from lmsel.compression.weighting import DEFAULT_WEIGHTING, WEIGHTINGS

    budget = SearchSettings()
    parser = subparsers.add_parser(NAME, help="compress learned runs into 19-parameter networks")
    parser.add_argument("policy_dir", metavar="POLICY_DIR", help="a training directory or one run")
    parser.add_argument("--out", required=True, metavar="OUT", help="directory for run-XX.json")
    parser.add_argument(
        "--rollouts",
        type=rollouts,
        help=f"greedy rollouts whose decisions are logged (default {ROLLOUTS})",
    )
    parser.add_argument(
        "--weighting",
        choices=tuple(WEIGHTINGS),
        default=DEFAULT_WEIGHTING,
        help="how each logged decision counts in the fit: "
        + "; ".join(f"{name}: {what}" for name, what in WEIGHTINGS.items()),
    )
    parser.add_argument(
        "--search-generations",
        type=generations,
        metavar="G",
        help=f"CMA-ES generations of {budget.population} candidates from the distilled "
        f"network (default {budget.generations}; 0: no search)",
    )
    parser.add_argument(
        "--search-episodes",
        type=episode_count,
        metavar="E",
        help=f"decision-log episodes per search evaluation (default {budget.episodes})",
    )
    parser.add_argument(
        "--guard-episodes",
        type=episode_count,
        metavar="E",
        help="decision-log episodes on which network and k-NN are compared (default "
        f"{GUARD_EPISODES}; 0: no guard)",
    )
    add_engine(parser, engine="c", scalar="float")
    add_jobs(parser)
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def run(args: argparse.Namespace) -> int:
    """Compress every run of POLICY_DIR into --out and print how each network fits, what the
    search found, and the guard's per-run table."""
    from pathlib import Path

    from lmsel.compression.compress import compress
    from lmsel.compression.search import SearchSettings
    from lmsel.io import output_dir

    output_dir(args.out, "--out")
    _refuse_overwrite(args.policy_dir, Path(args.out))
    if args.guard_episodes == 1:  # the guard's verdict rests on a 95% CI of the difference
        raise UserError(
            "--guard-episodes: 1 episode has no confidence interval to judge by; give 0 (no "
            "guard) or at least 2"
        )
    on_logs = _trained_on_logs(Path(args.policy_dir))
    _simulation_defaults(args, on_logs)
    if args.search_generations > 0 and args.search_episodes == 0:
        raise UserError("--search-episodes: the search needs at least 1 episode per evaluation")
    if on_logs:
        return _compress_log_runs(args)
    search = SearchSettings(generations=args.search_generations, episodes=args.search_episodes)
    runner, search_runner = _runners(args.engine, args.scalar)
    start = time.perf_counter()
    paths = compress(
        Path(args.policy_dir),
        Path(args.out),
        rollouts=args.rollouts,
        jobs=args.jobs,
        runner=runner,
        weighting=args.weighting,
        search=search,
        guard_episodes=args.guard_episodes,
        search_runner=search_runner,
        quiet=args.quiet,
    )
    seconds = time.perf_counter() - start
    records = [json.loads(path.read_text())["training"] for path in paths]
    for path, training in zip(paths, records, strict=True):
        found = training["search"]
        searched = (
            f"search {found['evaluations']} evaluations x {found['settings']['episodes']} "
            f"episodes: {found['start_error']:.3f} -> {found['final_error']:.3f} m"
            if found["settings"]["generations"] > 0
            else f"no search (distilled: {found['start_error']:.3f} m on its episodes)"
        )
        replacing = training.get("replacement")
        replaced = (
            f"; replacement network: {replacing['decisions']} decisions, accuracy "
            f"{replacing['train_accuracy']:.3f}, loss {replacing['final_loss']:.4f}"
            if replacing
            else ""
        )
        print(
            f"{path}: {training['decisions']} decisions, {training['weighting']} weights, "
            f"accuracy {training['train_accuracy']:.3f}, loss {training['final_loss']:.4f}, "
            f"{training['epochs']} epochs{replaced}; {searched}"
        )
    print(f"{len(paths)} run(s) in {seconds:.0f} s (--jobs {args.jobs})")
    if args.guard_episodes > 0:
        _print_guard(paths, records)
    return 0


def _simulation_defaults(args: argparse.Namespace, on_logs: bool) -> None:
    """Fill in the simulated compression's defaults; for a policy trained on logs, which is
    distilled on its own windows, refuse them if given (they were silently ignored)."""
    from lmsel.compression.search import GUARD_EPISODES, SearchSettings

    budget = SearchSettings()
    defaults = {"rollouts": ROLLOUTS, "search_generations": budget.generations,
                "search_episodes": budget.episodes, "guard_episodes": GUARD_EPISODES}  # fmt: skip
    given = list(args.given_engine) if on_logs else []
    for name, default in defaults.items():
        if getattr(args, name) is None:
            setattr(args, name, default)
        elif on_logs:
            given.append("--" + name.replace("_", "-"))
    if given:
        raise UserError(
            f"{given[0]}: {args.policy_dir} was trained on logs and is distilled on its own "
            "training windows; the option applies to simulated episodes"
        )


def _trained_on_logs(policy_dir) -> bool:
    """Whether POLICY_DIR (a training directory or one of its runs) was trained on logs."""
    from lmsel.learning.log_training import FORMAT

    for folder in (policy_dir, policy_dir.parent):
        record = folder / "training.json"
        if record.is_file():
            try:
                return json.loads(record.read_text()).get("format") == FORMAT
            except (OSError, ValueError, AttributeError):
                return False
    return False


def _compress_log_runs(args: argparse.Namespace) -> int:
    """A policy trained on logs is distilled on its own training windows' decisions
    (lmsel.compression.from_logs), not on simulated episodes; the search and the simulated
    guard do not apply."""
    from pathlib import Path

    from lmsel.compression.from_logs import compress_log_run, compressible
    from lmsel.io import folder_for_results, staged_folder
    from lmsel.learning.policy_file import check_runs_of_training, run_dirs

    policy_dir, out = Path(args.policy_dir), Path(args.out)
    runs = [policy_dir] if (policy_dir / "policy.json").exists() else run_dirs(policy_dir)
    if not runs:
        raise UserError(f"{policy_dir}: no trained runs (run-XX/policy.json) inside")
    for run in runs:  # every refusal before anything is written
        compressible(run)
    if runs != [policy_dir]:
        check_runs_of_training(policy_dir, runs)
    with folder_for_results(out), staged_folder(out) as stage:  # all files, or none
        for run in runs:
            compress_log_run(run, stage / f"{run.name}.json", args.weighting)
    paths = [out / f"{run.name}.json" for run in runs]
    for path in paths:
        training = json.loads(path.read_text())["training"]
        guard = training["guard_on_training_windows"]
        print(
            f"{path}: {training['decisions']} decisions on {training['windows']} training "
            f"windows of the log, {training['weighting']} weights, accuracy "
            f"{training['train_accuracy']:.3f}; on those windows k-NN {guard['knn_mean']:.3f} m, "
            f"network {guard['network_mean']:.3f} m (overlapping windows: no test; no search)"
        )
    return 0


def _runners(engine: str, scalar: str):
    """The episode function of the logging and the guard (None: numpy), and the search's."""
    if engine == "numpy":
        return None, None
    from lmsel.native.engine import FirmwareRunner
    from lmsel.native.search_runner import SearchRunner

    return FirmwareRunner(engine, scalar), SearchRunner(engine, scalar)


def _print_guard(paths, records) -> None:
    """The guard's per-run table: decision-log episodes, never test episodes."""
    first = records[0]["guard"]
    print(
        f"guard: {first['episodes']} decision-log episodes per run (never test episodes), "
        "paired; lost = worse than the k-NN beyond the 95% CI"
    )
    print(header(GUARD_COLUMNS))
    for path, training in zip(paths, records, strict=True):
        g = training["guard"]
        searched = g["searched"]
        difference = searched["minus_knn"]
        print(
            row(
                GUARD_COLUMNS,
                (
                    path.stem,
                    g["knn_mean"],
                    g["distilled"]["mean"],
                    searched["mean"],
                    f"{difference['mean']:+.3f} {interval(difference['ci95'])}",
                    searched["verdict"],
                ),
            )
        )
    lost = sum(t["guard"]["searched"]["verdict"] == "lost" for t in records)
    print(f"the network lost in {lost} of {len(records)} run(s)")


def _refuse_overwrite(policy_dir, out) -> None:
    """Like train, compress never writes over an earlier result: an --out that already holds
    one of the files it would write (run-XX.json) is refused before any work."""
    from pathlib import Path

    from lmsel.learning.policy_file import run_dirs

    if policy_dir.strip() == "":
        raise UserError("POLICY_DIR: the path is empty")
    policy_dir = Path(policy_dir)
    if not policy_dir.is_dir():
        what = "no such directory" if not policy_dir.exists() else "not a directory"
        raise UserError(f"POLICY_DIR {policy_dir}: {what} (a training directory or one run)")
    single = (policy_dir / "policy.json").exists()
    runs = [policy_dir] if single else run_dirs(policy_dir)
    training = (policy_dir.parent if single else policy_dir).resolve()
    if out.resolve() == training:
        # its run-XX.json files would stand beside the runs, and a later --policy of the
        # training would read them as the policy
        raise UserError(f"--out {out}: is the training {training}; choose another --out")
    if out.is_dir() and run_dirs(out):  # another training: its runs and these beside them
        raise UserError(
            f"--out {out}: holds a k-NN training (run-XX/), beside which these networks would "
            "make --policy read one of the two; choose another --out"
        )
    inside = [run for run in runs if run.resolve() in (out.resolve(), *out.resolve().parents)]
    if inside:  # beside a run's policy.json, where --policy RUN would find two policies
        raise UserError(f"--out {out}: is inside the run {inside[0]}; choose another --out")
    for run in runs:
        target = out / f"{run.name}.json"
        if target.exists() or target.is_symlink():
            raise UserError(
                f"--out {out}: already holds {target.name}; choose another --out or remove it"
            )
