"""lmsel reproduce: the whole structure on a tiny experiment, the store (reuse, resumption,
recomputing only what a change touches), and Dask giving the same bytes as local processes."""

import dataclasses
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from lmsel.reproduce.plan import Sizes, build_plan
from lmsel.reproduce.run import reproduce
from lmsel.reproduce.store import Store, piece_key

# One xdist worker runs them all, so the tiny reproduction below is computed once.
pytestmark = pytest.mark.xdist_group("reproduce")

# Every figure and claim, at a size that runs in seconds. The numbers mean nothing here.
# The test episodes are few because the dearest policies pay per episode (the planner ~7 s,
# the anticipatory look-ahead ~4 s, a round-trip replacing k-NN on numpy ~0.4 s): with 8
# and 5 this run took 388 s alone on 2 cores, with 4 and 3 it takes 194 s (2026-12-24).
TINY = Sizes(
    runs=2,
    train_episodes=12,
    test_episodes=4,
    grid_test_episodes=3,
    rollouts=4,
    search_generations=1,
    search_episodes=2,
    guard_episodes=3,
    lab_trials=4,
    lab_check_episodes=5,
    block=4,
    calibration_episodes=3,
    replacement=True,
)
CLAIM_IDS = {
    "fig3-4d-vs-equidistant",
    "fig3-2d-vs-equidistant",
    "fig3-5d-vs-equidistant",
    "fig3-4d-vs-2d",
    "fig3-5d-vs-4d",
    "fig3-4d-vs-information-gain",
    "fig3-4d-vs-spread",
    "fig3-4d-vs-track-length",
    "fig3-4d-vs-anticipatory",
    "fig4a-own-scenario",
    "fig4a-n50-m5-everywhere",
    "fig4a-generalisation",
    "fig4b-own-scenario",
    "fig4b-generalisation",
    "fig7-single-goal-no-loss",
    "fig7-single-goal-compressed-better",
    "fig7-round-trip-no-loss",
    "fig7-single-goal-every-run-not-worse",
    "fig7-single-goal-most-runs-better",
    "fig7-round-trip-every-run-not-worse",
    "fig7-round-trip-most-runs-better",
    "lab-trials",
    "lab-check",
    *(
        f"baselines-{scenario}-{learned}-{claim}"
        for scenario in ("single-goal-n50-m10", "single-goal-n50-m5", "round-trip-n50-m5")
        for learned in ("knn", "network")
        for claim in ("beats-strong", "gap")
    ),
    *(
        f"replacement-{task}-n50-m5-{claim}"
        for task in ("single-goal", "round-trip")
        for claim in ("below-accept-only", "beats-rules")
    ),
}
FIGURES = {
    "fig3.png",
    "fig4a.png",
    "fig4b.png",
    "fig6.png",
    "fig8.png",
    "fig6-round-trip.png",
    "fig8-round-trip.png",
    "fig7.png",
    "lab.png",
    "baselines.png",
    "replacement.png",
}


def _piece_files(out: Path) -> dict:
    """Every stored piece's files (not its timing record), by kind/key/name."""
    files = {}
    for path in sorted((out / "cache").glob("*/*/*")):
        if path.name != "piece.json" and ".incoming" not in path.parts:
            files[str(path.relative_to(out / "cache"))] = path.read_bytes()
    return files


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce-local")
    record = reproduce(out, TINY, jobs=2, backend="loky", engine="c", quiet=True)
    return out, record


# The tests that compute a whole reproduction again (on Dask, after an interruption) leave
# issue 17's section (replacement) and issue 15's (strong baselines, planner) out: they are
# 329 of the tiny run's 360 worker-seconds (measured on 2026-12-24; the rest, 242 pieces,
# takes 31), and their pieces are pieces like the others (the same store, keys and
# scheduling). The local run above computes every section once.
CORE = dataclasses.replace(TINY, replacement=False, strong_baselines=False, planner=False)


