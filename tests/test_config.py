import math

import pytest

from lmsel.config import Config, from_mapping, load, to_toml, validate
from lmsel.errors import ConfigError


def test_defaults_are_valid():
    validate(Config())


def test_toml_round_trip(tmp_path):
    config = Config().with_overrides(**{"filter.capacity": 7, "sensor.fov": math.pi})
    path = tmp_path / "c.toml"
    path.write_text(to_toml(config))
    assert load(path) == config


def test_partial_toml_overrides_only_named_fields(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[world]\nn_landmarks = 80\n[robot]\ndrift = 0.1\n")
    config = load(path)
    assert config.world.n_landmarks == 80 and config.robot.drift == 0.1
    assert config.sensor == Config().sensor


@pytest.mark.parametrize(
    "overrides, field",
    [
        ({"filter.capacity": 0}, "filter.capacity"),
        ({"filter.capacity": 51}, "filter.capacity"),  # M > N
        ({"sensor.range_noise": -0.1}, "sensor.range_noise"),
        ({"sensor.bearing_noise": float("nan")}, "sensor.bearing_noise"),
        ({"robot.dt": 0.0}, "robot.dt"),
        ({"robot.speed_noise": -1.0}, "robot.speed_noise"),
        ({"sensor.fov": 7.0}, "sensor.fov"),
        ({"world.goal": (100.0, 15.0)}, "world.goal"),
        ({"filter.update_batch": 0}, "filter.update_batch"),
        ({"task.name": "maze"}, "task.name"),
    ],
)
def test_bad_values_name_the_field(overrides, field):
    with pytest.raises(ConfigError) as info:
        Config().with_overrides(**overrides)
    message = str(info.value)
    assert message.startswith(field + ":")
    assert "\n" not in message


def test_unknown_keys_and_wrong_types_are_refused():
    with pytest.raises(ConfigError, match=r"^wrld: unknown section"):
        from_mapping({"wrld": {}})
    with pytest.raises(ConfigError, match=r"^world.landmarks: unknown field"):
        from_mapping({"world": {"landmarks": 3}})
    with pytest.raises(ConfigError, match=r"^world.n_landmarks: must be an integer"):
        from_mapping({"world": {"n_landmarks": 2.5}})
    with pytest.raises(ConfigError, match=r"^robot.dt: must be a number"):
        from_mapping({"robot": {"dt": "fast"}})


def test_bad_files_name_the_file(tmp_path):
    with pytest.raises(ConfigError, match="no such config file"):
        load(tmp_path / "missing.toml")
    broken = tmp_path / "broken.toml"
    broken.write_text("[world\nn_landmarks = 3\n")
    with pytest.raises(ConfigError, match=r"broken\.toml: not valid TOML"):
        load(broken)
    bad = tmp_path / "bad.toml"
    bad.write_text("[filter]\ncapacity = 0\n")
    with pytest.raises(ConfigError, match=r"bad.toml: filter.capacity: must be >= 1"):
        load(bad)


def test_dots_in_a_comment_or_a_string_are_no_deep_key(tmp_path):
    """The scan that refuses dotted keys of more than 64 parts (tomllib's cost grows with
    their square) read comments and strings too: this valid config was refused."""
    from lmsel.config import KEY_PARTS_LIMIT, load

    dots = ".".join(["1"] * (KEY_PARTS_LIMIT + 6))
    path = tmp_path / "c.toml"
    path.write_text(f'# version {dots}\n[task]\nname = "single-goal" # {dots}\n'
                    f'[world]\nn_landmarks = 30\n# """ {dots}\n')  # fmt: skip
    assert load(path).world.n_landmarks == 30
    path.write_text(f"[world]\n{'.'.join(['a'] * (KEY_PARTS_LIMIT + 1))} = 1\n")
    with pytest.raises(ConfigError, match="line 2: a dotted key of more than 64 parts"):
        load(path)
