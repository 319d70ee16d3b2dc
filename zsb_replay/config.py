"""Configuration: defaults, TOML loading, validation, and the commented default file.

One file on purpose: the dataclasses, their TOML loading and validation and the commented
default file describe the same keys; split, each key would be spread over three files.

The configuration is a small tree of frozen dataclasses. It is read from a TOML file
(``--config FILE``), optionally patched with ``--set section.key=value`` overrides, and
validated as a whole: an unknown key, a wrong type or an impossible value raises
:class:`~zsb_replay.errors.ConfigError` naming the key.

Every default is argued from physics in :data:`DEFAULT_TOML`, which ``zsb-replay config``
prints.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from .errors import ConfigError

__all__ = [
    "BOUNDS",
    "DEFAULT_TOML",
    "AlignmentConfig",
    "Config",
    "FilterConfig",
    "HypothesesConfig",
    "InitConfig",
    "IsaConfig",
    "MeasurementConfig",
    "ProcessNoiseConfig",
    "TuneConfig",
    "check_config",
    "load_config",
    "parse_override",
]

TimeSource = Literal["header", "log"]
TuneMethod = Literal["ml", "cv", "ml-cv"]
FilterForm = Literal["moving", "paper"]


@dataclass(frozen=True)
class FilterConfig:
    """Which form of the ZSB filter runs (algorithm.md §2, §6).

    Attributes:
        form: ``"moving"`` (the generalised ZSB with a moving node set, the default) or
            ``"paper"`` (the paper's exact recursion on a fixed grid, the reference).
        node_span: Half-width of the moving node set, in standard deviations of a.
    """

    form: FilterForm = "moving"
    node_span: float = 4.0


@dataclass(frozen=True)
class HypothesesConfig:
    """The candidate scale-factor errors: the moving form's nodes, the paper form's grid.

    Attributes:
        a_min: Smallest scale-factor error allowed (dimensionless, dT/T).
        a_max: Largest (dimensionless).
        count: Number of nodes (moving form: spread over +-node_span sigma of a, inside
            [a_min, a_max]) or of evenly spaced candidates on [a_min, a_max] (paper form).
    """

    a_min: float = -0.05
    a_max: float = 0.05
    count: int = 15


@dataclass(frozen=True)
class ProcessNoiseConfig:
    """Random-walk intensities of the scale factor a and the bias b (algorithm.md §1).

    Attributes:
        q_a_per_m: Variance of a added per metre flown horizontally (1/m).
        q_a_per_s: Variance of a added per second (1/s).
        q_b_per_m: Variance of b added per metre flown horizontally (m^2/m).
        q_b_per_s: Variance of b added per second (m^2/s).
    """

    q_a_per_m: float = 1.0e-9
    q_a_per_s: float = 2.5e-8
    q_b_per_m: float = 6.4e-4
    q_b_per_s: float = 0.0178


@dataclass(frozen=True)
class MeasurementConfig:
    """Sensor noise and the scale reference.

    Attributes:
        baro_var: Baro noise variance R_o (m^2).
        gps_var: GPS vertical variance R_ref (m^2) for fixes that carry no accuracy.
        use_gps_covariance: Use each fix's own vertical variance when the log has one.
        h0: Altitude (m) the baro scale is referenced to, or ``"auto"``: 0 m for a baro
            altitude that is ISA pressure altitude, the GPS altitude at the baro's zero for
            a baro logged relative to the ground.
        nis_gate: Innovation gate: a fix whose normalised innovation squared exceeds this
            is not used (0 = off). For receivers that report stuck or jumping altitudes.
        reacquire_fixes: Gated fixes in a row that, agreeing with each other, re-initialise
            the bias (moving form; 0 = never).
        gps_tau_s: Time constant of the correlated part of the GPS altitude error (s).
        gps_correlated_share: Share of the GPS variance that is correlated, in [0, 1), or
            ``"auto"``: 0 or 0.8, whichever the flight's likelihood prefers.
    """

    baro_var: float = 0.25
    gps_var: float = 6.25
    use_gps_covariance: bool = True
    h0: float | Literal["auto"] = "auto"
    nis_gate: float = 25.0
    reacquire_fixes: int = 5
    gps_tau_s: float = 30.0
    gps_correlated_share: float | Literal["auto"] = "auto"


@dataclass(frozen=True)
class InitConfig:
    """Initial state of the filter.

    Attributes:
        a: Initial scale-factor error (dimensionless).
        b: Initial bias (m), or ``"auto"``: taken from the first fix.
        p_b: Initial bias variance (m^2).
        p_a: Initial variance of a (dimensionless^2, moving form), or ``"auto"``: the
            variance (a_max - a_min)^2 / 12 of a uniform prior on the bounds.
    """

    a: float = 0.0
    b: float | Literal["auto"] = "auto"
    p_b: float = 100.0
    p_a: float | Literal["auto"] = "auto"


@dataclass(frozen=True)
class AlignmentConfig:
    """How the baro and GPS streams are put on one time axis.

    Attributes:
        time_source: ``"header"`` (message header stamp) or ``"log"`` (receive time).
        gps_delay_s: Latency of the GPS altitude (s); fix times are shifted back by it.
        max_vertical_speed_m_s: A baro sample whose altitude departs from the median of its
            neighbours by more than this speed times the time to its nearest neighbour
            (plus :data:`~zsb_replay.align.BARO_SPIKE_FLOOR_M`) is rejected as corrupt
            (m/s).
        max_gap_s: A stretch longer than this (s) with no baro sample at all is a logger
            gap: it splits the log into segments (separate flights, a logger restart),
            and the filter restarts in each segment from its first fix.
    """

    time_source: TimeSource = "header"
    gps_delay_s: float = 0.0
    max_vertical_speed_m_s: float = 150.0
    max_gap_s: float = 600.0


@dataclass(frozen=True)
class TuneConfig:
    """Learning the noise levels and GPS delay from the log (algorithm.md §9, §10).

    Attributes:
        enabled: Tune before the replay (``--tune`` / ``--no-tune``).
        method: ``"ml"`` (maximum likelihood), ``"cv"`` (internal outage cross-validation)
            or ``"ml-cv"`` (the cross-validated choice among the defaults, the ML fit, their
            midpoint and the structure-function fit).
        max_fixes: At most this many fixes are used for tuning (every k-th).
        max_evals: Budget of filter runs of each search.
        cv_windows: Internal cross-validation windows.
        cv_window_s: Their length (s), shrunk to fit short flights.
        fit_delay: Also learn the GPS delay: measured from the baro/GPS vertical rates on
            every log, searched by the likelihood too on a baro sampled at <= 0.5 s.
        fit_speed: Also learn the baro's speed term c V^2 (a static-pressure error growing
            with the squared ground speed), measured from the fixes like the delay.
        min_span_s: Flights whose GPS span is shorter are not tuned (too short to hold
            cross-validation outages); the configured values are used.
        cv_margin: ``ml-cv`` keeps the defaults unless another candidate's cross-validation
            RMS is lower by this share (no margin when the defaults' NIS mean on the
            tuning fixes is outside [0.5, 2]: they do not fit the log).
        cv_folds: Interleaved sets of cross-validation windows (one filter run each, the
            RMS pooled): more withheld outages, a steadier score.
        moments: ``ml-cv`` also offers the structure-function (method of moments) fit of
            the GPS error and drift as a candidate.
    """

    enabled: bool = True
    method: TuneMethod = "ml-cv"
    max_fixes: int = 1200
    max_evals: int = 30
    cv_windows: int = 6
    cv_window_s: float = 600.0
    fit_delay: bool = True
    fit_speed: bool = True
    min_span_s: float = 300.0
    cv_margin: float = 0.05
    cv_folds: int = 2
    moments: bool = True


@dataclass(frozen=True)
class IsaConfig:
    """Reference values of the ISA pressure-altitude formula (algorithm.md §1).

    Attributes:
        p0_pa: Reference pressure (Pa).
        t0_k: Reference temperature (K).
        lapse_k_per_m: Temperature lapse rate (K/m).
        r_j_per_kg_k: Specific gas constant of dry air (J/(kg K)).
        g_m_per_s2: Gravity (m/s^2).
    """

    p0_pa: float = 101325.0
    t0_k: float = 288.15
    lapse_k_per_m: float = 0.0065
    r_j_per_kg_k: float = 287.05287
    g_m_per_s2: float = 9.80665


@dataclass(frozen=True)
class Config:
    """The whole effective configuration of one replay."""

    filter: FilterConfig = field(default_factory=FilterConfig)
    hypotheses: HypothesesConfig = field(default_factory=HypothesesConfig)
    process_noise: ProcessNoiseConfig = field(default_factory=ProcessNoiseConfig)
    measurement: MeasurementConfig = field(default_factory=MeasurementConfig)
    init: InitConfig = field(default_factory=InitConfig)
    alignment: AlignmentConfig = field(default_factory=AlignmentConfig)
    tune: TuneConfig = field(default_factory=TuneConfig)
    isa: IsaConfig = field(default_factory=IsaConfig)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Return the configuration as plain nested dicts (JSON/TOML-ready)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], source: Path | None = None) -> Config:
        """Build and validate a configuration from a nested mapping (a parsed TOML file).

        Missing sections and keys take their defaults.

        Args:
            data: ``{section: {key: value}}``.
            source: The file the mapping came from, for error messages.

        Returns:
            The validated configuration.

        Raises:
            ConfigError: Unknown section or key, wrong type, or impossible value.
        """
        sections: dict[str, Any] = {}
        known = {f.name: f for f in dataclasses.fields(cls)}
        for name, value in data.items():
            if name not in known:
                raise ConfigError(
                    f"unknown section{_did_you_mean(name, known)}; known sections are "
                    f"{', '.join(known)}",
                    key=name,
                    source=source,
                )
            if not isinstance(value, Mapping):
                raise ConfigError("must be a table of keys", key=name, source=source)
            section_type = _SECTION_TYPES[name]
            sections[name] = _build_section(name, section_type, value, source)
        config = cls(**sections)
        config.validate(source)
        return config

    def with_overrides(self, overrides: Mapping[str, Any], source: Path | None = None) -> Config:
        """Return a copy with dotted-key overrides applied (``{"hypotheses.count": 81}``).

        Raises:
            ConfigError: A key is not of the form ``section.key`` or is unknown/invalid.
        """
        data = self.to_dict()
        for dotted, value in overrides.items():
            section, _, key = dotted.partition(".")
            if not key or section not in data:
                raise ConfigError(
                    "override keys are written section.key, for example hypotheses.count",
                    key=dotted,
                )
            if key not in data[section]:
                raise ConfigError(
                    f"unknown key{_did_you_mean(key, data[section])}; [{section}] has "
                    f"{', '.join(data[section])}",
                    key=dotted,
                )
            data[section][key] = value
        return Config.from_mapping(data, source)

    def validate(self, source: Path | None = None) -> None:
        """Check every value is possible.

        Raises:
            ConfigError: Naming the first offending key.
        """
        problems = self.problems(source)
        if problems:
            raise problems[0]

    def problems(self, source: Path | None = None) -> list[ConfigError]:
        """Every impossible value, in the order :meth:`validate` checks them.

        Args:
            source: The file the values came from, for the messages.

        Returns:
            One error per offending key (empty when the configuration is valid).
        """
        found: list[ConfigError] = []

        def fail(key: str, message: str) -> None:
            found.append(ConfigError(message, key=key, source=source))

        hyp = self.hypotheses
        if hyp.count < 1:
            fail("hypotheses.count", f"must be at least 1, got {hyp.count}")
        if hyp.count > 1 and not hyp.a_min < hyp.a_max:
            fail("hypotheses.a_min", f"must be below a_max ({hyp.a_min} >= {hyp.a_max})")
        if hyp.count == 1 and hyp.a_min > hyp.a_max:
            fail("hypotheses.a_min", f"must not exceed a_max ({hyp.a_min} > {hyp.a_max})")
        if hyp.a_min <= -1.0:
            fail("hypotheses.a_min", f"must be above -1 (1 + a > 0), got {hyp.a_min}")
        for name in ("q_a_per_m", "q_a_per_s", "q_b_per_m", "q_b_per_s"):
            if getattr(self.process_noise, name) < 0:
                fail(f"process_noise.{name}", "is a variance rate and cannot be negative")
        meas = self.measurement
        if meas.baro_var < 0:
            fail("measurement.baro_var", "is a variance and cannot be negative")
        if meas.gps_var <= 0:
            fail("measurement.gps_var", "is a variance and must be positive")
        if meas.nis_gate < 0:
            fail("measurement.nis_gate", "must be 0 (off) or a positive NIS threshold")
        if meas.reacquire_fixes < 0:
            fail("measurement.reacquire_fixes", "must be 0 (never) or a number of fixes")
        if meas.gps_tau_s <= 0:
            fail("measurement.gps_tau_s", "is a time constant and must be positive")
        share = meas.gps_correlated_share
        if share != "auto" and not 0.0 <= share < 1.0:
            fail("measurement.gps_correlated_share", 'must be in [0, 1) or "auto"')
        form: str = self.filter.form  # a Literal by type, any string when read from TOML
        if form not in ("moving", "paper"):
            fail("filter.form", f"must be 'moving' or 'paper', got {form!r}")
        if not self.filter.node_span > 0:
            fail("filter.node_span", "must be positive (standard deviations of a)")
        if self.init.p_a != "auto" and not self.init.p_a >= 0:
            fail("init.p_a", 'is a variance and cannot be negative (or "auto")')
        if self.init.p_b < 0:
            fail("init.p_b", "is a variance and cannot be negative")
        if not self.init.a > -1.0:
            fail("init.a", f"must be above -1 (1 + a > 0), got {self.init.a}")
        time_source: str = self.alignment.time_source  # as form above
        if time_source not in ("header", "log"):
            fail("alignment.time_source", "must be 'header' or 'log'")
        if not self.alignment.max_gap_s > 0:
            fail("alignment.max_gap_s", f"must be positive, got {self.alignment.max_gap_s}")
        tune = self.tune
        method: str = tune.method  # as form above
        if method not in ("ml", "cv", "ml-cv"):
            fail("tune.method", f"must be 'ml', 'cv' or 'ml-cv', got {method!r}")
        if tune.max_fixes < 10:
            fail("tune.max_fixes", f"must be at least 10, got {tune.max_fixes}")
        if tune.max_evals < 1:
            fail("tune.max_evals", f"must be at least 1, got {tune.max_evals}")
        if tune.cv_windows < 1:
            fail("tune.cv_windows", f"must be at least 1, got {tune.cv_windows}")
        if not tune.cv_window_s > 0:
            fail("tune.cv_window_s", "must be positive (s)")
        if tune.min_span_s < 0:
            fail("tune.min_span_s", "cannot be negative (s)")
        if not 0.0 <= tune.cv_margin < 1.0:
            fail("tune.cv_margin", f"must be in [0, 1), got {tune.cv_margin}")
        if tune.cv_folds < 1:
            fail("tune.cv_folds", f"must be at least 1, got {tune.cv_folds}")
        isa = self.isa
        for name in ("p0_pa", "t0_k", "lapse_k_per_m", "r_j_per_kg_k", "g_m_per_s2"):
            if not getattr(isa, name) > 0:
                fail(f"isa.{name}", "must be positive")
        # Then the sane bounds of every numeric key (:data:`BOUNDS`).
        data = self.to_dict()
        for dotted, (low, high) in BOUNDS.items():
            section, _, key = dotted.partition(".")
            value = data[section][key]
            if isinstance(value, str):  # "auto"
                continue
            if isinstance(value, float) and not math.isfinite(value):
                fail(dotted, f"must be finite, got {value!r}")
            if (low is not None and value < low) or (high is not None and value > high):
                lo = "-inf" if low is None else f"{low:g}"
                hi = "inf" if high is None else f"{high:g}"
                fail(dotted, f"must lie in [{lo}, {hi}], got {value!r}")
        # One message per key: a value both impossible and out of bounds is named once.
        seen: set[str | None] = set()
        unique = []
        for err in found:
            if err.key not in seen:
                seen.add(err.key)
                unique.append(err)
        return unique

    @property
    def h0_is_auto(self) -> bool:
        """Whether the scale reference h0 is chosen from the log (``h0 = "auto"``)."""
        return self.measurement.h0 == "auto"


#: Inclusive bounds of every numeric key: ``"section.key": (low, high)`` (None = open).
#: Nothing a user types reaches an allocation or an integer conversion unchecked; add a
#: row here with every new numeric key. The physics behind each bound:
BOUNDS: dict[str, tuple[float | None, float | None]] = {
    # One hypothesis per candidate: memory and time grow with count (and m^2 for the IMM);
    # 1001 candidates on +-5 % is a 1e-4 spacing, far finer than any real effect.
    "hypotheses.count": (1, 1001),
    # 1 + a > 0; |a| = 0.5 is a 150 K error of the mean column temperature.
    "hypotheses.a_min": (-0.5, 0.5),
    "hypotheses.a_max": (-0.5, 0.5),
    # Variance rates: 1 per s (a) or 1e4 m^2 per s (b) is already a free-running estimate.
    "process_noise.q_a_per_m": (0.0, 1.0),
    "process_noise.q_a_per_s": (0.0, 1.0),
    "process_noise.q_b_per_m": (0.0, 1.0e4),
    "process_noise.q_b_per_s": (0.0, 1.0e4),
    # Variances of metres-scale sensors: (1 km)^2 is no measurement at all.
    "measurement.baro_var": (0.0, 1.0e6),
    "measurement.gps_var": (1.0e-12, 1.0e6),
    "measurement.h0": (-1000.0, 60000.0),  # the baro's altitude band (algorithm.md §11)
    "measurement.nis_gate": (0.0, 1.0e6),
    "init.a": (-0.5, 0.5),
    "init.b": (-1.0e5, 1.0e5),
    "init.p_b": (0.0, 1.0e10),
    # A GPS latency is milliseconds to a second or two; a minute is a wrong clock.
    "alignment.gps_delay_s": (-60.0, 60.0),
    # Faster than any balloon burst (50-80 m/s) or hobby rocket this tool is meant for;
    # below 1 m/s a hovering vehicle's baro noise would be rejected.
    "alignment.max_vertical_speed_m_s": (1.0, 1000.0),
    # The estimator's keys: nodes within +-20 sigma of a; re-acquisition after up to 1000
    # gated fixes; a GPS error time constant from 10 ms to a day.
    "filter.node_span": (0.5, 20.0),
    "measurement.reacquire_fixes": (0, 1000),
    "measurement.gps_tau_s": (0.01, 86400.0),
    # A logger gap: from a hundredth of a second to a year.
    "alignment.max_gap_s": (0.01, 3.2e7),
    # The ISA constants of Earth, with room for a deliberately odd reference.
    "isa.p0_pa": (1000.0, 200000.0),
    "isa.t0_k": (100.0, 400.0),
    "isa.lapse_k_per_m": (1.0e-6, 0.1),
    "isa.r_j_per_kg_k": (100.0, 1000.0),
    "isa.g_m_per_s2": (1.0, 30.0),
}

_SECTION_TYPES: dict[str, type[Any]] = {
    "filter": FilterConfig,
    "hypotheses": HypothesesConfig,
    "process_noise": ProcessNoiseConfig,
    "measurement": MeasurementConfig,
    "init": InitConfig,
    "alignment": AlignmentConfig,
    "tune": TuneConfig,
    "isa": IsaConfig,
}

# Keys that accept the string "auto" beside a number.
_AUTO_KEYS = {
    ("measurement", "h0"),
    ("measurement", "gps_correlated_share"),
    ("init", "b"),
    ("init", "p_a"),
}


def _build_section(
    section: str, section_type: type[Any], values: Mapping[str, Any], source: Path | None
) -> Any:
    fields = {f.name: f for f in dataclasses.fields(section_type)}
    kwargs: dict[str, Any] = {}
    for key, value in values.items():
        dotted = f"{section}.{key}"
        if key not in fields:
            raise ConfigError(
                f"unknown key{_did_you_mean(key, fields)}; [{section}] has {', '.join(fields)}",
                key=dotted,
                source=source,
            )
        default = fields[key].default
        kwargs[key] = _coerce(dotted, (section, key) in _AUTO_KEYS, default, value, source)
    return section_type(**kwargs)


def _coerce(dotted: str, allow_auto: bool, default: Any, value: Any, source: Path | None) -> Any:
    if allow_auto and value == "auto":
        return "auto"
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"must be true or false, got {value!r}", key=dotted, source=source)
        return value
    if isinstance(default, int) and not isinstance(default, bool):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"must be an integer, got {value!r}", key=dotted, source=source)
        return value
    if isinstance(default, float) or allow_auto:
        if isinstance(value, bool) or not isinstance(value, int | float):
            expected = 'a number or "auto"' if allow_auto else "a number"
            raise ConfigError(f"must be {expected}, got {value!r}", key=dotted, source=source)
        if not math.isfinite(value):
            raise ConfigError(f"must be finite, got {value!r}", key=dotted, source=source)
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(f"must be a string, got {value!r}", key=dotted, source=source)
        return value
    raise ConfigError(f"unsupported value {value!r}", key=dotted, source=source)  # pragma: no cover


def load_config(path: Path | None = None, overrides: Mapping[str, Any] | None = None) -> Config:
    """Load the configuration from a TOML file (or the defaults) and apply overrides.

    Args:
        path: A TOML file, or None for the defaults.
        overrides: Dotted-key overrides, applied after the file.

    Returns:
        The validated configuration.

    Raises:
        ConfigError: The file is missing, not TOML, or holds an invalid value.
    """
    config = Config()
    if path is not None:
        config = Config.from_mapping(_read_toml(path), source=path)
    if overrides:
        config = config.with_overrides(overrides, source=path)
    return config


def check_config(path: Path) -> list[ConfigError]:
    """Every problem of a TOML config file at once (``zsb-replay config --check``).

    Unlike :func:`load_config`, which stops at the first, this collects one error per
    unknown section, unknown key (each with a did-you-mean where a known name is close),
    wrong type and impossible value. The values that are valid are checked together
    (``a_min < a_max``) with the defaults standing in for the invalid ones.

    Args:
        path: The TOML file.

    Returns:
        The errors (empty when the file is a valid configuration). A file that cannot be
        read or is not TOML gives that one error.
    """
    try:
        data = _read_toml(path)
    except ConfigError as exc:
        return [exc]
    found: list[ConfigError] = []
    known = {f.name for f in dataclasses.fields(Config)}
    sections: dict[str, Any] = {}
    for name, values in data.items():
        if name not in known:
            found.append(
                ConfigError(
                    f"unknown section{_did_you_mean(name, known)}; known sections are "
                    f"{', '.join(_SECTION_TYPES)}",
                    key=name,
                    source=path,
                )
            )
            continue
        if not isinstance(values, Mapping):
            found.append(ConfigError("must be a table of keys", key=name, source=path))
            continue
        good: dict[str, Any] = {}
        for key, value in values.items():
            try:
                _build_section(name, _SECTION_TYPES[name], {key: value}, path)
            except ConfigError as exc:
                found.append(exc)
            else:
                good[key] = value
        sections[name] = _build_section(name, _SECTION_TYPES[name], good, path)
    return found + Config(**sections).problems(path)


def _did_you_mean(name: str, known: Iterable[str]) -> str:
    """`` (did you mean 'count'?)`` when a known name is close to ``name``, else ``""``."""
    import difflib

    close = difflib.get_close_matches(name, list(known), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _read_toml(path: Path) -> dict[str, Any]:
    """The parsed TOML of a config file.

    Raises:
        ConfigError: Not a regular file, missing, unreadable or not TOML.
    """
    import stat

    try:
        mode = path.stat().st_mode
    except OSError:
        mode = stat.S_IFREG  # reported below, by the read
    if not stat.S_ISREG(mode):  # a FIFO would block, a device never end
        raise ConfigError("config file is not a regular file", source=path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError("config file not found", source=path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read config file: {exc}", source=path) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", source=path) from None


def parse_override(text: str) -> tuple[str, Any]:
    """Parse one ``section.key=value`` override; the value is read as a TOML value.

    A value that is not valid TOML (``time_source=log``) is taken as a string.

    Raises:
        ConfigError: No ``=`` in the text.
    """
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError("overrides are written section.key=value", key=text)
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key.strip(), value


DEFAULT_TOML = """\
# zsb-replay configuration. Every key is optional; these are the defaults.
# Use with: zsb-replay LOG -o OUT.parquet --config this-file.toml

