"""``lmsel reproduce``: plan, compute what the store lacks, analyse, draw, report.

Writes into DIR: ``results.json`` (every number, the claims, the config, seeds, sizes,
version and timings), ``report.md``, ``figures/*.png``, ``cache/`` (the store; delete it
to recompute everything, or keep it and rerun to resume), ``policies/`` (every trained and
compressed policy under a readable name, linked into the store, for ``lmsel evaluate`` and
``lmsel export``) and ``runs.jsonl`` (one line per
invocation: when, how, and what it computed in how long, so that the wall time of the run
that did the work survives the reruns that only redraw the report).
"""

from __future__ import annotations

import json
import math
import shlex
import shutil
import time
from collections import Counter
from dataclasses import asdict
from pathlib import Path

from lmsel import __version__
from lmsel.config import Config
from lmsel.errors import UserError
from lmsel.io import output_dir, output_file, write_json, write_text
from lmsel.reproduce.analysis import analyse
from lmsel.reproduce.backends import make_backend
from lmsel.reproduce.figures import draw
from lmsel.reproduce.plan import COMPRESSED_SCENARIO, FULL, QUICK, Sizes, build_plan
from lmsel.reproduce.report import render
from lmsel.reproduce.scheduler import PHASES, execute
from lmsel.reproduce.store import Store, code_fingerprint

# what a reproduction writes into its folder: files, and folders (the store is cache/)
OUTPUT_FILES = ("report.md", "results.json", "runs.jsonl")
OUTPUT_FOLDERS = ("cache", "figures", "policies")


def check_out(out: str | Path) -> None:
    """Refuse, before any work, a folder the run could not finish in: one that holds other
    files (no cache/: its report.md would be replaced), or where one of the run's outputs is
    in the way (a folder named report.md, a file named figures), which would fail only after
    the computing, at the writing."""
    out = output_dir(out, "--out")
    if not out.is_dir():
        return
    if any(out.iterdir()) and not (out / "cache").is_dir():
        raise UserError(
            f"--out {out}: holds files but no reproduction (no cache/ folder), and lmsel "
            "reproduce would replace its report.md, results.json and figures/; choose a new "
            "or empty folder"
        )
    for name in OUTPUT_FOLDERS:
        output_dir(out / name, "--out")
    for name in OUTPUT_FILES:
        output_file(out / name, "--out")
    figures = out / "figures"
    for figure in sorted(figures.glob("*.png")) if figures.is_dir() else ():
        output_file(figure, "--out")


def reproduce(
    out: Path,
    sizes: Sizes = FULL,
    jobs: int = 2,
    engine: str = "c",
    scalar: str = "double",
    backend: str = "loky",
    scheduler: str | None = None,
    seed: int = 0,
    base: Config | None = None,
    quiet: bool = False,
    on_stored=None,
    command: str | None = None,
) -> dict:
    """Run (or resume) the whole reproduction into ``out``; returns the results.json record."""
    from lmsel.io import folder_for_results

    check_out(out)
    plan = build_plan(sizes, seed, engine, scalar, base)
    with folder_for_results(Path(out)) as out:  # a backend refused: no empty folder left
        runner = make_backend(backend, jobs, scheduler)
    store = Store(out)
    try:
        if not quiet:
            # on stdout: stderr holds only the progress bar and, on bad input, the one line
            print(f"lmsel reproduce: {len(plan.pieces)} pieces, {runner.describe()}", flush=True)
        log = execute(plan, store, runner, on_stored=on_stored, quiet=quiet)
    except BaseException:  # Ctrl-C, SIGTERM, a failed piece: no worker keeps computing
        runner.abort()
        raise
    finally:
        runner.close()
    history = _record_invocation(out / "runs.jsonl", log.to_dict(), command)
    _link_policies(plan, store, out / "policies")
    started = time.perf_counter()
    results = analyse(plan, store)
    stored = Counter()
    for key, piece in plan.pieces.items():
        stored[PHASES[piece.kind]] += store.meta(piece.kind, key)["seconds"]
    own_seconds = {
        section: {
            "pieces": len(keys),
            "worker_seconds": sum(store.meta(plan.pieces[k].kind, k)["seconds"] for k in keys),
        }
        for section, keys in plan.own_pieces.items()
    }
    mode = "quick" if sizes == QUICK else ("full" if sizes == FULL else "custom sizes")
    record = {
        "format": "lmsel-reproduce",
        "mode": mode,
        "command": command or "lmsel reproduce (Python API)",
        "lmsel_version": __version__,
        "code_fingerprint": code_fingerprint(),
        "seed": seed,
        "engine": engine,
        "scalar": scalar,
        "sizes": asdict(sizes),
        "base_config": plan.base.to_dict(),
        "lab_config": plan.lab.to_dict(),
        "pieces": {key: piece.kind for key, piece in plan.pieces.items()},
        "results": results,
        "timing": log.to_dict(),
        "invocations": history,
        "stored_worker_seconds": dict(stored),
        "section_worker_seconds": own_seconds,
    }
    metadata = {"lmsel": __version__, "seed": str(seed), "sizes": asdict(sizes)}
    record["figures"] = draw(plan, store, results, out / "figures", metadata)
    record["report_seconds"] = time.perf_counter() - started
    write_json(out / "results.json", record)
    write_text(out / "report.md", render(record, plan.base, plan.lab))
    return record


