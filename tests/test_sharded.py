"""One run over 2 and 4 slabs (``sharded.py``) against one device.

The checks run in a process of their own with four forced host devices
(``tests/_sharded_checks.py``): 200 steps in float64 of a dam break (2
and 4 slabs, and the stabilised scheme on 2), a floating box that slab
boundaries cut (4) and the bridge section (2).
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from emps_jax import sharded

HERE = Path(__file__).parent


@pytest.fixture(scope="module")
def checks(tmp_path_factory):
    out = tmp_path_factory.mktemp("sharded") / "checks.json"
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    done = subprocess.run(
        [sys.executable, str(HERE / "_sharded_checks.py"), str(out)],
        env=env,
        capture_output=True,
        text=True,
        timeout=1200,
    )
    assert done.returncode == 0, done.stderr[-4000:]
    return json.loads(out.read_text())


@pytest.mark.parametrize(
    "key", ["dam_break|2", "dam_break|4", "floating_box|4", "bridge|2"]
)
def test_slabs_equal_one_device_to_round_off(checks, key):
    case = key.split("|")[0]
    r = checks[key]
    assert r["error"] == 0 and r["steps"] == 200 and r["tags_equal"]
    # round-off: the pair sums run in another order (l0 = 8-15 mm, u ~ 1 m/s)
    assert r["dx"] < 1e-12, r["dx"]
    assert r["dv"] < 1e-10, r["dv"]
    if case != "dam_break":
        assert r["body_dx"] < 1e-12 and r["body_dv"] < 1e-12
        assert r["force_rel"] < 1e-9


def test_stabilised_scheme_across_slabs_equals_one_device(checks):
    r = checks["stabilised|2"]
    assert r["error"] == 0 and r["steps"] == 200 and r["tags_equal"]
    assert r["dx"] < 1e-12 and r["dv"] < 1e-10 and r["dn"] < 1e-10


def test_particles_migrate_and_the_halo_is_exchanged(checks):
    r = checks["dam_break|4"]
    assert r["migrated"] > 0  # the collapsing column crosses the boundaries
    assert all(n > 0 for n in r["halo_rows"])


def test_too_small_buffers_are_reallocated_by_the_driver(checks):
    # the 4-slab dam break started with a 24-row halo and a migration
    # buffer of one particle
    assert checks["dam_break|4"]["reallocations"] >= 1


def test_floating_box_across_a_boundary_keeps_its_momentum(checks):
    r = checks["floating_box|4"]
    got, ref = np.asarray(r["body_momentum"]), np.asarray(r["body_momentum_ref"])
    assert np.abs(ref).max() > 1e-4  # the box is moving
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)


def test_refusals_name_what_to_change(checks):
    assert "narrower than the halo" in checks["narrow"]
    assert "use fewer slabs" in checks["narrow"]
    assert "5 slabs need 5 devices, 4 present" in checks["too_few_devices"]
    assert "xla_force_host_platform_device_count=5" in checks["too_few_devices"]


def test_parking_places_are_a_list_reach_apart():
    park = sharded.parking(50, [0.0, 0.0], [0.5, 0.3], 0.01)
    assert park.shape == (50, 2) and np.all(park[:, 1] > 0.3 + 0.0099)
    d = np.linalg.norm(park[:, None] - park[None], axis=-1) + np.eye(50)
    assert d.min() >= 1.05 * 0.01 - 1e-12


def test_owners_follow_the_bounds():
    np.testing.assert_array_equal(
        sharded.owners(np.array([-1.0, 0.1, 0.2, 0.35, 9.0]), (0.2, 0.3)),
        [0, 0, 1, 2, 2],
    )


def test_an_overflow_that_outgrows_reallocation_names_the_slab_buffer():
    """The driver's message names the buffer that ran out, not the list."""
    from types import SimpleNamespace

    from emps_jax.rollout import SimulationError, drive

    layout = SimpleNamespace(capacity=100, halo=24, migrate=1)
    bits = np.array([0, sharded.HALO_FULL, sharded.SLAB_FULL | sharded.HALO_FULL, 0])
    full = SimpleNamespace(
        layout=layout, idx=np.zeros((4, 8, 30)), did_buffer_overflow=np.array(True)
    )
    message = sharded.overflow_message(SimpleNamespace(overflow=bits), full)
    assert message == (
        "the rows of slab(s) [2] (capacity 100) and "
        "the halo of slab(s) [1, 2] (capacity 24)"
    )
    quiet = SimpleNamespace(overflow=np.zeros(4, int))
    assert sharded.overflow_message(quiet, full) == (
        "a slab's neighbour list (width 30)"
    )

    def chunk(params, state, nbr, count):  # always out of room
        return SimpleNamespace(overflow=bits), full, {}

    with pytest.raises(SimulationError, match=r"^the rows of slab\(s\) \[2\].*"):
        drive(
            chunk,
            None,
            None,
            full,
            1,
            1,
            lambda s, e: full,
            explain_overflow=sharded.overflow_message,
            max_reallocations=2,
        )
    with pytest.raises(SimulationError, match=r"^the neighbour list \(width 30\)"):
        drive(chunk, None, None, full, 1, 1, lambda s, e: full, max_reallocations=0)