[filter]
# "moving": the generalised ZSB (docs/algorithm.md §6), the default. It carries the joint
# Gaussian of (a, b) between fixes and places its nodes at +-node_span sigma of a around the
# estimate, so the scale factor is really estimated and its variance is a posterior variance.
# "paper": the paper's exact recursion (§2) on a fixed grid, kept as the reference: with
# physical q_a its transition prior pins a to one candidate (zsb-replay then warns).
form = "moving"
node_span = 4.0     # nodes span +-4 sigma of a (rescaled so the discrete prior has unit variance)

[hypotheses]
# Scale-factor errors a = dT/T (dimensionless) allowed: [a_min, a_max]. 1 % of scale error is
# about 3 K of mean-column temperature deviation from ISA; +-5 % covers +-15 K, the usual
# spread of real days around the standard atmosphere.
a_min = -0.05
a_max = 0.05
# Moving form: the number of nodes (9 suffice on the simulations, 5 do not; 15 leaves room
# for a sharp likelihood on big climbs). Paper form: evenly spaced candidates on
# [a_min, a_max] (41 gives its 0.25 % spacing).
count = 15

[process_noise]
# Random-walk variance added between two GPS fixes: Q = q_per_m * distance + q_per_s * time.
# a: the column temperature changes by about 3 K (1 %) per hour and 1 % per 100 km.
q_a_per_m = 1.0e-9  # 1/m   ((0.01)^2 per 100 km)
q_a_per_s = 2.5e-8  # 1/s   ((0.0095)^2 per hour)
# b: surface pressure drifts about 1 hPa (8 m) per hour (PX4's baro bias noise,
# 0.13 m/sqrt(s)) and about 1 hPa per 100 km of horizontal gradient.
q_b_per_m = 6.4e-4  # m^2/m ((8 m)^2 per 100 km)
q_b_per_s = 0.0178  # m^2/s ((8 m)^2 per hour)
# (Paper form only: with these values sqrt(Q_a) between fixes is far below its grid spacing,
# so its transition prior keeps a on its candidate; zsb-replay warns and names both numbers.)

