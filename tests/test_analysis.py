import numpy as np
import pytest

from emps_jax import analysis


def test_jra_drag_coefficient_follows_the_rule():
    assert analysis.drag_coefficient_jra(0.18, 0.042) == pytest.approx(
        2.1 - 0.1 * 0.18 / 0.042
    )
    assert analysis.drag_coefficient_jra(8.0, 1.0) == 1.3  # B/D >= 8
    assert analysis.drag_coefficient_jra(1.0, 1.0) == pytest.approx(2.0)
    with pytest.raises(ValueError, match="outside the rule"):
        analysis.drag_coefficient_jra(0.5, 1.0)


@pytest.mark.parametrize(
    ("h_up", "h_down", "expected"),
    [
        (3.0, 2.0, 1.0),  # face 0..1 submerged on both sides: rho g dh D
        (0.5, 0.0, 0.125),  # half wetted on one side: rho g h^2 / 2
        (1.0, 0.5, 0.5 - 0.125),  # dry above 0.5 on the downstream side
        (0.4, 0.4, 0.0),  # equal levels push nothing
        (2.0, 3.0, -1.0),  # higher downstream: pushes back
    ],
)
def test_hydrostatic_push_of_two_levels_on_a_face(h_up, h_down, expected):
    got = analysis.hydrostatic_push(h_up, h_down, 0.0, 1.0, 1.0, 1.0)
    print(f"push {got:.6g} against {expected:.6g}")
    assert got == pytest.approx(expected, abs=1e-12)
    # a face raised off the bed: the same levels measured from its bottom
    lifted = analysis.hydrostatic_push(h_up + 2, h_down + 2, 2.0, 3.0, 1000.0, 9.81)
    assert lifted == pytest.approx(1000.0 * 9.81 * expected, rel=1e-12, abs=1e-9)
    assert np.isfinite(got)


def test_rotation_angle_of_quaternions():
    half = np.radians([0.0, 10.0, 45.0, 90.0]) / 2
    axis = np.array([1.0, 2.0, 2.0]) / 3  # any unit axis
    q = np.concatenate([np.cos(half)[:, None], np.sin(half)[:, None] * axis], 1)
    got = analysis.rotation_angle_deg(q)
    print("angles", got)
    np.testing.assert_allclose(got, [0.0, 10.0, 45.0, 90.0], atol=1e-9)
    assert analysis.rotation_angle_deg(-q[1]) == pytest.approx(10.0)  # q ~ -q


def test_datasets_of_the_repository_load():
    mm = analysis.load_dataset("martin_moyce_1952_surge_front.csv")
    assert analysis.data_path("martin_moyce_1952_surge_front.csv").parent.name == "data"
    assert set(mm) == {"T", "Z"} and len(mm["T"]) == 15
    assert mm["T"][0] == pytest.approx(0.41) and mm["Z"][-1] == pytest.approx(4.11)
    assert np.all(np.diff(mm["T"]) > 0) and np.all(np.diff(mm["Z"]) > 0)
    lob = analysis.load_dataset("lobovsky_2014_H300_sensor1.csv")
    assert set(lob) == {"tau", "p_star"} and len(lob["tau"]) == 61
    assert lob["p_star"].max() == pytest.approx(2.84, abs=0.05)  # the peak


def test_missing_dataset_names_its_path():
    with pytest.raises(FileNotFoundError, match=r"data[/\\]no_such_file\.csv"):
        analysis.data_path("no_such_file.csv")
