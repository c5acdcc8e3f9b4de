"""The reproduction as pieces: which runs are trained, which episodes evaluated, and by whom.

Every experiment of sec. 6 in simulation (``Sizes`` sets how much of each; ``QUICK`` keeps every
figure and every claim with fewer runs and episodes):

* Fig. 3, single-goal, N = 50, M = 10: k-NN with 2, 4 and 5 features against M-first,
  equidistant, random and information gain, on ``test_episodes`` test episodes;
* Fig. 4a/4b: 4-D k-NN trained at N in {50, 100} x M in {5, 10, 15}, each tested in all six
  scenarios with equidistant beside it, single-goal (a) and round-trip (b);
* Fig. 7: the N = 50, M = 5 runs of both tasks compressed and tested against themselves;
* Fig. 6/8: the logged decisions of run 0 before and after compression;
* issue 15's comparison (``Sizes.strong_baselines``): in Fig. 3's scenario and at N = 50,
  M = 5 of both tasks, the 4-D k-NN and its network against the heuristics, the tuned strong
  baselines and the hindsight oracle over k-NN run 0 (lmsel.selectors.oracle), which scales
  every result as the share of the gap between M-first and the oracle it closes; with
  ``Sizes.planner``, the online Monte-Carlo planner over network run 0 beside them;
* issue 17's comparison (``Sizes.replacement``, opt-in): at N = 50, M = 5 and 10 of the
  plan's tasks, the 4-D k-NN that accepts only against the one that learned to evict (lmsel
  train --replacement behind; numpy), M-first and the eviction rules evict-oldest,
  evict-behind and evict-quality, and Fig. 4's generalisation grid for the replacing k-NN;
* sec. 6.2: the N = 50, M = 5 single-goal policy tested in the lab scenario
  (``lmsel/data/lab.toml``) against equidistant, ``lab_trials`` times as in the paper and on
  ``lab_check_episodes`` more for every run.

A piece appears once however many experiments read it (Fig. 3's 4-D runs are Fig. 4a's
N = 50, M = 10 runs; Fig. 7's k-NN test episodes are the first ones of Fig. 4's), because its
key is all it is.

Engines: training, learned policies and the heuristics run on the plan's engine (c by
default); information gain needs the research filter and runs on numpy, its threshold a
``gain-threshold`` piece per scenario and task (random's N_visible is the scenario's
``calibrate`` piece), so neither is recomputed in every evaluation block.

Seeds: one root seed. Training run r uses ``episode_seed(seed, TRAINING, i, run=r)``, test
episode i ``episode_seed(seed, EVALUATION, i)`` in every scenario (common random numbers:
every policy of a scenario meets the same worlds), calibrations ``CALIBRATION``, compression
rollouts ``DECISION_LOG``. Disjoint by construction (lmsel.seeding).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from importlib import resources

from lmsel.compression.weighting import DEFAULT_WEIGHTING
from lmsel.config import Config, from_mapping, load, tomllib
from lmsel.engines import ENGINES, SCALARS
from lmsel.errors import ConfigError, shown
from lmsel.exact.selectors import FIRMWARE_HEURISTICS
from lmsel.features import PAPER_SETS, set_label
from lmsel.native.planner import DEFAULT_SAMPLES, PLANNER
from lmsel.reproduce.store import piece_key

GRID_LANDMARKS = (50, 100)
GRID_CAPACITIES = (5, 10, 15)
GRID_CELLS = tuple((n, m) for n in GRID_LANDMARKS for m in GRID_CAPACITIES)  # Fig. 4's (N, M)
FIG3_SCENARIO = (50, 10)  # Fig. 3 compares the paper's feature sets (PAPER_SETS) here
FIG3_HEURISTICS = ("equidistant", "m-first", "random", "information-gain")
# issue 15's strong baselines, tuned on calibration episodes inside their evaluation pieces
# (the tuning is a function of the piece's parameters and the code, so the key covers it)
STRONG_BASELINES = ("spread", "track-length", "anticipatory")
# issue 15's comparison: (task, N, M), the policies beside the learned ones, and the oracle's
# label (its base is k-NN run 0: the oracle over M-first is a weak ceiling, worse than
# the learned policy itself)
BASELINE_SCENARIOS = (
    ("single-goal", *FIG3_SCENARIO),
    ("single-goal", 50, 5),
    ("round-trip", 50, 5),
)
BASELINE_HEURISTICS = ("m-first", "equidistant", "random")
ORACLE = "oracle"
NETWORK = "network"
POLICY_FEATURES = 4  # the feature set of Fig. 4, Fig. 6-8 and the lab: the paper's 4-D policy
# issue 17's comparison: accept-only against replacement, learned and fixed rules, at N = 50,
# M = 5 and 10, in the plan's tasks; the learned policy's eviction candidate is the landmark
# farthest behind (learning.replacement), the rule chosen by measurement in issue 17
REPLACEMENT_CAPACITIES = (5, 10)
REPLACEMENT_RULE = "behind"
EVICTION_RULES = ("evict-oldest", "evict-behind", "evict-quality")  # tuned in their pieces
REPLACEMENT_HEURISTICS = ("m-first", *EVICTION_RULES)
REPLACING_KNN = "replacing k-NN 4-D"
GOAL_CAPACITY = 5  # the goals are stated at M = 5; M = 10 is reported beside them
COMPRESSED_SCENARIO = (50, 5)  # Fig. 7, and the policy taken to the lab
TASKS = ("single-goal", "round-trip")
FIG4_LETTERS = {"single-goal": "a", "round-trip": "b"}  # Fig. 4a, Fig. 4b


def knn_label(features: int) -> str:
    """Fig. 3's name of the k-NN policy with ``features`` features (plan.fig3's key)."""
    return f"k-NN {set_label(features)}"


def cell_label(cell) -> str:
    """A scenario (N, M) as the results name it."""
    return f"N={cell[0]},M={cell[1]}"


def grid_label(trained, tested) -> str:
    """Fig. 4's name of a policy trained in one cell and tested in another (results' key)."""
    return f"{cell_label(trained)} -> {cell_label(tested)}"


@dataclass(frozen=True)
class Sizes:
    runs: int = 10
    train_episodes: int = 1000
    test_episodes: int = 1000  # Fig. 3 and Fig. 7
    grid_test_episodes: int = 200  # Fig. 4: per run and test scenario
    rollouts: int = 1000  # logged episodes per compression, and for Fig. 6/8
    # per compression: CMA-ES generations (of 12 candidates) x decision-log episodes per
    # candidate, then the guard's decision-log episodes (lmsel.compression.search)
    search_generations: int = 15
    search_episodes: int = 100
    guard_episodes: int = 200
    lab_trials: int = 10  # the paper's ten test runs
    lab_check_episodes: int = 1000  # per run, the same claim on more episodes
    block: int = 200  # test episodes per evaluation piece
    calibration_episodes: int | None = None  # None: the config's
    # Fig. 3's strong baselines (STRONG_BASELINES): their tuning on calibration episodes and
    # the look-ahead's Python decisions take minutes, more than a quick run has
    strong_baselines: bool = True
    # in issue 15's comparison, the online Monte-Carlo planner over network run 0
    # (lmsel.native.planner): 2 x 16 rollouts per decision, the dearest policy of all
    planner: bool = True
    # issue 17's comparison (_plan_replacement): opt-in (lmsel reproduce --replacement), as
    # the replacing k-NN learns on the numpy engine, its decisions Python k-NN queries: at
    # the full size, hours more than everything else together
    replacement: bool = False
    # Fig. 4b and Fig. 7's round-trip half: round-trip episodes are the dearest (up to 10 ms
    # on the c engine at M = 15, against 1-3 ms single-goal)
    round_trip: bool = True

    def __post_init__(self):
        for name, value in asdict(self).items():
            if name in ("strong_baselines", "round_trip", "planner", "replacement"):
                if not isinstance(value, bool):
                    raise ConfigError(f"sizes.{name}: must be true or false, got {shown(value)}")
                continue
            if value is None:
                continue
            # two runs for a test between them; two guard episodes for its confidence interval
            minimum = 2 if name in ("runs", "guard_episodes") else 1
            if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
                raise ConfigError(
                    f"sizes.{name}: must be an integer >= {minimum}, got {shown(value)}"
                )


FULL = Sizes()
QUICK = Sizes(
    runs=3,
    train_episodes=1000,
    test_episodes=300,
    grid_test_episodes=100,
    rollouts=300,
    search_generations=4,
    search_episodes=20,
    guard_episodes=50,
    lab_trials=10,
    lab_check_episodes=300,
    block=100,
    calibration_episodes=50,
    strong_baselines=False,
    planner=False,
    round_trip=False,
)


@dataclass(frozen=True)
class Piece:
    kind: str
    params: dict = field(hash=False, compare=False)
    inputs: dict = field(hash=False, compare=False)  # role -> Piece
    key: str = ""

    @classmethod
    def make(cls, kind: str, params: dict, **inputs: Piece) -> Piece:
        # The JSON form (tuples become lists) is what is hashed, stored and sent to workers.
        params = json.loads(json.dumps(params, allow_nan=False))
        key = piece_key(kind, params, {role: p.key for role, p in sorted(inputs.items())})
        return cls(kind, params, inputs, key)


@dataclass
class Plan:
    """Pieces by key, in the order they were named, and the experiments' views of them."""

    base: Config
    lab: Config
    sizes: Sizes
    seed: int
    engine: str
    scalar: str
    pieces: dict = field(default_factory=dict)  # key -> Piece
    fig3: dict = field(default_factory=dict)  # policy label -> [evaluation pieces per run]
    grid: dict = field(default_factory=dict)  # task -> {(train N, M), (test N, M)): [...]}
    grid_equidistant: dict = field(default_factory=dict)  # task -> {(N, M): [pieces]}
    fig7: dict = field(default_factory=dict)  # task -> {"knn"|"network": [...]}
    compressions: dict = field(default_factory=dict)  # task -> [compress piece per run]
    projections: dict = field(default_factory=dict)  # task -> {"knn"|"network": piece}
    baselines: dict = field(default_factory=dict)  # (task, N, M) -> {label: [pieces per run]}
    compressed: dict = field(default_factory=dict)  # (task, N, M) -> [compress piece per run]
    replacement: dict = field(default_factory=dict)  # (task, N, M) -> {label: [pieces per run]}
    # task -> {(train N, M), (test N, M)): [pieces per run]}: Fig. 4's grid, replacing k-NN
    replacement_grid: dict = field(default_factory=dict)
    # a section planned after the paper's -> the keys of the pieces only it needs, so that it
    # reports its own time
    own_pieces: dict = field(default_factory=dict)

    @property
    def tasks(self) -> tuple[str, ...]:
        """The tasks of Fig. 4 and Fig. 7 this plan runs (``Sizes.round_trip``)."""
        return TASKS if self.sizes.round_trip else TASKS[:1]

    lab_trials: dict = field(default_factory=dict)  # "learned"|"equidistant" -> [pieces]
    lab_check: dict = field(default_factory=dict)  # "learned" -> [[per run]], "equidistant"
    trainings: dict = field(default_factory=dict)  # (task, features, N, M) -> [train pieces]

    def add(self, piece: Piece) -> Piece:
        for child in piece.inputs.values():
            self.add(child)
        self.pieces.setdefault(piece.key, piece)
        return self.pieces[piece.key]


