"""Train (2 runs x 2000 episodes, seed 1) and evaluate (300 episodes, seed 0) the replacing
k-NN at single-goal N = 50, M = 5 on the numpy engine, unchanged or with one of the two
prototypes of this folder patched in (README, "Learned replacement": tried, not kept).

    python results/replacement-prototypes/run.py VARIANT OUT

VARIANT: unchanged, no-candidate-in-view or behind-rule-prior.

Writes OUT/VARIANT/ (the training) and OUT/VARIANT.json (per-run mean errors, evictions and
per-episode errors). Measured 2026-12-24: 8-12 minutes per variant on one core (train_seconds
and evaluate_seconds in each output).
"""

import json
import sys
import time
from pathlib import Path

here = Path(__file__).resolve().parent
sys.path.insert(0, str(here))
variant, out = sys.argv[1], Path(sys.argv[2])
task = "single-goal"
if variant == "no-candidate-in-view":
    import no_candidate_in_view

    no_candidate_in_view.apply()
elif variant == "behind-rule-prior":
    import behind_rule_prior

    behind_rule_prior.apply(task)
elif variant != "unchanged":
    raise SystemExit(f"unknown variant {variant!r}")

from lmsel.config import Config  # noqa: E402
from lmsel.evaluation.evaluate import evaluate  # noqa: E402
from lmsel.learning.training import TrainingSpec, train  # noqa: E402

config = Config().with_overrides(
    **{"filter.capacity": 5, "learning.replacement": "behind", "learning.episodes": 2000,
       "task.name": task}
)  # fmt: skip
training = out / variant
started = time.time()
if not (training / "training.json").exists():
    train(TrainingSpec(config, task, 1, 2, training), quiet=True)
trained = time.time()
group = evaluate(config, task, str(training), 300, 0)
record = {
    "variant": variant,
    "task": task,
    "train_seconds": trained - started,
    "evaluate_seconds": time.time() - trained,
    "runs": [m.summary.mean for m in group.members],
    "evicted": [m.mean_evicted for m in group.members],
    "errors": [m.errors.tolist() for m in group.members],
}
(out / f"{variant}.json").write_text(json.dumps(record))
print(variant, record["runs"], record["evicted"])