@pytest.fixture(scope="module")
def core_run(local_run, tmp_path_factory):
    """The reproduction without issues 15's and 17's sections, read from the local run's
    store: every one of its pieces is in there, so nothing is computed; then only its pieces
    are kept."""
    out = tmp_path_factory.mktemp("reproduce-core")
    shutil.copytree(local_run[0] / "cache", out / "cache")
    record = reproduce(out, CORE, jobs=2, backend="loky", engine="c", quiet=True)
    assert not any(p["computed"] for p in record["timing"]["phases"].values())
    assert len(record["pieces"]) < len(local_run[1]["pieces"])
    for piece in (out / "cache").glob("*/*"):
        if record["pieces"].get(piece.name) != piece.parent.name:
            shutil.rmtree(piece)
    return out, record


def test_report_has_every_figure_and_claim(local_run):
    out, _ = local_run
    results = json.loads((out / "results.json").read_text())
    claims = results["results"]["claims"]
    assert {c["id"] for c in claims} == CLAIM_IDS
    assert all(c["verdict"] in ("reproduced", "not reproduced") for c in claims)
    assert all(0.0 <= c["p_value"] <= 1.0 for c in claims)
    assert set(results["figures"]) == FIGURES
    for name in FIGURES:
        assert (out / "figures" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    report = (out / "report.md").read_text()
    for claim in claims:
        assert claim["claim"] in report
    for name in FIGURES:
        assert f"(figures/{name})" in report
    for what in ("Config and seeds", "lmsel 0.1.0", "## Time", "training", "evaluation"):
        assert what in report
    assert results["sizes"]["runs"] == TINY.runs
    # the strong baselines' tuning: on calibration episodes, stored and reported
    for name in ("spread", "track-length", "anticipatory"):
        tuning = results["results"]["fig3"][name]["tuning"]
        assert tuning["purpose"] == "calibration"
        assert tuning["episodes"] == TINY.calibration_episodes
        assert f"- {name}: " in report.split("Tuned on calibration episodes", 1)[1]
    # issue 15: the oracle over k-NN run 0 is never worse than that run, episode by episode
    for label, section in results["results"]["baselines"].items():
        policies = section["policies"]
        assert policies["oracle"]["mean_error"] <= policies["k-NN 4-D"]["run_means"][0], label
        if policies["oracle"]["mean_error"] < policies["m-first"]["mean_error"]:
            assert policies["m-first"]["gap_closed"] == 0.0
            assert policies["oracle"]["gap_closed"] == 1.0
        else:  # tiny training: no gap to close
            assert all(p["gap_closed"] is None for p in policies.values())
        assert f"### {label}" in report
        # the online planner over network run 0, beside them on the same test episodes
        assert policies["planner"]["episodes"] == TINY.test_episodes, label
        assert "planner" in section["paired"]["network"], label
        assert 0.0 <= section["planner_vs_base"]["p_value"] <= 1.0, label
        # the memory a decision needs on the robot: 19 float32 parameters; every k-NN point
        # (4 coordinates and a return); nothing for M-first; no robot's for the oracle
        memory = {name: g["robot_bytes"] for name, g in policies.items()}
        assert memory["network"] == 76 and memory["m-first"] == 0 and memory["oracle"] is None
        assert memory["k-NN 4-D"] > 0, label
        horizon = policies["anticipatory"]["tuning"]["chosen"]["horizon"]
        assert memory["anticipatory"] == 4 * (3 * (horizon + 1)) ** 2, label
    assert "| planner |" in report and "| 76 B |" in report
    assert "The planner against its own base, network run 0" in report
    # issue 17: accept-only against replacement at N = 50, M = 5 and 10, evictions reported
    replacement = results["results"]["replacement"]["scenarios"]
    assert set(replacement) == {
        f"{task}, N=50, M={m}" for task in ("single-goal", "round-trip") for m in (5, 10)
    }
    for label, section in replacement.items():
        policies = section["policies"]
        assert policies["replacing k-NN 4-D"]["runs"] == TINY.runs, label
        assert "mean_evicted" in policies["evict-behind"], label
        assert "mean_evicted" not in policies["m-first"], label
        assert policies["evict-oldest"]["tuning"]["purpose"] == "calibration", label
        assert f"### {label}" in report.split("## Replacement (issue 17)", 1)[1]
    for task, cells in results["results"]["replacement"]["grid"].items():
        assert len(cells) == 36 and all(c["runs"] == TINY.runs for c in cells.values()), task
        assert f"### Generalisation, {task}: replacing k-NN" in report
    assert "This section's own pieces" in report
    grid = results["results"]["grid"]["single-goal"]
    assert len(grid) == 36 and all(len(cell["run_means"]) == TINY.runs for cell in grid.values())


def test_rerun_computes_nothing_and_gives_the_same_results(local_run, tmp_path):
    out, record = local_run
    again = reproduce(out, TINY, jobs=2, backend="loky", engine="c", quiet=True)
    phases = again["timing"]["phases"]
    assert sum(p["computed"] for p in phases.values()) == 0
    assert sum(p["cached"] for p in phases.values()) == len(record["pieces"])
    assert again["results"] == record["results"]
    # runs.jsonl keeps the invocation that did the work, not the reruns that only redraw
    history = (out / "runs.jsonl").read_text().splitlines()
    assert len(history) == 1 and json.loads(history[0])["phases"]["training"]["computed"] > 0
    assert "Invocations that computed pieces" in (out / "report.md").read_text()
    links = sorted((out / "policies" / "single-goal").iterdir())
    assert [p.name for p in links][:2] == ["knn-2d-N50-M10", "knn-4d-N100-M10"]
    assert (out / "policies/single-goal/network-N50-M5/run-00.json").read_bytes().startswith(b"{")


def test_a_changed_parameter_recomputes_only_what_depends_on_it(local_run, tmp_path):
    out, record = local_run
    import shutil

    copy = tmp_path / "changed"
    shutil.copytree(out, copy)
    changed = Sizes(**{**TINY.__dict__, "lab_trials": TINY.lab_trials + 2})
    new_plan = build_plan(changed, engine="c")
    new_keys = set(new_plan.pieces) - set(record["pieces"])
    # Only the lab's trial evaluations read lab_trials: run 0's and equidistant's blocks.
    assert new_keys and all(
        new_plan.pieces[k].kind == "evaluate"
        and new_plan.pieces[k].params["config"]["world"]["width"] == 2.5
        for k in new_keys
    )
    again = reproduce(copy, changed, jobs=2, backend="loky", engine="c", quiet=True)
    computed = {k: p["computed"] for k, p in again["timing"]["phases"].items() if p["computed"]}
    assert computed == {"evaluation": len(new_keys)}
    assert again["results"]["fig3"] == record["results"]["fig3"]
    assert again["results"]["lab"]["trials"]["learned"]["episodes"] == TINY.lab_trials + 2


def test_an_interrupted_run_resumes_where_it_stopped(core_run, tmp_path):
    out, record = core_run
    stored = []

    def interrupt(piece):
        stored.append(piece.key)
        if len(stored) == 40:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        reproduce(
            tmp_path, CORE, jobs=2, backend="loky", engine="c", quiet=True, on_stored=interrupt
        )
    assert not (tmp_path / "results.json").exists()
    resumed = reproduce(tmp_path, CORE, jobs=2, backend="loky", engine="c", quiet=True)
    phases = resumed["timing"]["phases"]
    assert sum(p["cached"] for p in phases.values()) == 40
    assert sum(p["computed"] for p in phases.values()) == len(record["pieces"]) - 40
    assert resumed["results"] == record["results"]
    assert _piece_files(tmp_path) == _piece_files(out)


def test_dask_local_cluster_is_bit_identical_to_local_processes(core_run, tmp_path):
    pytest.importorskip("distributed")
    out, record = core_run
    on_dask = reproduce(tmp_path, CORE, jobs=2, backend="dask", engine="c", quiet=True)
    assert on_dask["timing"]["backend"].startswith("dask, LocalCluster")
    assert on_dask["pieces"] == record["pieces"]
    assert _piece_files(tmp_path) == _piece_files(out)
    assert on_dask["results"] == record["results"]


def test_heuristics_run_on_the_plans_engine_and_information_gain_reads_one_threshold():
    from lmsel.exact.selectors import FIRMWARE_HEURISTICS

    # two blocks of test episodes per policy and run: the threshold must serve both
    plan = build_plan(
        dataclasses.replace(TINY, test_episodes=2 * TINY.block), engine="c", scalar="double"
    )
    blocks = [
        p for p in plan.pieces.values()
        if p.kind == "evaluate" and p.params["policy"]["kind"] == "heuristic"
    ]  # fmt: skip
    names = {p.params["policy"]["name"] for p in blocks}
    assert names >= {"equidistant", "m-first", "random", "information-gain"}
    thresholds = {}
    for piece in blocks:
        name = piece.params["policy"]["name"]
        if name == "information-gain":
            assert "engine" not in piece.params and set(piece.inputs) == {"threshold"}
            scenario = (json.dumps(piece.params["config"], sort_keys=True), piece.params["task"])
            thresholds.setdefault(scenario, set()).add(piece.inputs["threshold"].key)
        elif name in FIRMWARE_HEURISTICS:
            assert (piece.params["engine"], piece.params["scalar"]) == ("c", "double")
            assert set(piece.inputs) == ({"calibration"} if name == "random" else set())
        else:  # the strong baselines need the research filter: the numpy engine
            assert "engine" not in piece.params
    # one threshold per scenario and task, shared by every block (Fig. 3 has several)
    assert thresholds and all(len(keys) == 1 for keys in thresholds.values())
    assert len([p for p in plan.pieces.values() if p.kind == "gain-threshold"]) == len(thresholds)
    assert len(plan.fig3["information-gain"][0]) > 1  # blocks of Fig. 3


def test_keys_follow_parameters_and_inputs():
    a = piece_key("train", {"seed": 0, "run": 1}, {"calibration": "x"})
    assert a == piece_key("train", {"run": 1, "seed": 0}, {"calibration": "x"})
    assert a != piece_key("train", {"seed": 1, "run": 1}, {"calibration": "x"})
    assert a != piece_key("train", {"seed": 0, "run": 1}, {"calibration": "y"})
    assert a != piece_key("evaluate", {"seed": 0, "run": 1}, {"calibration": "x"})


def test_a_half_written_piece_is_not_taken_for_a_finished_one(tmp_path):
    store = Store(tmp_path)
    folder = tmp_path / "cache" / "train" / "k1"
    folder.mkdir(parents=True)
    (folder / "policy.npz").write_bytes(b"trunc")  # no piece.json: died while writing
    assert not store.has("train", "k1")
    store.write("train", "k1", {"policy.npz": b"whole"}, {"seconds": 1.0})
    assert store.has("train", "k1") and store.read("train", "k1") == {"policy.npz": b"whole"}


def test_a_damaged_piece_is_computed_again(local_run, tmp_path):
    out, record = local_run
    import shutil

    copy = tmp_path / "damaged"
    shutil.copytree(out, copy)
    victim = sorted((copy / "cache" / "evaluate").iterdir())[0] / "episodes.npz"
    victim.write_bytes(victim.read_bytes()[:-7])  # truncated, as by a full disk
    again = reproduce(copy, TINY, jobs=2, backend="loky", engine="c", quiet=True)
    computed = {k: p["computed"] for k, p in again["timing"]["phases"].items() if p["computed"]}
    assert computed == {"evaluation": 1}
    assert again["results"] == record["results"]
    assert _piece_files(copy) == _piece_files(out)


@pytest.mark.parametrize(
    "arguments, message",
    [
        (["--jobs", "0"], "--jobs"),
        (["--scheduler", "tcp://127.0.0.1:9"], "--scheduler needs --backend dask"),
        (["--backend", "dask", "--scheduler", "tcp://127.0.0.1:9"], "cannot connect"),
        (["--config", "missing.toml"], "missing.toml: no such config file"),
    ],
)
def test_user_mistakes_are_one_line_and_exit_2(tmp_path, arguments, message):
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "lmsel",
            "reproduce",
            "--out",
            str(tmp_path / "o"),
            "--quick",
            *arguments,
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    assert result.returncode == 2, result.stderr
    assert message in result.stderr
    assert "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
