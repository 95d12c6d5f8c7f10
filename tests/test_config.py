"""Configuration validation: every bad case names file, key, value and condition; CLI exits 2."""

import copy
import subprocess
import sys

import pytest

from flexbeam import ConfigError, load_config, parse_config
from conftest import CONFIGS

BAD = [
    (("stage", "mass"), -1.0, "stage.mass = -1.0: must be > 0"),
    (("stage", "mass"), 0, "stage.mass = 0: must be > 0"),
    (("beam", "length"), 0.0, "beam.length = 0.0: must be > 0"),
    (("beam", "youngs_modulus"), -7e10, "beam.youngs_modulus = -70000000000.0: must be > 0"),
    (("stage", "force_constant"), "45", "stage.force_constant = '45': must be a number"),
    (("model", "modes"), 0, "model.modes = 0: must be >= 1"),
    (("model", "modes"), 1.5, "model.modes = 1.5: must be an integer"),
    (("disturbance", "bound"), 10.0, "disturbance.bound = 10.0: Assumption 1 needs d < u_M = 10.0"),
    (("disturbance", "bound"), 11.0, "Assumption 1 needs d < u_M"),
    (("reference_constraints", "tip_deflection"), [-0.005, 0.004],
     "reference_constraints.tip_deflection = [-0.005, 0.004]: X' must lie strictly inside X"),
    (("reference_constraints", "base_velocity"), [-2.0, 2.1], "X' must lie strictly inside X"),
    (("constraints", "base_position"), [0.45, -0.05], "must be [min, max] with min < max"),
    (("constraints", "base_position"), [0.0], "must have exactly 2 entries"),
    (("beam", "damping_ratios"), [0.01, -0.1], "every entry must be >= 0"),
    (("beam", "measured_frequencies"), [490.0, 72.5], "must be strictly increasing"),
    (("beam", "tip_mass"), True, "beam.tip_mass = True: must be a number"),
    (("stage", "colour"), "red", "stage.colour = 'red': unknown key"),
    (("inner", "gains"), [1.0, 2.0], "inner.gains = [1.0, 2.0]: must have exactly 4 entries"),
    (("inner", "estimator"), "luenberger",
     "inner.estimator = 'luenberger': must be one of differencing, kalman"),
    (("inner", "switching"), "relay",
     "inner.switching = 'relay': must be one of paper, one_step, none"),
    (("inner", "computation_delay"), 2, "inner.computation_delay = 2: must be 0 or 1"),
    (("inner", "computation_delay"), 0.5, "inner.computation_delay = 0.5"),
    (("inner", "estimator_modes"), 0, "inner.estimator_modes = 0: must be >= 1"),
    (("inner", "estimator_modes"), 30, "inner.estimator_modes = 30: must be >= model.modes"),
    (("inner", "estimator_mode_noise"), 0.0, "inner.estimator_mode_noise = 0.0: must be > 0"),
    (("inner", "estimator_mode_damping_limit"), -0.1,
     "inner.estimator_mode_damping_limit = -0.1: must be >= 0"),
    (("beam", "frequency_uncertainty"), [0.1, -0.05], "every entry must be >= 0"),
    (("beam", "frequency_uncertainty"), [0.6],
     "beam.frequency_uncertainty = [0.6]: every entry must be < 0.5"),
    (("beam", "tip_mass_uncertainty"), 1.5, "beam.tip_mass_uncertainty = 1.5: must be < 1"),
    # issue 12: magnitudes that overflowed the design, and rates that do not fit the periods
    (("stage", "force_constant"), 1e308, "stage.force_constant = 1e+308: must be at most 1e+15"),
    (("beam", "length"), 1e308, "must be at most 1e+15 in magnitude"),
    (("beam", "tip_mass"), 10 ** 300, "beam.tip_mass = '<integer of 301 digits>': must be at "
                                      "most 1e+15"),
    (("inner", "gains"), [1e308, 38.0, 12000.0, 150.0], "every entry must be at most 1e+15"),
    (("inner", "epsilon"), 1e308, "inner.epsilon = 1e+308: must be at most"),
    (("inner", "integrator_bound"), 1e308, "inner.integrator_bound = 1e+308: must be at most"),
    (("constraints", "base_position"), [-1e308, 1e308], "every entry must be at most 1e+15"),
    (("outer", "period"), 1e308, "outer.period = 1e+308: must be at most"),
    (("outer", "period"), 50.0, "outer.period = 50.0: must be <= 10 s"),
    (("inner", "sample_rate"), 5001.3, "inner.sample_rate = 5001.3: must be a whole multiple "
                                       "of the outer rate 1/outer.period = 50 Hz"),
    (("inner", "sample_rate"), 49.0, "must be a whole multiple of the outer rate"),
    (("inner", "spillover_modes"), 100000, "inner.spillover_modes = 100000: must be <= 40"),
]


