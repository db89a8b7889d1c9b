"""The results file the load studies share: one JSON object keyed by run,
appended as each run ends (a rerun skips the keys already there); and what
their tables share: the window while the bridge deck is loaded and the
mean (min-max) cell."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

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


def run_all(
    path: Path,
    jobs: dict[str, dict],
    run: Callable,
    fresh: bool,
    indent: int | None = 1,
) -> dict:
    """run(**jobs[key]) for every key not yet in ``path`` (all with
    ``fresh``); a run that raises is stored as its arguments and the error
    (an unstable setting is a result too). Prints each run's scalars.
    ``indent``: of the JSON written (None: one line)."""
    path.parent.mkdir(exist_ok=True)
    if fresh or not path.exists():
        path.write_text("{}")
    done = json.loads(path.read_text())
    for key, kwargs in jobs.items():
        if key in done:
            continue
        try:
            done[key] = run(**kwargs)
        except Exception as exc:
            done[key] = kwargs | {"failed": f"{type(exc).__name__}: {exc}"[:400]}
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
