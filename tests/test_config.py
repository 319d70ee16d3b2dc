import tomllib
from pathlib import Path

import pytest

from zsb_replay.config import DEFAULT_TOML, Config, load_config, parse_override
from zsb_replay.errors import EXIT_CONFIG, ConfigError


def test_default_toml_parses_to_the_defaults():
    parsed = Config.from_mapping(tomllib.loads(DEFAULT_TOML))
    assert parsed == Config()


def test_default_toml_names_every_key():
    data = tomllib.loads(DEFAULT_TOML)
    for section, values in Config().to_dict().items():
        assert set(data[section]) == set(values), section


def test_defaults_are_physically_argued():
    c = Config()
    # PX4's baro bias noise: about 0.13 m/sqrt(s), about 8 m per hour.
    assert (c.process_noise.q_b_per_s * 3600) ** 0.5 == pytest.approx(8.0, rel=0.01)
    assert c.measurement.gps_var == pytest.approx(2.5**2)
    assert c.hypotheses.a_min < 0 < c.hypotheses.a_max


def test_load_file_and_override(tmp_path: Path):
    f = tmp_path / "c.toml"
    f.write_text("[hypotheses]\ncount = 81\n[init]\nb = 3\n")
    c = load_config(f, {"process_noise.q_a_per_s": 1e-6})
    assert c.hypotheses.count == 81
    assert c.init.b == 3.0
    assert c.process_noise.q_a_per_s == 1e-6
    assert c.hypotheses.a_min == Config().hypotheses.a_min


@pytest.mark.parametrize(
    ("text", "key", "match"),
    [
        ("[hypotheses]\ncount = 0\n", "hypotheses.count", "at least 1"),
        ("[hypotheses]\na_min = 0.1\na_max = 0.0\n", "hypotheses.a_min", "below a_max"),
        ("[hypotheses]\ncount = 2.5\n", "hypotheses.count", "integer"),
        ("[measurement]\nbaro_var = -1.0\n", "measurement.baro_var", "negative"),
        ("[measurement]\nuse_gps_covariance = 1\n", "measurement.use_gps_covariance", "true or"),
        ("[measurement]\nh0 = 'sea'\n", "measurement.h0", "auto"),
        ("[init]\np_b = -3\n", "init.p_b", "negative"),
        ("[alignment]\ntime_source = 'gps'\n", "alignment.time_source", "header"),
        ("[process_noise]\nq_b_per_s = -0.1\n", "process_noise.q_b_per_s", "negative"),
        ("[hypotheses]\ncolour = 1\n", "hypotheses.colour", "unknown key"),
        ("[weather]\nx = 1\n", "weather", "unknown section"),
        ("hypotheses = 3\n", "hypotheses", "table"),
    ],
)
def test_bad_config_names_the_key(tmp_path: Path, text: str, key: str, match: str):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=match) as info:
        load_config(f)
    assert info.value.key == key
    assert str(f) in str(info.value)
    assert f"[{key}]" in str(info.value)
    assert info.value.exit_code == EXIT_CONFIG


def test_missing_and_invalid_toml(tmp_path: Path):
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "nope.toml")
    f = tmp_path / "x.toml"
    f.write_text("[hypotheses\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(f)


def test_overrides():
    assert parse_override("hypotheses.count=81") == ("hypotheses.count", 81)
    assert parse_override("alignment.time_source=log") == ("alignment.time_source", "log")
    assert parse_override("init.b = 'auto'") == ("init.b", "auto")
    with pytest.raises(ConfigError, match=r"section\.key=value"):
        parse_override("hypotheses.count")
    with pytest.raises(ConfigError, match="unknown key"):
        Config().with_overrides({"hypotheses.size": 3})
    with pytest.raises(ConfigError, match=r"section\.key"):
        Config().with_overrides({"count": 3})
    with pytest.raises(ConfigError, match="integer"):
        Config().with_overrides({"hypotheses.count": "many"})
