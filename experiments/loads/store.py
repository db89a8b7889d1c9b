"""The results file the load studies share: one JSON object keyed by run,
appended as each run ends (a rerun skips the keys already there)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path


def run_all(path: Path, jobs: dict[str, dict], run: Callable, fresh: bool) -> dict:
    """run(**jobs[key]) for every key not yet in ``path`` (all with
    ``fresh``); a run that raises is stored as its arguments and the error
    (an unstable setting is a result too). Prints each run's scalars."""
    path.parent.mkdir(exist_ok=True)
    done = {} if fresh or not path.exists() else json.loads(path.read_text())
    for key, kwargs in jobs.items():
        if key in done:
            continue
        try:
            done[key] = run(**kwargs)
        except Exception as exc:
            done[key] = kwargs | {"failed": f"{type(exc).__name__}: {exc}"[:400]}
        path.write_text(json.dumps(done, indent=1))
        shown = {k: v for k, v in done[key].items() if not isinstance(v, list)}
        print(key, json.dumps(shown), flush=True)
    return done