def _link_policies(plan, store: Store, folder: Path) -> None:
    """``policies/<task>/knn-<d>d-N<n>-M<m>[-replacing-<rule>]/run-XX`` (a training
    directory) and ``policies/<task>/network-N50-M5/run-XX.json``: relative links into the
    store."""
    import os

    links = {}
    for (task, features, landmarks, capacity, replacement), runs in plan.trainings.items():
        name = f"{task}/knn-{features}d-N{landmarks}-M{capacity}"
        if replacement != "none":
            name += f"-replacing-{replacement}"
        for run, piece in enumerate(runs):
            links[f"{name}/run-{run:02d}"] = store.folder("train", piece.key)
    for task, pieces in plan.compressions.items():
        name = f"{task}/network-N{COMPRESSED_SCENARIO[0]}-M{COMPRESSED_SCENARIO[1]}"
        for run, piece in enumerate(pieces):
            links[f"{name}/run-{run:02d}.json"] = store.folder("compress", piece.key) / (
                "compressed.json"
            )
    for name, target in links.items():
        link = folder / name
        link.parent.mkdir(parents=True, exist_ok=True)
        relative = os.path.relpath(target, link.parent)
        if link.is_symlink() and os.readlink(link) == relative:
            continue
        if link.is_dir() and not link.is_symlink():  # e.g. a copy made without symlinks
            shutil.rmtree(link)
        elif link.is_symlink() or link.exists():
            link.unlink()
        link.symlink_to(relative)


def _record_invocation(path: Path, timing: dict, command: str | None) -> list[dict]:
    """Append this invocation to ``runs.jsonl`` if it computed anything (a rerun that only
    redraws the report is no part of how the result was made); returns the recorded
    invocations and this one."""
    from datetime import datetime, timezone

    entry = {
        "finished": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "command": command,
        **timing,
    }
    history = []
    if path.is_file():
        # the history is a record, not an input: a line cut by a crash, or one edited into
        # something else (not UTF-8, not an invocation), is dropped, never an error
        for line in path.read_bytes().decode("utf-8", "replace").splitlines():
            try:
                recorded = json.loads(line)
            except json.JSONDecodeError:
                continue
            if _is_invocation(recorded):
                history.append(recorded)
    history.append(entry)
    if any(phase["computed"] for phase in timing["phases"].values()):
        write_text(path, "".join(json.dumps(h, sort_keys=True) + "\n" for h in history))
    return history


def _is_invocation(entry) -> bool:
    """Whether a runs.jsonl line is what :func:`_record_invocation` writes, as the report
    reads it: its time, command, backend and wall seconds, and per phase the pieces computed
    and their worker seconds."""
    if not isinstance(entry, dict) or not isinstance(entry.get("phases"), dict):
        return False
    numbers = (int, float)
    return (
        isinstance(entry.get("finished"), str)
        and isinstance(entry.get("command"), (str, type(None)))
        and isinstance(entry.get("backend"), str)
        and isinstance(entry.get("wall_seconds"), numbers)
        and all(
            isinstance(phase, dict)
            and type(phase.get("computed")) is int
            and isinstance(phase.get("worker_seconds"), numbers)
            and math.isfinite(phase["worker_seconds"])
            for phase in entry["phases"].values()
        )
        and math.isfinite(entry["wall_seconds"])
    )


def command_line(argv: list[str]) -> str:
    return "lmsel " + " ".join(shlex.quote(a) for a in argv)
