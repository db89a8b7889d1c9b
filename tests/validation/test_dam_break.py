"""Whole-case checks against published data and exact solutions
(``emps_jax.validation``; the data are the repository's ``data/``).

The coarse checks run in CI; ``-m slow`` runs the resolutions of the issue."""

import pytest

from emps_jax import validation


@pytest.mark.parametrize("res", [20, pytest.param(40, marks=pytest.mark.slow)])
def test_dam_break_front_against_martin_moyce(res):
    T, Z, _, _ = validation.front_history(res, "float64")
    rms0, rms, shift = validation.martin_moyce_errors(T, Z, 0.25)
    print(
        f"a/l0 = {res}: RMS |Z - Z_exp| = {rms0:.3f} unshifted, {rms:.3f} with shift {shift:.3f}"
    )
    assert rms0 <= 0.35
    assert rms <= 0.12 and shift <= 0.25


def test_hydrostatic_floor_pressure():
    r = validation.hydrostatic(["numerics.l0=0.005", "time.t_end=2.0"])
    print({k: v for k, v in r.items() if not k.startswith("_")})
    assert abs(r["p_floor_error"]) <= 0.05
    # the fluid stays at rest over the 2 s (issue 2: under 2 % of sqrt(gH))
    assert r["max_speed_over_sqrt_gH"] < 0.02


@pytest.mark.slow
def test_floating_box_2d_draft_against_archimedes():
    # the stated resolution: box 20 l0 high, 2 s (about 2 min on 2 cores).
    # The draft moves by a few points between runs (heave left in the 2 s
    # window): -4.8 % here, -1.4 % in float32, -1.3 % at 10 l0
    r = validation.floating_box()
    print({k: v for k, v in r.items() if not k.startswith("_")})
    assert abs(r["draft_error"]) <= 0.05
    assert r["tilt_max_deg"] < 10  # upright: the draft is a draft
    assert (
        r["heave_period"] > r["heave_period_expected_no_added_mass"]
    )  # added mass lengthens it
