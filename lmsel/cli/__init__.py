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
from lmsel.engines import ENGINES, SCALARS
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


def _add_engine(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--engine",
        choices=ENGINES,
        default="numpy",
        help="numpy (research), exact (the firmware's Python model) or c (the generated C, "
        "whole episodes compiled); exact and c run compressed and k-NN policies",
    )
    parser.add_argument(
        "--scalar",
        choices=SCALARS,
        default="float",
        help="firmware scalar type for --engine exact|c",
    )


def _add_jobs(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--jobs",
        type=_positive_int,
        default=1,
        metavar="J",
        help="worker processes; results do not depend on it",
    )


def cmd_evaluate(args) -> int:
    from lmsel.evaluation.evaluate import compare, evaluate
    from lmsel.io import write_json

    config = _base_config(args)
    task = config.task.name
    groups = [
        evaluate(config, task, name, args.episodes, args.seed, args.jobs, args.engine, args.scalar)
        for name in _policies(args.policy)
    ]
    if len(groups) == 1:
        payload = groups[0].to_dict()
    else:
        payload = {
            "task": task,
            "episodes": args.episodes,
            "seed": args.seed,
            "version": __version__,
            "results": [g.to_dict() for g in groups],
            "tests": compare(groups),
        }
    payload["engine"] = args.engine if args.engine == "numpy" else f"{args.engine}-{args.scalar}"
    if args.out:
        write_json(args.out, payload)
    if args.json:
        print(json.dumps(payload))
        return 0
    print(f"task {task}, N={config.world.n_landmarks}, {args.episodes} episodes, seed {args.seed}")
    print(f"{'policy':<20}{'M':>4}{'mean error [m]':>16}{'std':>8}{'95% CI':>20}{'failures':>10}")
    for g in groups:
        s = g.summary
        ci = f"[{s.ci95[0]:.3f}, {s.ci95[1]:.3f}]"
        runs = f"  ({len(g.members)} runs; CI across runs)" if g.learned else ""
        print(
            f"{g.label:<20}{g.members[0].config.filter.capacity:>4}{s.mean:>16.3f}"
            f"{s.std:>8.3f}{ci:>20}{sum(m.failures for m in g.members):>10}{runs}"
        )
    if len(groups) > 1:
        print("tests (first - second):")
        for row in compare(groups):
            print(
                f"  {row['first']:>18} - {row['second']:<18} {row['mean_difference']:+.3f} m"
                f"  {row['test']}: t={row['statistic']:+.2f}  p={row['p_value']:.2g}"
            )
    return 0


def cmd_train(args) -> int:
    from pathlib import Path

    from lmsel.learning.training import TrainingSpec, train

    config = _base_config(args).with_overrides(
        **{
            "learning.features": args.features,
            "learning.episodes": args.episodes,
            "learning.checkpoint_every": args.checkpoint_every,
        }
    )
    runner = None
    if args.engine != "numpy":
        from lmsel.native.engine import FirmwareRunner

        runner = FirmwareRunner(args.engine, args.scalar)
    spec = TrainingSpec(
        config=config,
        task=config.task.name,
        seed=args.seed,
        runs=args.runs,
        out=Path(args.out),
        runner=runner,
    )
    paths = train(spec, jobs=args.jobs, resume=args.resume, quiet=args.quiet)
    if not args.quiet:
        print(f"trained {len(paths)} runs of {spec.episodes} episodes into {spec.out}")
    return 0


def cmd_compress(args) -> int:
    from pathlib import Path

    from lmsel.compression.compress import compress

    paths = compress(Path(args.policy_dir), Path(args.out), rollouts=args.rollouts, jobs=args.jobs)
    for path in paths:
        training = json.loads(path.read_text())["training"]
        print(
            f"{path}: {training['decisions']} decisions, accuracy "
            f"{training['train_accuracy']:.3f}, loss {training['final_loss']:.4f}, "
            f"{training['epochs']} epochs"
        )
    return 0