def lab_config(base: Config) -> Config:
    """The lab scenario: ``lmsel/data/lab.toml`` over the base config."""
    text = resources.files("lmsel.data").joinpath("lab.toml").read_text()
    return from_mapping(tomllib.loads(text), base)


def scenario(base: Config, task: str, landmarks: int, capacity: int) -> Config:
    return base.with_overrides(
        **{"world.n_landmarks": landmarks, "filter.capacity": capacity, "task.name": task}
    )


def build_plan(
    sizes: Sizes = FULL,
    seed: int = 0,
    engine: str = "c",
    scalar: str = "double",
    base: Config | None = None,
    lab: Config | None = None,
) -> Plan:
    """Every piece of the reproduction, named in the order the experiments need them."""
    _check_arguments(seed, engine, scalar)
    base, lab = _scenario_bases(sizes, base, lab)
    plan = Plan(base, lab, sizes, seed, engine, scalar)
    _plan_fig3(plan)
    _plan_grid(plan)
    _plan_compression(plan)
    before = set(plan.pieces)
    _plan_baselines(plan)
    if plan.baselines:
        plan.own_pieces["baselines"] = [key for key in plan.pieces if key not in before]
    before = set(plan.pieces)
    _plan_replacement(plan)
    if plan.replacement:
        plan.own_pieces["replacement"] = [key for key in plan.pieces if key not in before]
    _plan_lab(plan)
    return plan


