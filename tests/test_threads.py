"""The command line holds every BLAS to one thread (lmsel.cli._threads), unless the user set
the variables: a second thread only competes with the other worker processes."""

import json
import os
import subprocess
import sys

PROBE = (
    "import lmsel.cli, json, numpy, scipy.linalg; from threadpoolctl import threadpool_info; "
    "print(json.dumps(sorted({i['num_threads'] for i in threadpool_info()})))"
)


def _threads(env: dict) -> list[int]:
    clean = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    out = subprocess.run([sys.executable, "-c", PROBE], env={**clean, **env}, check=True,
                         capture_output=True, text=True)  # fmt: skip
    return json.loads(out.stdout)


def test_the_cli_runs_blas_on_one_thread():
    assert _threads({}) == [1]


def test_a_users_setting_wins():
    assert _threads({"OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "2"}) == [2]
