"""What the commands share: the parser class, argument groups, value parsers and configs.

Help texts name engines, scalar types, tasks and heuristics from their registries
(``lmsel.engines``, ``lmsel.config``, ``lmsel.selectors.registry``), so a new name shows up
in every command's help by itself.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Iterable
from pathlib import Path

from lmsel.config import LIMITS, TASKS, Config, load
from lmsel.engines import ENGINES, SCALARS
from lmsel.errors import UserError, shown
from lmsel.io import decimal_integer, decimal_number

# The engines that run the firmware (its Python model or its C): all but the research one.
FIRMWARE_ENGINES = tuple(engine for engine in ENGINES if engine != "numpy")

# What each engine is, for --engine's help; an engine not described here is listed by name.
_ENGINE_NOTES = {
    "numpy": "research",
    "exact": "the firmware's Python model",
    "c": "the generated C, whole episodes compiled",
}


# Stands for the heuristic policy names in a help text; HelpFormatter fills them in.
HEURISTIC_NAMES = "{heuristics}"


class HelpFormatter(argparse.HelpFormatter):
    """argparse's formatter, filling in HEURISTIC_NAMES only when a help is shown.

    The names are lmsel.selectors.registry.HEURISTICS, whose import pulls in scipy (~0.5 s);
    reading them lazily keeps parsing, ``lmsel config`` and one-line errors as fast as before.
    """

    def _get_help_string(self, action: argparse.Action) -> str | None:
        """The action's help with HEURISTIC_NAMES replaced by the registry's names."""
        text = super()._get_help_string(action)
        if text and HEURISTIC_NAMES in text:
            from lmsel.selectors.registry import HEURISTICS

            text = text.replace(HEURISTIC_NAMES, names(HEURISTICS))
        return text


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised by lmsel.cli.main's handler where Ctrl-C's KeyboardInterrupt would be,
    so that the same cleanup runs (temporary files removed, finished pieces kept, workers
    stopped); main exits 143 (128 + SIGTERM), Ctrl-C 130."""


class Parser(argparse.ArgumentParser):
    """argparse, but a usage mistake is one line (and exit 2) like every other user error."""

    def __init__(self, *args, formatter_class=HelpFormatter, **kwargs):
        """An ArgumentParser whose help fills in HEURISTIC_NAMES (see HelpFormatter)."""
        super().__init__(*args, formatter_class=formatter_class, **kwargs)

    def error(self, message: str):
        """Print ``lmsel: error: MESSAGE (see PROG --help)`` on one line and exit 2: the
        documented prefix of every user error, whichever (sub)command's parser found it."""
        message = " ".join(message.split())
        self.exit(2, f"lmsel: error: {message} (see {self.prog} --help)\n")


def names(values: Iterable, last: str = ", ") -> str:
    """Registry entries for a help text: ``a, b, c``, or ``a, b or c`` with ``last=" or "``."""
    words = [str(value) for value in values]
    if len(words) < 2:
        return "".join(words)
    return ", ".join(words[:-1]) + last + words[-1]


def int_at_least(minimum: int, kind: str, limit: int | None = None):
    """An argparse type: an integer >= minimum (and <= limit, one of config.LIMITS), else a
    one-line message naming the kind."""

    def parse(text: str) -> int:
        """``text`` as an integer of at least ``minimum``."""
        try:
            value = decimal_integer(text)
        except ValueError:
            value = minimum - 1
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be a {kind} integer, got {shown(text)}")
        if limit is not None and value > limit:
            raise argparse.ArgumentTypeError(
                f"must be <= {limit:,} (lmsel's limit), got {shown(text)}"
            )
        return value

    return parse