def _check_arguments(seed: int, engine: str, scalar: str) -> None:
    """Refuse an unknown engine or scalar, or a seed that is not a non-negative integer."""
    if engine not in ENGINES:
        raise ConfigError(f"engine: must be one of {', '.join(ENGINES)}, got {shown(engine)}")
    if scalar not in SCALARS:
        raise ConfigError(f"scalar: must be one of {', '.join(SCALARS)}, got {shown(scalar)}")
    if not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"seed: must be a non-negative integer, got {shown(seed)}")


def _scenario_bases(sizes: Sizes, base: Config | None, lab: Config | None) -> tuple[Config, Config]:
    """The base and lab configs with the sizes' training and calibration episodes set.

    A lab config not given is the lab scenario over the sized base; either way the lab gets
    the sizes' calibration episodes (the lab scenario only tests, so its training episodes
    are left as they are)."""
    base = base or Config()
    if sizes.calibration_episodes is not None:
        base = base.with_overrides(**{"learning.calibration_episodes": sizes.calibration_episodes})
    base = base.with_overrides(**{"learning.episodes": sizes.train_episodes})
    lab = lab or lab_config(base)
    if sizes.calibration_episodes is not None:
        lab = lab.with_overrides(**{"learning.calibration_episodes": sizes.calibration_episodes})
    return base, lab