def cmd_simulate(args) -> int:
    from lmsel.evaluation.plots import plot_episode
    from lmsel.evaluation.policies import resolve
    from lmsel.seeding import Purpose, episode_seed
    from lmsel.selectors.registry import effective_config
    from lmsel.tasks import make_task, run_episode

    config = _base_config(args)
    (policy,) = _policies([args.policy])
    group = resolve(policy, config, config.task.name, args.seed)
    policy, selector = group.members[0] if group.learned else (policy, group.members[0][1])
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


def _firmware_spec(args):
    from lmsel.native.request import spec_from_request

    if getattr(args, "data", None):  # real data: the matched simulation's config and policy
        from importlib import resources

        shipped = resources.files("lmsel.data")
        if not args.config:
            args.config = str(shipped / "mrclam.toml")
        if not args.policy:
            args.policy = str(shipped / "mrclam_policy.json")
        if not args.task:
            args.task = "round-trip"
    return spec_from_request(_base_config(args), args.policy, args.scalar)


def cmd_export(args) -> int:
    from lmsel.codegen.generate import write_c

    spec = _firmware_spec(args)
    paths = write_c(spec, args.out)
    info = spec.describe()
    print(
        f"wrote {len(paths)} files to {args.out}: {info['scalar']}, M={info['capacity']}, "
        f"task {info['task']}, selector {info['selector']} (fingerprint {spec.fingerprint()})"
    )
    return 0


def cmd_verify(args) -> int:
    from lmsel.native.golden import GoldenRecorder
    from lmsel.native.verify import DivergenceError, verify, verify_replay

    spec = _firmware_spec(args)
    recorder = GoldenRecorder(spec.scalar) if args.golden else None
    if args.data:
        from lmsel.tasks.replay import segments
        from lmsel.world.mrclam import load_run

        cut = [
            s
            for log in load_run(args.data)
            for s in segments(log, spec.config, args.segment_seconds, 1.0 / 3.0)
        ]

        def run():
            return verify_replay(spec, cut, recorder=recorder)
    else:

        def run():
            return verify(spec, args.episodes, args.seed, recorder=recorder)

    try:
        report = run()
    except DivergenceError as exc:
        print(f"DIVERGED: {exc}")
        return 1
    if recorder is not None:
        recorder.write(args.golden)
    if args.data:
        print(
            f"bit-identical on real data: {report.episodes} replayed segments of "
            f"{args.segment_seconds:g} s, {report.steps} firmware calls, {report.gated} "
            f"observations gated, no fault; {spec.scalar}, M={spec.capacity}, the C (cffi) vs "
            "the exact engine"
        )
    else:
        print(
            f"bit-identical: {report.episodes} episodes, {report.steps} steps, "
            f"{report.decisions} decisions ({report.accepted} accepted, {report.full_episodes} "
            f"episodes filled all {spec.capacity} slots; {report.gated} observations gated); "
            f"{spec.scalar}, task {spec.task.name}, "
            f"the C stepped through cffi and its compiled episode loop vs the exact engine"
        )
    if recorder is not None:
        print(f"wrote golden vectors to {args.golden}")
    return 0


def _add_firmware(parser: argparse.ArgumentParser) -> None:
    _add_scenario(parser)
    parser.add_argument(
        "--policy",
        metavar="FILE.json",
        help="compressed policy (default: the reference policy shipped with lmsel)",
    )
    parser.add_argument("--scalar", choices=SCALARS, default="float", help="C scalar type")