[measurement]
baro_var = 0.25     # m^2, baro noise R_o: 0.5 m 1-sigma (sensor noise plus dynamic pressure)
gps_var = 6.25      # m^2, GPS vertical R_ref when a fix carries no accuracy: 2.5 m 1-sigma
use_gps_covariance = true  # use each fix's own vertical variance where the log has one
# Altitude (m) the baro scale is referenced to. "auto": 0 m for ISA pressure altitude,
# the GPS altitude at the baro's zero point for a baro logged relative to the ground.
h0 = "auto"
# GPS altitude errors are correlated over tens of seconds to minutes (satellite geometry,
# multipath): a share of R_ref is a first-order Gauss-Markov error with time constant tau
# (docs/algorithm.md §8), the rest white. Treating it all as white makes the filter
# overconfident at 5-10 Hz and lets it follow the GPS wander. The likelihood of the real
# flights in shared/real_logs (copter, PX4, glider, paragliders: 7 logs) is highest with a
# share of 0.7-0.9 on every one and tau of 10-600 s (median 30 s); README, "Correlated GPS
# error", has the table. But a simulated (white) GPS filtered as correlated is far worse than
# the other way round, so "auto" runs the flight with share 0 and 0.8 and keeps the one of
# higher likelihood (docs/algorithm.md §9). A number in [0, 1) fixes it; 0 = white.
gps_tau_s = 30.0
gps_correlated_share = "auto"
# Innovation gate: a fix whose NIS (chi-square(1) when consistent) exceeds this is not used;
# 25 is 5 sigma (a consistent filter gates 1 fix in 1.7 million). 0 = off.
nis_gate = 25.0
# Re-acquisition: this many gated fixes in a row that agree with each other (all within
# 3 sigma of their mean) mean the filter, not the GPS, is wrong (a baro step, a datum change):
# the bias is re-initialised from them. 0 = never.
reacquire_fixes = 5