def _set(d, path, value):
    for k in path[:-1]:
        d = d.setdefault(k, {})
    d[path[-1]] = value


@pytest.mark.parametrize("path,value,message", BAD)
def test_bad_values_raise_typed_error(raw_hiwin, path, value, message):
    d = copy.deepcopy(raw_hiwin)
    _set(d, path, value)
    with pytest.raises(ConfigError) as exc:
        parse_config(d, source="x.toml")
    assert message in str(exc.value)
    assert str(exc.value).startswith("x.toml: ")
    assert exc.value.key == ".".join(path)


def test_missing_and_unknown_sections(raw_hiwin):
    d = copy.deepcopy(raw_hiwin)
    del d["stage"]
    with pytest.raises(ConfigError, match=r"stage = None: missing section"):
        parse_config(d)
    d = copy.deepcopy(raw_hiwin)
    d["motor"] = {}
    with pytest.raises(ConfigError, match=r"motor = \{\}: unknown section"):
        parse_config(d)
    d = copy.deepcopy(raw_hiwin)
    del d["beam"]["length"]
    with pytest.raises(ConfigError, match=r"beam.length = None: missing key"):
        parse_config(d)


def test_shipped_configs_load():
    for p in sorted(CONFIGS.glob("*.toml")):
        cfg = load_config(p)
        assert cfg.modes >= 1 and cfg.source == str(p)


def test_file_errors(tmp_path):
    with pytest.raises(ConfigError, match="cannot be read"):
        load_config(tmp_path / "nope.toml")
    p = tmp_path / "broken.toml"
    p.write_text("[stage\nmass = 1")
    with pytest.raises(ConfigError, match="is not valid TOML"):
        load_config(p)


def _run_cli(*args):
    return subprocess.run([sys.executable, "-m", "flexbeam.cli", *args], capture_output=True,
                          text=True, timeout=120)


@pytest.mark.parametrize("path,value,message", BAD[:10] + BAD[-3:])
def test_cli_exit_code_2_without_traceback(raw_hiwin, tmp_path, path, value, message):
    import tomllib  # noqa: F401  (the file is written by hand below)

    d = copy.deepcopy(raw_hiwin)
    _set(d, path, value)
    f = tmp_path / "bad.toml"
    f.write_text(_to_toml(d))
    r = _run_cli("model", str(f))
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert message.split(": ", 1)[-1] in r.stderr and str(f) in r.stderr


def test_cli_bad_argument_exit_2():
    r = _run_cli("model", str(CONFIGS / "hiwin-switching.toml"), "--modes", "0")
    assert r.returncode == 2 and "--modes = 0: must be >= 1" in r.stderr
    assert "Traceback" not in r.stderr


def _to_toml(d) -> str:
    """Tiny TOML writer for the test (tables of scalars and lists)."""
    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v + '"'
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(v)
    out = []
    for sec, table in d.items():
        out.append(f"[{sec}]")
        out += [f"{k} = {val(v)}" for k, v in table.items()]
    return "\n".join(out) + "\n"


def test_config_error_survives_pickling():
    """A worker process's ConfigError reaches the parent intact (not a TypeError)."""
    import pickle

    e = ConfigError("a.toml", "stage.mass", -1.0, "must be > 0")
    back = pickle.loads(pickle.dumps(e))
    assert type(back) is ConfigError and str(back) == str(e)
    assert (back.source, back.key, back.value, back.condition) == (
        "a.toml", "stage.mass", -1.0, "must be > 0")


def test_negative_zero_is_zero(raw_hiwin):
    """``integrator_bound = -0.0`` once gave a traceback: it is read as 0."""
    import math

    d = copy.deepcopy(raw_hiwin)
    d["inner"]["integrator_bound"] = -0.0
    cfg = parse_config(d, source="x.toml")
    assert cfg.inner.integrator_bound == 0.0
    assert math.copysign(1.0, cfg.inner.integrator_bound) == 1.0


def test_invalid_utf8_and_directories_are_config_errors(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_bytes(b"[stage]\nmass = 15.0 # \xff\xfe\n")
    with pytest.raises(ConfigError, match="cannot be read"):
        load_config(p)
    with pytest.raises(ConfigError, match="cannot be read"):
        load_config(tmp_path)