def cmd_realdata(args) -> int:
    from importlib import resources
    from pathlib import Path

    from lmsel.evaluation.realdata import evaluate_realdata
    from lmsel.io import write_json
    from lmsel.selectors.registry import HEURISTICS
    from lmsel.world.mrclam import load_run

    data = resources.files("lmsel.data")
    config = load(args.config or str(data / "mrclam.toml"))
    config = config.with_overrides(**{"filter.capacity": args.capacity})
    policies = (
        _policies(args.policy)
        if args.policy
        else [
            *HEURISTICS,
            str(data / "mrclam_policy.json"),
        ]
    )
    logs = load_run(args.data)
    report = evaluate_realdata(config, logs, policies, seed=args.seed, length=args.segment_seconds)
    report.update(version=__version__, data=str(args.data), config=config.to_dict())
    if args.out:
        write_json(args.out, report)
    if args.plot:
        from lmsel.evaluation.realdata import plot_segment

        for path in plot_segment(config, logs, policies, args.seed, Path(args.plot),
                                 length=args.segment_seconds):  # fmt: skip
            print(f"wrote {path}")
    if args.json:
        print(json.dumps(report))
        return 0
    print(
        f"real data {args.data}: {report['segments']} segments of {args.segment_seconds:g} s "
        f"(robots {report['robots']}), M={args.capacity}, selection in the first third"
    )
    print(f"{'policy':<24}{'mean error [m]':>15}{'95% CI':>20}{'integrated':>12}{'gated':>8}")
    for row in report["results"]:
        ci = f"[{row['ci95'][0]:.3f}, {row['ci95'][1]:.3f}]"
        print(
            f"{row['policy']:<24}{row['mean']:>15.3f}{ci:>20}{row['mean_integrated']:>12.1f}"
            f"{row['gated']:>8}"
        )
    print("observations refused by the innovation gate, per robot:")
    for row in report["results"]:
        per_robot = ", ".join(
            f"{robot}: {n}" for robot, n in sorted(row["gated_per_robot"].items())
        )
        print(f"  {row['policy']:<22} {per_robot}")
    print("paired t-tests (first - second):")
    for t in report["tests"]:
        print(
            f"  {t['first']:>22} - {t['second']:<18} {t['mean_difference']:+.3f} m  "
            f"t={t['statistic']:+.2f}  p={t['p_value']:.2g}"
        )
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


