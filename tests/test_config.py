import pytest

from emps_jax import config
from emps_jax.build import timing
from emps_jax.config import ConfigError
from emps_jax.scene import build


def base(**sections):
    data = {
        "scene": {
            "dim": 2,
            "tank": [0.4, 0.2],
            "fluid": [{"min": [0, 0], "max": [0.1, 0.1]}],
        },
        "numerics": {"l0": 0.01},
    }
    for k, v in sections.items():
        data.setdefault(k, {}).update(v)
    return data


def test_builtin_cases_load():
    cases = config.builtin_cases()
    for name in ("dam_break_2d", "dam_break_3d", "hydrostatic_2d", "lobovsky_2d"):
        assert name in cases
        cfg = config.load(name)
        assert cfg.name == name
    assert config.load().name == "dam_break_2d"  # the default case


def test_toml_round_trip_and_overrides():
    cfg = config.load(
        "dam_break_2d",
        ["numerics.l0=0.005", "numerics.dtype=float32", "time.t_end=0.1"],
    )
    assert (
        cfg.numerics.l0 == 0.005
        and cfg.numerics.dtype == "float32"
        and cfg.time.t_end == 0.1
    )
    import tomllib

    again = config.from_dict(tomllib.loads(config.to_toml(cfg)))
    assert again == cfg


@pytest.mark.parametrize(
    "data, words",
    [
        (base(numerics={"l00": 0.1}), ["numerics.l00", "known keys"]),
        (dict(base(), solver={"x": 1}), ["[solver]"]),
        (base(scene={"tank": [-0.4, 0.2]}), ["scene.tank[0]", "-0.4"]),
        (
            base(scene={"fluid": [{"min": [0, 0], "max": [0.5, 0.1]}]}),
            ["scene.fluid[0]", "0.5", "outside the tank"],
        ),
        (
            base(scene={"fluid": [{"min": [0.2, 0], "max": [0.1, 0.1]}]}),
            ["max[0]", "negative size"],
        ),
        (base(numerics={"dtype": "float16"}), ["numerics.dtype", "float16"]),
        # a retired key (config.RETIRED) is refused as unknown outside run files
        (base(numerics={"pair_layout": "soa"}), ["numerics.pair_layout", "known keys"]),
        (base(numerics={"l0": "fine"}), ["numerics.l0", "number"]),
        (base(time={"save_dt": 2.0}), ["time.save_dt"]),
        (base(numerics={"l0": 0.5}), ["numerics.l0", "thinnest"]),
        (base(numerics={"gradient": "khayyer"}), ["numerics.gradient", "'khayyer'"]),
        (
            base(numerics={"gradient": "corrected", "scheme": "stabilised"}),
            ["numerics.gradient = 'corrected'", "'stabilised'", "scheme = 'paper'"],
        ),
    ],
)
def test_bad_configuration_names_key_and_value(data, words):
    with pytest.raises(ConfigError) as err:
        config.from_dict(data)
    for w in words:
        assert w in str(err.value)


@pytest.mark.parametrize(
    "section, key, allowed",
    [
        ("numerics", "dtype", ["'float32'", "'float64'"]),
        ("numerics", "round_positions", ["''", "'float32'"]),
        ("numerics", "positions", ["''", "'float64'"]),
        ("numerics", "neighbour_builder", ["'auto'", "'strips'", "'jax-md'"]),
        ("numerics", "scheme", ["'paper'", "'stabilised'"]),
        ("numerics", "on_escape", ["'drop'", "'stop'"]),
        ("numerics", "pressure_density", ["'rho0'", "'local'"]),
    ],
)
def test_a_setting_outside_its_choices_is_named_with_the_choices(section, key, allowed):
    with pytest.raises(ConfigError) as err:
        config.from_dict(base(**{section: {key: "bogus"}}))
    msg = str(err.value)
    assert f"{section}.{key} must be one of" in msg and "got 'bogus'" in msg
    for a in allowed:
        assert a in msg


@pytest.mark.parametrize(
    "setting, dtype",
    [("round_positions", "float32"), ("positions", "float64")],
)
def test_a_precision_setting_for_the_other_dtype_says_which_dtype_it_is_for(
    setting, dtype
):
    value = "float32" if setting == "round_positions" else "float64"
    with pytest.raises(ConfigError) as err:
        config.from_dict(base(numerics={setting: value, "dtype": dtype}))
    msg = str(err.value)
    other = "float64" if dtype == "float32" else "float32"
    assert f"numerics.{setting} = {value!r} is for {other} runs" in msg
    assert f"numerics.dtype = {dtype!r}" in msg and f"numerics.{setting} = ''" in msg


def test_unknown_case_and_bad_override():
    with pytest.raises(ConfigError, match="unknown case 'nope'"):
        config.load("nope")
    with pytest.raises(ConfigError, match="section.key=value"):
        config.load("dam_break_2d", ["l0=1"])


def test_time_step_guard():
    cfg = config.from_dict(base(numerics={"dt": 1e-3}))
    sp = build(cfg)
    with pytest.raises(ConfigError) as err:
        timing(cfg, sp.fluid_height)
    msg = str(err.value)
    assert "numerics.dt = 0.001" in msg and "Courant" in msg and "max_courant" in msg
    # the explicit, documented escape hatch for stability studies
    cfg = config.from_dict(base(numerics={"dt": 1e-3, "allow_unstable_dt": True}))
    tm = timing(cfg, sp.fluid_height)
    l0 = cfg.numerics.l0
    assert tm.c * tm.dt / l0 > cfg.numerics.max_courant  # acoustic Courant
    # automatic dt respects the Courant number and divides save_dt
    cfg = config.from_dict(base())
    tm = timing(cfg, sp.fluid_height)
    assert tm.c * tm.dt / l0 <= cfg.numerics.courant + 1e-12
    steps = cfg.time.save_dt / tm.dt
    assert abs(steps - round(steps)) < 1e-9
    # sound speed from Ma = 0.2 and u_max = 2 sqrt(g H) (eq. 10)
    assert tm.c == pytest.approx(2 * (9.81 * 0.1) ** 0.5 / 0.2)


def test_stored_configuration_passes_over_retired_keys():
    """A run file's stored TOML (``from_stored``) may hold keys this version
    retired; a case file may not (above). Overrides apply to it."""
    text = config.to_toml(config.load("dam_break_2d"))
    text = text.replace("[numerics]\n", "[numerics]\npair_layout = 'soa'\n")
    cfg = config.from_stored(text, "old/run.h5", ["time.t_end=0.1"])
    assert cfg.time.t_end == 0.1 and cfg.name == "dam_break_2d"
    with pytest.raises(ConfigError, match=r"old/run.h5: .*line 1, column 5"):
        config.from_stored("x = \n", "old/run.h5")
