"""The results file the load studies share: one JSON object keyed by run,
appended as each run ends (a rerun skips the keys already there); and what
their tables share: the window while the bridge deck is loaded and the
mean (min-max) cell."""

from __future__ import annotations

import functools
import json
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import jax
import jaxlib
import numpy as np

from emps_jax import config
from emps_jax.rollout import Simulation

LOADED = (0.45, 0.55)  # s, the window while the bridge deck is loaded


def span(values, fmt: str = "{:.3f}") -> str:
    """A table cell: the mean of values (min-max), each in fmt."""
    return (
        f"{fmt.format(np.mean(values))} ({fmt.format(min(values))}-"
        f"{fmt.format(max(values))})"
    )


def scheme_label(run: dict) -> str:
    """A member's scheme and, for a variant (``--tag``), its name:
    "paper" or "paper, two-layer slab" (the tables' scheme column)."""
    return run["scheme"] + (f", {run['tag']}" if run.get("tag") else "")


@functools.cache
def built_with() -> dict:
    """What a run was made with: the jax and jaxlib versions and the
    repository's commit ("+changes" where the package's files differ from
    it; None outside a git checkout). Stored with every run, so that a
    member that no longer reproduces to the bit can be traced to a
    version."""
    root = Path(__file__).resolve().parents[2]

    def git(*args):
        out = subprocess.run(
            ["git", "-C", str(root), *args], capture_output=True, text=True
        )
        return out.stdout.strip() if out.returncode == 0 else None

    commit = git("rev-parse", "--short", "HEAD")
    if commit and git("status", "--porcelain", "--", "emps_jax"):
        commit += "+changes"
    return {"jax": jax.__version__, "jaxlib": jaxlib.__version__, "commit": commit}


def run_all(
    path: Path,
    jobs: dict[str, dict],
    run: Callable,
    fresh: bool,
    indent: int | None = 1,
) -> dict:
    """run(**jobs[key]) for every key not yet in ``path`` (all with
    ``fresh``); a run that raises is stored as its arguments and the error
    (an unstable setting is a result too), each with ``built_with``.
    Prints each run's scalars. ``indent``: of the JSON written (None: one
    line)."""
    path.parent.mkdir(exist_ok=True)
    if fresh or not path.exists():
        path.write_text("{}")
    done = json.loads(path.read_text())
    for key, kwargs in jobs.items():
        if key in done:
            continue
        try:
            done[key] = run(**kwargs) | {"built_with": built_with()}
        except Exception as exc:
            failed = {"failed": f"{type(exc).__name__}: {exc}"[:400]}
            done[key] = kwargs | failed | {"built_with": built_with()}
        # what another process running beside this one wrote is kept
        latest = json.loads(path.read_text()) if path.exists() else {}
        done = latest | {k: v for k, v in done.items() if k not in latest or k == key}
        path.write_text(json.dumps(done, indent=indent))
        shown = {k: v for k, v in done[key].items() if not isinstance(v, list)}
        print(key, json.dumps(shown), flush=True)
    return done


def probed_run(
    case: str, scheme: str, dtype: str, overrides: list[str], on_frames=None
):
    """Run ``case`` with ``overrides`` in ``scheme`` and ``dtype``, frames
    every 10 ms and no plot, collecting its step-rate records; each chunk
    of frames (an ``io.Frame``) goes to ``on_frames`` where one is given
    (the run is the same with or without it).

    Returns (cfg, sim, stats, wall seconds, records): records maps each
    probe key ("step", "pressure", "force", ...) to the whole run's samples
    stacked along the first axis."""
    cfg = config.load(
        case,
        [
            f"numerics.dtype='{dtype}'",
            f"numerics.scheme='{scheme}'",
            "time.save_dt=0.01",
            "time.frames_per_chunk=10",
            "output.plot=false",
            *overrides,
        ],
    )
    sim = Simulation.from_config(cfg)
    samples = []
    t0 = time.perf_counter()
    stats = sim.run(on_frames=on_frames, on_probes=samples.append, progress=False)
    wall = time.perf_counter() - t0
    records = {k: np.concatenate([s[k] for s in samples]) for k in samples[0]}
    return cfg, sim, stats, wall, records