def _firmware(plan: Plan) -> dict:
    """The parameters of every piece that runs the firmware's engines."""
    return {"engine": plan.engine, "scalar": plan.scalar}


def _calibration(plan: Plan, config: Config, task: str, prior: bool) -> Piece:
    """The calibration piece of a scenario (``prior``: with R_prior, as training needs), on
    the plan's engine, as the training it calibrates."""
    params = {"config": config.to_dict(), "task": task, "seed": plan.seed, "prior": prior}
    params.update(_firmware(plan))
    return plan.add(Piece.make("calibrate", params))


def _gain_threshold(plan: Plan, config: Config, task: str) -> Piece:
    """The information-gain threshold of a scenario and task, shared by its evaluation blocks."""
    params = {"config": config.to_dict(), "task": task, "seed": plan.seed}
    return plan.add(Piece.make("gain-threshold", params))


def _training(
    plan: Plan, task: str, features: int, landmarks: int, capacity: int, replacement: str = "none"
) -> list[Piece]:
    """The ``sizes.runs`` training runs of one policy (named once, then reused). With a
    ``replacement`` rule the policy learns to evict too (issue 17), on the numpy engine (the
    only one a replacing k-NN learns on), from the accept-only policy's calibration."""
    name = (task, features, landmarks, capacity, replacement)
    if name not in plan.trainings:
        config = scenario(plan.base, task, landmarks, capacity).with_overrides(
            **{"learning.features": features}
        )
        calibrated = _calibration(plan, config, task, prior=True)
        engine = _firmware(plan)
        if replacement != "none":
            config = config.with_overrides(**{"learning.replacement": replacement})
            engine = {}
        plan.trainings[name] = [
            plan.add(
                Piece.make(
                    "train",
                    {"config": config.to_dict(), "task": task, "seed": plan.seed, "run": run}
                    | engine,
                    calibration=calibrated,
                )
            )
            for run in range(plan.sizes.runs)
        ]
    return plan.trainings[name]


def _evaluation(
    plan: Plan,
    config: Config,
    task: str,
    episodes: int,
    policy: Piece | None = None,
    kind: str = "knn",
    heuristic: str = "",
    numpy: bool = False,
) -> list[Piece]:
    """The blocks of test episodes 0..episodes-1 of one policy in one scenario (``numpy``: a
    learned policy the firmware's engines cannot run, a replacing k-NN)."""
    common = {"config": config.to_dict(), "task": task, "seed": plan.seed}
    if policy is None:
        common["policy"] = {"kind": "heuristic", "name": heuristic}
        inputs = {}
        if heuristic == "information-gain":
            inputs["threshold"] = _gain_threshold(plan, config, task)
        if heuristic in FIRMWARE_HEURISTICS:  # the others need the research filter: numpy
            common |= _firmware(plan)
        if heuristic == "random":
            inputs["calibration"] = _calibration(plan, config, task, prior=False)
    elif kind == "planner":  # its episode reads the research filter: numpy (rollouts: c)
        common["policy"] = {"kind": kind, "samples": DEFAULT_SAMPLES}
        inputs = {"policy": policy}
    else:
        common["policy"] = {"kind": kind}
        if not numpy:
            common |= _firmware(plan)
        inputs = {"policy": policy}
        if kind in ("knn", "oracle"):  # a greedy k-NN policy, or the oracle over one
            inputs["calibration"] = _calibration(plan, config, task, prior=False)
    block = plan.sizes.block
    blocks = []
    for start in range(0, episodes, block):
        params = common | {"start": start, "count": min(block, episodes - start)}
        blocks.append(plan.add(Piece.make("evaluate", params, **inputs)))
    return blocks