[init]
a = 0.0             # initial scale-factor error
b = "auto"          # initial bias (m), or "auto": from the first fix
p_b = 100.0         # m^2, initial bias variance: 10 m 1-sigma
# Initial variance of a (moving form): "auto" is that of a uniform prior on [a_min, a_max],
# (a_max - a_min)^2 / 12 = 8.3e-4 (2.9 % 1-sigma) with the defaults.
p_a = "auto"

[alignment]
time_source = "header"  # "header": message header stamp; "log": receive (log) time
gps_delay_s = 0.0       # s, GPS altitude latency: fix times are shifted back by it (|.| <= 60)
# m/s: a baro sample that departs from the median of its neighbours by more than this
# speed times the time to its nearest neighbour, plus 10 m, is rejected as corrupt (one
# flipped byte, one sample 500 m off). 150 m/s is above a balloon's burst descent (50-80
# m/s) and a light rocket's climb, while one corrupt sample at 10 Hz is caught from 25 m.
max_vertical_speed_m_s = 150.0
# s: a stretch this long with no baro sample at all is a logger gap (two flights in one
# file, a logger restart): the log is split into segments there and the filter restarts
# in each from its first fix. A GPS outage (baro logged, no fix) never splits. 10 minutes:
# longer than any pause within a flight, and b drifts by about 3 m (q_b_per_s) meanwhile.
max_gap_s = 600.0

