"""Small run files for the surface, XDMF and render tests.

``run_file``: a real ``emps run`` at a coarse setting, made once per session.
``state_run_file``: a run file written by ``io.RunWriter`` from a case's
initial state, without stepping (no compilation), its frames edited by the
caller (moved particles and bodies), for tests that need known data fast.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from emps_jax import cli, config, io, rollout
from emps_jax.rollout import Simulation

_MADE: dict[str, Path] = {}

# case -> overrides: coarse (l0 = a/10) and short
RUNS = {
    "dam_break_2d": [
        "numerics.l0=0.0057",
        "time.t_end=0.2",
        "time.save_dt=0.02",
        "output.plot=false",
    ],
}


def run_file(tmp_path_factory, case: str) -> Path:
    """RUN.h5 of ``case`` at the coarse settings of ``RUNS`` (made once)."""
    if case not in _MADE:
        out = tmp_path_factory.mktemp(case)
        args = ["run", case, "--out", str(out), "--quiet"]
        for s in RUNS[case]:
            args += ["--set", s]
        assert cli.main(args) == 0
        _MADE[case] = out / "run.h5"
    return _MADE[case]


def state_run_file(path, case: str, sets, n_frames: int, edit=None):
    """Write ``n_frames`` copies of the initial state of ``case`` to ``path``.

    edit(k, frame, sim): changes frame k in place (a dict of numpy arrays as
    the writer takes them: x (N, d), v, p, n, body_x (B, 3), ...).
    Returns (path, sim).
    """
    cfg = config.load(case, list(sets))
    sim = Simulation.from_config(cfg)
    writer = io.RunWriter.create(
        path,
        cfg,
        sim.particles.tag,
        sim.dt,
        sim.save_every,
        cfg.numerics.dtype,
        sim.params.bodies,
        sim.particles.densities,
    )
    frames = []
    for k in range(n_frames):
        fr = {
            key: np.array(v)
            for key, v in rollout.frame_of(sim.state).as_dict().items()
            if v is not None
        }
        fr["step"] = np.asarray(k * sim.save_every)
        if edit is not None:
            edit(k, fr, sim)
        frames.append(fr)
    writer.write({key: np.stack([f[key] for f in frames]) for key in frames[0]})
    writer.close()
    return Path(path), sim