def _plan_fig3(plan: Plan) -> None:
    """Fig. 3: single-goal, N = 50, M = 10: the k-NN policy of every feature set (its runs)
    and the heuristics, on the same ``test_episodes`` test episodes."""
    config = scenario(plan.base, "single-goal", *FIG3_SCENARIO)
    episodes = plan.sizes.test_episodes
    for features in PAPER_SETS:
        plan.fig3[knn_label(features)] = [
            _evaluation(plan, config, "single-goal", episodes, run)
            for run in _training(plan, "single-goal", features, *FIG3_SCENARIO)
        ]
    for name in (*FIG3_HEURISTICS, *(STRONG_BASELINES if plan.sizes.strong_baselines else ())):
        plan.fig3[name] = [_evaluation(plan, config, "single-goal", episodes, heuristic=name)]


def _plan_grid(plan: Plan) -> None:
    """Fig. 4a/4b: for each task and test cell, equidistant, then the 4-D policy trained in
    every cell, each on ``grid_test_episodes`` test episodes."""
    episodes = plan.sizes.grid_test_episodes
    for task in plan.tasks:
        plan.grid[task], plan.grid_equidistant[task] = {}, {}
        for test in GRID_CELLS:
            config = scenario(plan.base, task, *test)
            plan.grid_equidistant[task][test] = _evaluation(
                plan, config, task, episodes, heuristic="equidistant"
            )
            for trained in GRID_CELLS:
                plan.grid[task][(trained, test)] = [
                    _evaluation(plan, config, task, episodes, run)
                    for run in _training(plan, task, POLICY_FEATURES, *trained)
                ]


def _plan_compression(plan: Plan) -> None:
    """Fig. 7 and Fig. 6/8, per task: the N = 50, M = 5 runs compressed, the networks and
    the k-NN policies tested on ``test_episodes``, and run 0's network's logged decisions
    (the k-NN policy's are the compression's own)."""
    sizes = plan.sizes
    for task in plan.tasks:
        config = scenario(plan.base, task, *COMPRESSED_SCENARIO)
        runs = _training(plan, task, POLICY_FEATURES, *COMPRESSED_SCENARIO)
        compressed = _compressions(plan, task, *COMPRESSED_SCENARIO)
        plan.compressions[task] = compressed
        plan.fig7[task] = {
            "knn": [_evaluation(plan, config, task, sizes.test_episodes, run) for run in runs],
            "network": [
                _evaluation(plan, config, task, sizes.test_episodes, c, kind="network")
                for c in compressed
            ],
        }
        decisions = {"config": config.to_dict(), "task": task, "seed": plan.seed, "run": 0}
        plan.projections[task] = {
            "knn": compressed[0],
            "network": plan.add(
                Piece.make(
                    "decisions",
                    decisions | {"rollouts": sizes.rollouts} | _firmware(plan),
                    policy=compressed[0],
                )
            ),
        }


def _compressions(plan: Plan, task: str, landmarks: int, capacity: int) -> list[Piece]:
    """The 4-D policy's runs of one scenario compressed (named once, then reused)."""
    name = (task, landmarks, capacity)
    if name not in plan.compressed:
        sizes = plan.sizes
        budget = {
            "rollouts": sizes.rollouts,
            "weighting": DEFAULT_WEIGHTING,
            "search_generations": sizes.search_generations,
            "search_episodes": sizes.search_episodes,
            "guard_episodes": sizes.guard_episodes,
        }
        plan.compressed[name] = [
            plan.add(Piece.make("compress", budget | _firmware(plan), policy=run))
            for run in _training(plan, task, POLICY_FEATURES, landmarks, capacity)
        ]
    return plan.compressed[name]