[tune]
# Learn the noise levels (q_b, q_a, the GPS noise scale, tau, the correlated share) and the
# GPS delay from the log before the replay (docs/algorithm.md §9, §10; README "Tuning").
# "ml-cv": the cross-validated choice among the defaults, the maximum-likelihood fit, their
# midpoint and the GPS-minus-baro structure-function fit (the default, chosen by measurement
# on the real flights: README "Tuning");
# "ml": the maximum-likelihood fit; "cv": the values that bridge GPS outages withheld
# inside the data best.
enabled = true
method = "ml-cv"
max_fixes = 1200     # tuning runs on at most this many fixes (every k-th)
max_evals = 30       # filter runs per search
cv_windows = 6       # internal cross-validation outages per fold ...
cv_window_s = 600.0  # ... of this length (s), shrunk to fit short flights
cv_folds = 2         # interleaved sets of those windows, one filter run each
fit_delay = true     # also learn alignment.gps_delay_s, within [-3, 2] s
fit_speed = true     # also learn the baro's speed term c V^2 (static-pressure error)
min_span_s = 300.0   # flights with a shorter GPS span are not tuned
cv_margin = 0.05     # ml-cv keeps the defaults unless a fit bridges 5 % better (no margin
                     # when the defaults' NIS mean is outside [0.5, 2]: they do not fit)
moments = true       # ml-cv also tries the GPS-minus-baro structure-function fit

[isa]
# ISA troposphere: H = (t0 / L) * (1 - (P / p0) ** (R * L / g))
p0_pa = 101325.0
t0_k = 288.15
lapse_k_per_m = 0.0065
r_j_per_kg_k = 287.05287
g_m_per_s2 = 9.80665
"""