def cmd_reproduce(args) -> int:
    from pathlib import Path

    from lmsel.native.build import BuildError
    from lmsel.reproduce.plan import FULL, QUICK, load_base
    from lmsel.reproduce.run import command_line, reproduce

    stored = []
    try:
        record = reproduce(
            Path(args.out),
            QUICK if args.quick else FULL,
            jobs=args.jobs,
            engine=args.engine,
            scalar=args.scalar,
            backend=args.backend,
            scheduler=args.scheduler,
            seed=args.seed,
            base=load_base(args.config),
            quiet=args.quiet,
            on_stored=stored.append,
            command=command_line(args.argv),
        )
    except BuildError as exc:
        raise BuildError(f"{exc}; --engine numpy needs no compiler") from None
    except KeyboardInterrupt:
        print(
            f"lmsel reproduce: interrupted; {len(stored)} pieces computed now are kept in "
            f"{Path(args.out) / 'cache'}: run the same command to resume",
            file=sys.stderr,
        )
        return 130
    claims = record["results"]["claims"]
    for claim in claims:
        print(f"  {claim['verdict']:>15}  {claim['figure']}: {claim['claim']}")
    reproduced = sum(c["verdict"] == "reproduced" for c in claims)
    timing = record["timing"]
    print(
        f"{reproduced}/{len(claims)} claims reproduced; {timing['wall_seconds']:.0f} s; "
        f"report: {Path(args.out) / 'report.md'}"
    )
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
    _add_engine(ev)
    _add_jobs(ev)
    ev.add_argument("--json", action="store_true", help="print one JSON object")
    ev.add_argument("--out", metavar="FILE.json", help="also write the JSON to this file")
    ev.set_defaults(func=cmd_evaluate)

    tr = sub.add_parser("train", help="learn selection policies by Monte-Carlo RL")
    _add_scenario(tr)
    tr.add_argument("--features", type=int, choices=(2, 4, 5), help="state features (default 4)")
    tr.add_argument("--episodes", type=_positive_int, help="episodes per run (default 1000)")
    tr.add_argument("--runs", type=_positive_int, default=10, help="independent runs (default 10)")
    tr.add_argument("--out", required=True, metavar="DIR", help="training directory")
    _add_engine(tr)
    _add_jobs(tr)
    tr.add_argument(
        "--checkpoint-every",
        type=_positive_int,
        metavar="K",
        help="episodes between checkpoints (default 100)",
    )
    tr.add_argument("--resume", action="store_true", help="continue an interrupted training")
    tr.add_argument("--quiet", action="store_true", help="no progress bar")
    tr.set_defaults(func=cmd_train)

    co = sub.add_parser("compress", help="compress learned runs into 19-parameter networks")
    co.add_argument("policy_dir", metavar="POLICY_DIR", help="a training directory or one run")
    co.add_argument("--out", required=True, metavar="OUT", help="directory for run-XX.json")
    co.add_argument(
        "--rollouts",
        type=_positive_int,
        default=1000,
        help="greedy rollouts whose decisions are logged (default 1000)",
    )
    _add_jobs(co)
    co.set_defaults(func=cmd_compress)

    sim = sub.add_parser("simulate", help="run one episode, optionally plot it")
    _add_scenario(sim)
    sim.add_argument("--policy", default="equidistant")
    sim.add_argument("--plot", metavar="OUT.png", help="save a picture of the episode")
    sim.add_argument("--json", action="store_true", help="print one JSON object")
    sim.set_defaults(func=cmd_simulate)

    ex = sub.add_parser("export", help="generate the firmware: C headers and sources")
    ex.add_argument("--target", choices=("c",), default="c", help="code generation backend")
    _add_firmware(ex)
    ex.add_argument("--out", default="lmsel-firmware", metavar="DIR", help="output directory")
    ex.set_defaults(func=cmd_export)

    ve = sub.add_parser("verify", help="check the compiled C against the exact engine, bit for bit")
    _add_firmware(ve)
    ve.add_argument("--episodes", type=_positive_int, default=10, metavar="E")
    ve.add_argument("--golden", metavar="FILE.c", help="also write golden vectors for the harness")
    ve.add_argument(
        "--data",
        metavar="PATH",
        help="replay the segments of an MRCLAM run instead of simulated episodes "
        "(default config and policy: the shipped MRCLAM-matched ones)",
    )
    ve.add_argument("--segment-seconds", type=float, default=60.0, metavar="S")
    ve.set_defaults(func=cmd_verify)

    rd = sub.add_parser("realdata", help="landmark selection on the MRCLAM logs, paired")
    rd.add_argument("--data", required=True, metavar="PATH", help="an MRCLAM run folder")
    rd.add_argument("--capacity", type=_positive_int, required=True, metavar="M")
    rd.add_argument(
        "--policy",
        action="append",
        help="policies (default: the heuristics and the shipped reference policy)",
    )
    rd.add_argument("--config", metavar="FILE", help="matched simulation (default: shipped)")
    rd.add_argument("--seed", type=_seed, default=0)
    rd.add_argument("--segment-seconds", type=float, default=60.0, metavar="S")
    rd.add_argument("--json", action="store_true")
    rd.add_argument("--out", metavar="FILE.json")
    rd.add_argument("--plot", metavar="DIR", help="plot a segment's trajectories into DIR")
    rd.set_defaults(func=cmd_realdata)

    rp = sub.add_parser(
        "reproduce", help="every simulated experiment of the paper: figures, report, claims"
    )
    rp.add_argument("--out", required=True, metavar="DIR", help="results, figures and cache")
    rp.add_argument(
        "--quick", action="store_true", help="every figure and claim, fewer runs and episodes"
    )
    rp.add_argument(
        "--jobs",
        type=_positive_int,
        default=2,
        metavar="J",
        help="local workers (loky, or the LocalCluster's); results do not depend on it",
    )
    rp.add_argument(
        "--engine",
        choices=ENGINES,
        default="c",
        help="engine for training and learned policies (default c: the generated C)",
    )
    rp.add_argument(
        "--scalar",
        choices=SCALARS,
        default="double",
        help="firmware scalar for --engine exact|c (default double)",
    )
    rp.add_argument("--backend", choices=("loky", "dask"), default="loky")
    rp.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="a Dask scheduler (tcp://host:8786); default: a LocalCluster of --jobs workers",
    )
    rp.add_argument("--seed", type=_seed, default=0)
    rp.add_argument("--config", metavar="FILE", help="TOML base config for every scenario")
    rp.add_argument("--quiet", action="store_true")
    rp.set_defaults(func=cmd_reproduce)

    cfg = sub.add_parser("config", help="print the resolved configuration as TOML")
    cfg.add_argument("--config", metavar="FILE", help="TOML file overriding the defaults")
    cfg.add_argument("--out", metavar="FILE.toml", help="write to a file instead of stdout")
    cfg.set_defaults(func=cmd_config)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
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
