"""The lmsel command line.

A user's mistake (a bad value, a missing or malformed file) is reported on one line as
``lmsel: error: ...`` with exit status 2 and no traceback.
"""

from __future__ import annotations

import argparse
import json
import sys

from lmsel import __version__
from lmsel.config import TASKS, Config, load, to_toml
from lmsel.errors import UserError


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage mistake is one line (and exit 2) like every other user error."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _base_config(args) -> Config:
    config = load(args.config) if getattr(args, "config", None) else Config()
    overrides = {
        "task.name": getattr(args, "task", None),
        "world.n_landmarks": getattr(args, "landmarks", None),
        "filter.capacity": getattr(args, "capacity", None),
    }
    return config.with_overrides(**overrides)


def _policies(values: list[str]) -> list[str]:
    names = [name.strip() for value in values for name in value.split(",") if name.strip()]
    if not names:
        raise UserError("--policy: no policy given")
    return names


def _int_at_least(minimum: int, kind: str):
    """An argparse type: an integer >= minimum, else a one-line message naming the kind."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = minimum - 1
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be a {kind} integer, got {text!r}")
        return value

    return parse


_seed = _int_at_least(0, "non-negative")
_positive_int = _int_at_least(1, "positive")


def _add_scenario(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--task", choices=TASKS, help="navigation task (default: from config)")
    parser.add_argument("--landmarks", type=int, metavar="N", help="landmarks in the world")
    parser.add_argument("--capacity", type=int, metavar="M", help="filter landmark capacity")
    parser.add_argument("--config", metavar="FILE", help="TOML file overriding the defaults")
    parser.add_argument("--seed", type=_seed, default=0, help="root seed (default 0)")


def cmd_evaluate(args) -> int:
    from lmsel.evaluation.evaluate import compare, evaluate_policy
    from lmsel.io import write_json

    config = _base_config(args)
    task = config.task.name
    evaluations = [
        evaluate_policy(config, task, name, args.episodes, args.seed, jobs=args.jobs)
        for name in _policies(args.policy)
    ]
    if len(evaluations) == 1:
        payload = evaluations[0].to_dict()
    else:
        payload = {
            "task": task,
            "episodes": args.episodes,
            "seed": args.seed,
            "version": __version__,
            "results": [e.to_dict() for e in evaluations],
            "paired_tests": compare(evaluations),
        }
    if args.out:
        write_json(args.out, payload)
    if args.json:
        print(json.dumps(payload))
        return 0
    print(f"task {task}, N={config.world.n_landmarks}, {args.episodes} episodes, seed {args.seed}")
    print(f"{'policy':<14}{'M':>4}{'mean error [m]':>16}{'std':>8}{'95% CI':>20}{'failures':>10}")
    for e in evaluations:
        s = e.summary
        ci = f"[{s.ci95[0]:.3f}, {s.ci95[1]:.3f}]"
        print(
            f"{e.policy:<14}{e.config.filter.capacity:>4}{s.mean:>16.3f}{s.std:>8.3f}"
            f"{ci:>20}{e.failures:>10}"
        )
    if len(evaluations) > 1:
        print("paired t-tests (first - second):")
        for row in compare(evaluations):
            print(
                f"  {row['first']:>12} - {row['second']:<12} {row['mean_difference']:+.3f} m"
                f"  t={row['statistic']:+.2f}  p={row['p_value']:.2g}"
            )
    return 0


def cmd_simulate(args) -> int:
    from lmsel.evaluation.plots import plot_episode
    from lmsel.seeding import Purpose, episode_seed
    from lmsel.selectors.registry import build_selector, effective_config
    from lmsel.tasks import make_task, run_episode

    config = _base_config(args)
    (policy,) = _policies([args.policy])
    selector = build_selector(policy, config, config.task.name, args.seed)
    config = effective_config(selector, config)
    task = make_task(config)
    result = run_episode(
        config, task, selector, episode_seed(args.seed, Purpose.EVALUATION, 0), record=True
    )
    summary = {
        "task": task.name,
        "policy": policy,
        "error": result.error,
        "success": result.success,
        "steps": result.steps,
        "integrated": result.n_integrated,
        "decisions": int(result.accepted.size),
        "seed": args.seed,
        "version": __version__,
    }
    if args.plot:
        plot_episode(
            result,
            config,
            args.plot,
            f"{task.name}, {policy}",
            {**summary, "config": config.to_dict()},
        )
    if args.json:
        print(json.dumps({**summary, "config": config.to_dict()}))
    else:
        outcome = "reached the goal" if result.success else "FAILED: hit the step cap"
        print(
            f"{task.name} / {policy}: error {result.error:.3f} m, {result.steps} steps, "
            f"{result.n_integrated} landmarks integrated, {outcome}"
        )
        if args.plot:
            print(f"wrote {args.plot}")
    return 0


def cmd_config(args) -> int:
    config = load(args.config) if args.config else Config()
    text = to_toml(config)
    if args.out:
        from lmsel.io import write_text

        write_text(args.out, text)
    else:
        sys.stdout.write(text)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="lmsel", description="Learned landmark selection for fixed-capacity UKF-SLAM."
    )
    parser.add_argument("--version", action="version", version=f"lmsel {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    ev = sub.add_parser("evaluate", help="run a policy over many episodes and summarise")
    _add_scenario(ev)
    ev.add_argument(
        "--policy",
        action="append",
        required=True,
        help="policy name: none, all, m-first, equidistant, random; "
        "repeat or comma-separate for a paired comparison",
    )
    ev.add_argument("--episodes", type=_positive_int, default=100, metavar="E")
    ev.add_argument(
        "--jobs",
        type=_positive_int,
        default=1,
        metavar="J",
        help="worker processes; results do not depend on it",
    )
    ev.add_argument("--json", action="store_true", help="print one JSON object")
    ev.add_argument("--out", metavar="FILE.json", help="also write the JSON to this file")
    ev.set_defaults(func=cmd_evaluate)

    sim = sub.add_parser("simulate", help="run one episode, optionally plot it")
    _add_scenario(sim)
    sim.add_argument("--policy", default="equidistant")
    sim.add_argument("--plot", metavar="OUT.png", help="save a picture of the episode")
    sim.add_argument("--json", action="store_true", help="print one JSON object")
    sim.set_defaults(func=cmd_simulate)

    cfg = sub.add_parser("config", help="print the resolved configuration as TOML")
    cfg.add_argument("--config", metavar="FILE", help="TOML file overriding the defaults")
    cfg.add_argument("--out", metavar="FILE.toml", help="write to a file instead of stdout")
    cfg.set_defaults(func=cmd_config)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except UserError as exc:
        print(f"lmsel: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("lmsel: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