def landmark_count(text: str) -> int:
    """--landmarks / --capacity: an integer (its range is the config's to check)."""
    try:
        return decimal_integer(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {shown(text)}") from None


seed = int_at_least(0, "non-negative", 2**63 - 1)
positive_int = int_at_least(1, "positive")
episodes = int_at_least(1, "positive", LIMITS["episodes"])
runs = int_at_least(1, "positive", LIMITS["runs"])
rollouts = int_at_least(1, "positive", LIMITS["rollouts"])
jobs = int_at_least(1, "positive", LIMITS["jobs"])
generations = int_at_least(0, "non-negative", LIMITS["generations"])
episode_count = int_at_least(0, "non-negative", LIMITS["episodes"])


def seconds(text: str) -> float:
    """--segment-seconds: a finite number of seconds > 0 (whether a segment of that length
    fits a log, and holds enough control periods, is the replay's to check)."""
    import math

    try:
        value = decimal_number(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(
            f"must be a finite number of seconds > 0, got {shown(text)}"
        )
    return value


def seconds_list(text: str) -> list[float]:
    """--horizon / --stride: comma-separated seconds, each finite and > 0, at most
    LIMITS["horizons"] of them."""
    values = [seconds(part.strip()) for part in text.split(",")]
    if len(values) > LIMITS["horizons"]:
        raise argparse.ArgumentTypeError(
            f"at most {LIMITS['horizons']} values (lmsel's limit), got {len(values)}"
        )
    return values


def robot_list(text: str) -> list[int]:
    """--robots: comma-separated robot numbers (whether the run has them is the loader's
    to check), no repeats."""
    robots = []
    for part in text.split(","):
        try:
            robot = decimal_integer(part)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"must be comma-separated robot numbers, got {shown(text)}"
            ) from None
        if robot in robots:
            raise argparse.ArgumentTypeError(f"robot {robot} is named twice in {text!r}")
        robots.append(robot)
    return robots


def add_scenario(parser: argparse.ArgumentParser) -> None:
    """--task, --landmarks, --capacity, --config and --seed: which world and filter to run."""
    parser.add_argument("--task", choices=TASKS, help="navigation task (default: from config)")
    parser.add_argument(
        "--landmarks", type=landmark_count, metavar="N", help="landmarks in the world"
    )
    parser.add_argument(
        "--capacity", type=landmark_count, metavar="M", help="filter landmark capacity"
    )
    parser.add_argument("--config", metavar="FILE", help="TOML file overriding the defaults")
    parser.add_argument("--seed", type=seed, default=0, help="root seed (default 0)")


def engine_help() -> str:
    """--engine's help: every engine with what it is, and which policies the firmware runs."""
    from lmsel.exact.selectors import FIRMWARE_HEURISTICS

    listed = [f"{e} ({_ENGINE_NOTES[e]})" if e in _ENGINE_NOTES else e for e in ENGINES]
    return (
        f"{names(listed, ' or ')}; {names(FIRMWARE_ENGINES, ' and ')} run compressed and "
        f"k-NN policies and the heuristics {', '.join(FIRMWARE_HEURISTICS)}"
    )


def firmware_engines_flag() -> str:
    """``--engine exact|c``: the engines a firmware scalar type applies to."""
    return "--engine " + "|".join(FIRMWARE_ENGINES)


def add_engine(
    parser: argparse.ArgumentParser,
    *,
    engine: str = "numpy",
    scalar: str = "float",
    engine_help_text: str | None = None,
    scalar_help_text: str | None = None,
) -> None:
    """--engine and --scalar, with their defaults and (optionally) the command's own help.
    Both parse to None when not given; :func:`resolve_engine` fills in the defaults."""
    parser.add_argument(
        "--engine", choices=ENGINES, help=engine_help_text or f"{engine_help()} (default {engine})"
    )
    parser.add_argument(
        "--scalar",
        choices=SCALARS,
        help=scalar_help_text
        or f"firmware scalar type for {firmware_engines_flag()} (default {scalar})",
    )
    parser.set_defaults(engine_defaults=(engine, scalar))


def resolve_engine(args: argparse.Namespace) -> None:
    """The command's --engine and --scalar defaults where not given (``args.given_engine``
    names the flags that were). --scalar with the numpy engine is refused: numpy computes in
    double and has no scalar type, so the flag would be silently ignored."""
    defaults = getattr(args, "engine_defaults", None)
    if defaults is None:
        return
    args.given_engine = [f"--{name}" for name in ("engine", "scalar") if getattr(args, name)]
    if args.engine is None:
        args.engine = defaults[0]
    if args.scalar is None:
        args.scalar = defaults[1]
    elif args.engine == "numpy":
        raise UserError(
            f"--scalar: applies to {firmware_engines_flag()}; the numpy engine computes in "
            "double and has no scalar type"
        )


def add_jobs(
    parser: argparse.ArgumentParser,
    default: int = 1,
    help_text: str = "worker processes; results do not depend on it",
) -> None:
    """--jobs J: a positive number of worker processes."""
    parser.add_argument("--jobs", type=jobs, default=default, metavar="J", help=help_text)


def check_worker_environment(environ) -> None:
    """joblib and loky, which start --jobs' worker processes, read LOKY_MAX_CPU_COUNT with
    int(), import the module LOKY_PICKLER names and look JOBLIB_START_METHOD up, all deep
    inside the first parallel call: refuse a value they cannot use, up front."""
    import importlib
    import multiprocessing

    value = environ.get("LOKY_MAX_CPU_COUNT")
    if value is not None:
        try:
            int(value)
        except ValueError:
            raise UserError(
                f"environment variable LOKY_MAX_CPU_COUNT: must be a whole number (loky reads "
                f"it to start --jobs' workers), not {shown(value)}"
            ) from None
    pickler = environ.get("LOKY_PICKLER")
    if pickler is not None and pickler not in ("", "cloudpickle", "pickle"):
        try:  # loky imports it and takes its Pickler, as this does
            usable = hasattr(importlib.import_module(pickler), "Pickler")
        except Exception:  # not there, or failing to import: loky's traceback either way
            usable = False
        if not usable:
            raise UserError(
                f"environment variable LOKY_PICKLER: names no module with a Pickler that loky "
                f"can import ({shown(pickler)}; cloudpickle or pickle)"
            )
    method = environ.get("JOBLIB_START_METHOD")
    methods = {"", "loky", "loky_init_main", *multiprocessing.get_all_start_methods()}
    if method is not None and method.strip() not in methods:  # joblib strips it
        raise UserError(
            f"environment variable JOBLIB_START_METHOD: must be one of "
            f"{', '.join(sorted(methods - {''}))}, not {shown(method)}"
        )


def add_firmware(parser: argparse.ArgumentParser) -> None:
    """The scenario, the built-in selector (--policy, a compressed policy file, or --selector,
    a heuristic) and --scalar of the firmware."""
    from lmsel.exact.selectors import FIRMWARE_HEURISTICS

    add_scenario(parser)
    parser.add_argument(
        "--policy",
        metavar="FILE.json",
        help="compressed policy (default: the reference policy shipped with lmsel)",
    )
    parser.add_argument(
        "--selector",
        metavar="NAME",
        help=f"build in a heuristic instead of a network: {', '.join(FIRMWARE_HEURISTICS)} "
        "(all: m-first with the capacity raised to N; random: p = min(1, M / N_visible), "
        "N_visible calibrated from --seed)",
    )
    parser.add_argument(
        "--random-seed",
        type=seed,
        metavar="S",
        help="with --selector random: the seed of its coin generator after lmsel_init (default 0)",
    )
    parser.add_argument("--scalar", choices=SCALARS, default="float", help="C scalar type")


def input_file(path: str | None, flag: str) -> str | None:
    """A file the command will read: refused in one line if the path is empty or names
    something that is not a file (a directory, a device, a FIFO), before any work. A missing
    file is left to the reader (whose message says what kind of file was expected). None
    (not given) passes."""
    import os
    import stat

    if path is None:
        return None
    if path.strip() == "":
        raise UserError(f"{flag}: the path is empty")
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return path
    except OSError as exc:
        raise UserError(f"{flag} {path}: cannot read it ({exc.strerror})") from None
    if not stat.S_ISREG(mode):
        what = "a directory" if stat.S_ISDIR(mode) else "not a regular file"
        raise UserError(f"{flag} {path}: is {what}, expected a file")
    return path


def make_config(
    config_file: str | None,
    task: str | None = None,
    landmarks: int | None = None,
    capacity: int | None = None,
) -> Config:
    """The config of a TOML file (or the defaults) with the given values; None keeps one."""
    config = load(input_file(config_file, "--config")) if config_file is not None else Config()
    overrides = {
        "task.name": task,
        "world.n_landmarks": landmarks,
        "filter.capacity": capacity,
    }
    return config.with_overrides(**overrides)


def scenario_config(args: argparse.Namespace) -> Config:
    """The config that add_scenario's options ask for."""
    return make_config(args.config, args.task, args.landmarks, args.capacity)


def command_inputs(args: argparse.Namespace) -> list[str]:
    """The paths a command reads: --config, --data, --id-map, and the policy paths of
    --policy (a policy spec itself, or a ``base=PATH`` inside one), for ``io.output_file``'s
    check that no output replaces one of them."""
    policies = getattr(args, "policy", None) or []
    specs = [name.strip() for value in ([policies] if isinstance(policies, str) else policies)
             for name in value.split(",")]  # fmt: skip
    candidates = [getattr(args, name, None) for name in ("config", "data", "id_map")]
    for spec in specs:
        candidates.append(spec)
        candidates += [part[len("base=") :] for part in spec.split(":") if part.startswith("base=")]
    return [path for path in candidates if path and path.strip()]


def split_policies(values: list[str]) -> list[str]:
    """Policy names from repeated and comma-separated --policy values, blanks dropped. A value
    that is a path as a whole is one policy, commas and all ("runs/lr=0.1,k=50/")."""
    policies = [
        name.strip()
        for value in values
        for name in ([value] if "," in value and os.path.lexists(value) else value.split(","))
        if name.strip()
    ]
    if not policies:
        raise UserError("--policy: no policy given")
    from lmsel.evaluation.policies import path_label

    seen: dict[str, str] = {}  # the file a policy is (or its name) -> its --policy name
    labels: dict[str, str] = {}  # a path's label in the results -> its --policy name
    for name in policies:
        on_disk = os.path.exists(name)
        same = os.path.realpath(name) if on_disk else name
        if same in seen:  # it would be tested against itself
            if seen[same] == name:
                raise UserError(f"--policy: {name} is named twice")
            raise UserError(f"--policy: {seen[same]} and {name} are one policy, named twice")
        seen[same] = name
        if on_disk:
            label = path_label(Path(name))
            if label in labels:  # two rows of one name in every table and in the JSON
                raise UserError(
                    f"--policy: {labels[label]} and {name} would both be labelled {label!r} "
                    "in the results (give one of them another name, e.g. by a link)"
                )
            labels[label] = name
    return policies


def shipped(name: str) -> str:
    """The path of a file shipped in lmsel.data (configs, reference policies)."""
    from importlib import resources

    return str(resources.files("lmsel.data") / name)


def firmware_spec(args: argparse.Namespace, real_data: bool = False):
    """The firmware spec that add_firmware's options ask for.

    With ``real_data`` the config, policy and task left out default to the MRCLAM-matched
    simulation's: the shipped ``mrclam.toml``, ``mrclam_policy.json`` and round-trip.
    """
    from lmsel.native.request import spec_from_request

    config_file = input_file(args.config, "--config")
    policy = input_file(args.policy, "--policy")
    task = args.task
    if args.selector is not None and policy is not None:
        raise UserError(
            f"--selector {args.selector}: a firmware builds in one selector; drop --policy "
            "(a network) or --selector (a heuristic)"
        )
    if args.random_seed is not None and args.selector != "random":
        raise UserError("--random-seed: only applies with --selector random")
    if real_data:
        config_file = config_file or shipped("mrclam.toml")
        if args.selector is None:
            policy = policy or shipped("mrclam_policy.json")
        task = task or "round-trip"
    config = make_config(config_file, task, args.landmarks, args.capacity)
    if args.selector is not None:
        from lmsel.native.request import spec_from_selector

        return spec_from_selector(
            config, args.selector, args.scalar, args.seed, args.random_seed or 0
        )
    return spec_from_request(config, policy, args.scalar)