def _plan_baselines(plan: Plan) -> None:
    """Issue 15: in each of BASELINE_SCENARIOS (the plan's tasks), on ``test_episodes``, the
    4-D k-NN runs and their networks, the heuristics, the strong baselines and the oracle."""
    if not plan.sizes.strong_baselines:
        return
    episodes = plan.sizes.test_episodes
    for task, landmarks, capacity in BASELINE_SCENARIOS:
        if task not in plan.tasks:
            continue
        config = scenario(plan.base, task, landmarks, capacity)
        runs = _training(plan, task, POLICY_FEATURES, landmarks, capacity)
        networks = _compressions(plan, task, landmarks, capacity)
        policies = {
            knn_label(POLICY_FEATURES): [
                _evaluation(plan, config, task, episodes, run) for run in runs
            ],
            NETWORK: [
                _evaluation(plan, config, task, episodes, c, kind="network") for c in networks
            ],
        }
        for name in (*BASELINE_HEURISTICS, *STRONG_BASELINES):
            policies[name] = [_evaluation(plan, config, task, episodes, heuristic=name)]
        policies[ORACLE] = [_evaluation(plan, config, task, episodes, runs[0], kind="oracle")]
        if plan.sizes.planner:
            policies[PLANNER] = [
                _evaluation(plan, config, task, episodes, networks[0], kind="planner")
            ]
        plan.baselines[(task, landmarks, capacity)] = policies


def _plan_replacement(plan: Plan) -> None:
    """Issue 17: at N = 50 and each of REPLACEMENT_CAPACITIES, in the plan's tasks, on
    ``test_episodes``: the accept-only 4-D k-NN runs, the replacing ones (trained with
    REPLACEMENT_RULE, tested on numpy), M-first and the eviction rules (tuned on calibration
    episodes inside their pieces); then Fig. 4's generalisation grid for the replacing k-NN
    (trained in every cell, tested in every cell on ``grid_test_episodes``, the episodes of
    the accept-only grid)."""
    if not plan.sizes.replacement:
        return
    episodes = plan.sizes.test_episodes
    for task in plan.tasks:
        for capacity in REPLACEMENT_CAPACITIES:
            config = scenario(plan.base, task, 50, capacity)
            accept = _training(plan, task, POLICY_FEATURES, 50, capacity)
            replacing = _training(plan, task, POLICY_FEATURES, 50, capacity, REPLACEMENT_RULE)
            policies = {
                knn_label(POLICY_FEATURES): [
                    _evaluation(plan, config, task, episodes, run) for run in accept
                ],
                REPLACING_KNN: [
                    _evaluation(plan, config, task, episodes, run, numpy=True) for run in replacing
                ],
            }
            for name in REPLACEMENT_HEURISTICS:
                policies[name] = [_evaluation(plan, config, task, episodes, heuristic=name)]
            plan.replacement[(task, 50, capacity)] = policies
    grid_episodes = plan.sizes.grid_test_episodes  # Fig. 4's grid, its test episodes
    for task in plan.tasks:
        plan.replacement_grid[task] = {}
        for trained in GRID_CELLS:
            runs = _training(plan, task, POLICY_FEATURES, *trained, REPLACEMENT_RULE)
            for test in GRID_CELLS:
                config = scenario(plan.base, task, *test)
                plan.replacement_grid[task][(trained, test)] = [
                    _evaluation(plan, config, task, grid_episodes, run, numpy=True) for run in runs
                ]


def _plan_lab(plan: Plan) -> None:
    """Sec. 6.2: the single-goal N = 50, M = 5 policy, trained in the standard simulation,
    tested in the lab against equidistant: run 0 on ``lab_trials`` episodes (the paper's
    protocol), every run on ``lab_check_episodes``."""
    lab, sizes = plan.lab, plan.sizes
    runs = _training(plan, "single-goal", POLICY_FEATURES, *COMPRESSED_SCENARIO)
    plan.lab_trials = {
        "learned": _evaluation(plan, lab, "single-goal", sizes.lab_trials, runs[0]),
        "equidistant": _evaluation(
            plan, lab, "single-goal", sizes.lab_trials, heuristic="equidistant"
        ),
    }
    plan.lab_check = {
        "learned": [
            _evaluation(plan, lab, "single-goal", sizes.lab_check_episodes, r) for r in runs
        ],
        "equidistant": _evaluation(
            plan, lab, "single-goal", sizes.lab_check_episodes, heuristic="equidistant"
        ),
    }


def load_base(path: str | None) -> Config:
    """The base config every scenario starts from: the defaults, or a TOML file over them."""
    return Config() if path is None else load(path)
