"""What a robustness campaign samples: the spec (TOML ``[campaign]``) and the seeded cases."""

from __future__ import annotations

import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..config import ConfigError

__all__ = ["CampaignSpec", "Case", "load_spec", "spec_from_dict", "sample_case",
           "check_spec_against_config", "DISTURBANCE_SHAPES"]

#: Disturbance shapes a campaign draws from.
DISTURBANCE_SHAPES = ("none", "constant", "random", "sine", "square", "adversarial")


@dataclass(frozen=True)
class CampaignSpec:
    r"""The uncertain quantities of a campaign and their ranges (uniform unless stated).

    Attributes
    ----------
    duration : float
        Seconds simulated per case (one move from ``start`` to ``target``).
    shapes : tuple of str
        Disturbance shapes, drawn with equal probability (:data:`DISTURBANCE_SHAPES`).
    level : (float, float)
        Disturbance amplitude as a multiple of the bound :math:`d` (``1`` = the certified
        level); values above 1 break Assumption 1 on purpose.
    frequency : (float, float)
        Frequency of the sine and square shapes (Hz).
    frequency_mismatch : float
        Each truth mode's frequency is the model's times :math:`1 + \delta_i`,
        :math:`|\delta_i| \le` this.
    coulomb_friction : (float, float)
        :math:`F_c` of the truth plant (N).
    tip_mass_scale : (float, float)
        Tip mass of the truth beam as a multiple of the model's.
    sensor_resolution : (float, float)
        Encoder quantum (m).
    position_noise : (float, float)
        Standard deviation of the position noise (m); the velocities, by differencing at
        the inner rate, carry :math:`\sqrt2\,\sigma/\Delta t` of it.
    start, target : (float, float)
        Start (at rest) and target of the tip (m), inside X'.
    assumed_mismatch : float
        Relative frequency and tip-mass error still counted as "the model matches" (default
        0: only an exact model does).
    truth_modes : int or None
        Modes of the truth plant (default the config's ``[simulation] truth_modes``); ``1``
        makes the truth the certificate's model up to the mismatch.
    """

    duration: float = 1.5
    shapes: tuple[str, ...] = DISTURBANCE_SHAPES[1:]
    level: tuple[float, float] = (0.0, 1.5)
    frequency: tuple[float, float] = (1.0, 25.0)
    frequency_mismatch: float = 0.10
    coulomb_friction: tuple[float, float] = (0.0, 10.0)
    tip_mass_scale: tuple[float, float] = (0.9, 1.1)
    sensor_resolution: tuple[float, float] = (0.1e-6, 1.0e-6)
    position_noise: tuple[float, float] = (0.0, 0.5e-6)
    start: tuple[float, float] = (0.0, 0.4)
    target: tuple[float, float] = (0.0, 0.4)
    truth_modes: int | None = None
    assumed_mismatch: float = 0.0

    def as_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


_RANGES = ("level", "frequency", "coulomb_friction", "tip_mass_scale", "sensor_resolution",
           "position_noise", "start", "target")

#: Largest magnitude of each range (units of the key): beyond, a case says nothing about a rig.
RANGE_LIMITS = {"level": 100.0, "frequency": 1e5, "coulomb_friction": 1e5,
                "tip_mass_scale": 100.0, "sensor_resolution": 1e-2, "position_noise": 1e-2,
                "start": 1e3, "target": 1e3}
#: Longest case (s): a case is one move.
MAX_CASE_DURATION = 600.0


def spec_from_dict(table: dict, where: str = "<spec>") -> CampaignSpec:
    """Validate a ``[campaign]`` table; every error names the key, its value and the rule."""
    known = set(CampaignSpec.__dataclass_fields__)
    extra = sorted(set(table) - known)
    if extra:
        raise ConfigError(where, f"campaign.{extra[0]}", table[extra[0]],
                          f"unknown key (known: {', '.join(sorted(known))})")
    kw = {}
    for key, value in table.items():
        def fail(condition, key=key, value=value):
            raise ConfigError(where, f"campaign.{key}", value, condition)
        if key in _RANGES:
            if (not isinstance(value, (list, tuple)) or len(value) != 2
                    or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                               and np.isfinite(v) for v in value) or value[0] > value[1]):
                fail("must be [min, max] of finite numbers, min <= max")
            lo, hi = float(value[0]), float(value[1])
            if max(abs(lo), abs(hi)) > RANGE_LIMITS[key]:
                fail(f"must lie within +-{RANGE_LIMITS[key]:g}")
            if key != "start" and key != "target" and lo < 0:
                fail("must be >= 0")
            if key == "tip_mass_scale" and lo <= 0:
                fail("must be > 0")
            if key == "frequency" and lo <= 0:
                fail("must be > 0 Hz")
            kw[key] = (lo, hi)
        elif key == "shapes":
            if (not isinstance(value, (list, tuple)) or not value
                    or any(s not in DISTURBANCE_SHAPES for s in value)):
                fail("must be a non-empty list of " + f"{', '.join(DISTURBANCE_SHAPES)}")
            kw[key] = tuple(value)
        elif key == "duration":
            if (not isinstance(value, (int, float)) or isinstance(value, bool)
                    or not 0 < value <= MAX_CASE_DURATION):
                fail(f"must be > 0 and <= {MAX_CASE_DURATION:g} s")
            kw[key] = float(value)
        elif key == "truth_modes":
            if value is not None and (not isinstance(value, int) or isinstance(value, bool)
                                      or not 1 <= value <= 20):
                fail("must be an integer in [1, 20]")
            kw[key] = value
        elif key == "assumed_mismatch":
            if (not isinstance(value, (int, float)) or isinstance(value, bool)
                    or not 0 <= value < 1):
                fail("must be in [0, 1)")
            kw[key] = float(value)
        elif key == "frequency_mismatch":
            if (not isinstance(value, (int, float)) or isinstance(value, bool)
                    or not 0 <= value < 1):
                fail("must be in [0, 1)")
            kw[key] = float(value)
    return CampaignSpec(**kw)


def load_spec(path: str | Path | None) -> CampaignSpec:
    """The ``[campaign]`` table of a TOML file (defaults for absent keys; no file: defaults)."""
    if path is None:
        return CampaignSpec()
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError("--spec", "file", str(path), "not found") from None
    except OSError as exc:
        raise ConfigError("--spec", "file", str(path), f"cannot be read ({exc.strerror})") \
            from None
    except UnicodeDecodeError as exc:
        raise ConfigError("--spec", "file", str(path), f"cannot be read as UTF-8 (byte "
                          f"{exc.start}: {exc.reason})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(path), "(file)", str(path), f"not valid TOML ({exc})") from None
    if set(data) - {"campaign"}:
        raise ConfigError(str(path), "tables", sorted(data), "only [campaign] is allowed")
    return spec_from_dict(data.get("campaign", {}), str(path))


@dataclass(frozen=True)
class Case:
    """One sampled case: everything needed to rerun it (``seed`` included)."""

    case_id: int
    seed: int
    shape: str
    level: float                  # multiple of d
    frequency: float              # Hz (sine, square)
    mismatch: tuple[float, ...] = field(default=())   # delta_i per truth mode
    coulomb_friction: float = 0.0
    tip_mass_scale: float = 1.0
    sensor_resolution: float = 0.5e-6
    position_noise: float = 0.0
    start: float = 0.0
    target: float = 0.4

    def row(self) -> dict:
        out = {"case_id": self.case_id, "seed": self.seed, "shape": self.shape,
               "level": self.level, "frequency": self.frequency}
        for i, m in enumerate(self.mismatch):
            out[f"mismatch_{i + 1}"] = m
        out.update(coulomb_friction=self.coulomb_friction, tip_mass_scale=self.tip_mass_scale,
                   sensor_resolution=self.sensor_resolution, position_noise=self.position_noise,
                   start=self.start, target=self.target)
        return out


def sample_case(spec: CampaignSpec, campaign_seed: int, case_id: int, modes: int) -> Case:
    """Case ``case_id`` of the campaign: drawn from its own stream
    ``SeedSequence([campaign_seed, case_id])``, so it does not depend on which worker runs it
    or on the other cases."""
    ss = np.random.SeedSequence([int(campaign_seed), int(case_id)])
    rng = np.random.default_rng(ss)
    seed = int(ss.generate_state(1)[0])

    def u(r):
        return float(rng.uniform(r[0], r[1]))

    shape = spec.shapes[int(rng.integers(len(spec.shapes)))]
    return Case(case_id=int(case_id), seed=seed, shape=shape, level=u(spec.level),
                frequency=u(spec.frequency),
                mismatch=tuple(float(v) for v in rng.uniform(-spec.frequency_mismatch,
                                                             spec.frequency_mismatch, modes)),
                coulomb_friction=u(spec.coulomb_friction), tip_mass_scale=u(spec.tip_mass_scale),
                sensor_resolution=u(spec.sensor_resolution),
                position_noise=u(spec.position_noise), start=u(spec.start), target=u(spec.target))


def check_spec_against_config(spec: "CampaignSpec", cfg) -> None:
    """Refuse a spec that the configuration cannot run: fewer truth modes than the model's,
    or start and target ranges outside the base-position range of X'.

    Raises
    ------
    ValueError
        Naming the spec key, its value and the condition.
    """
    if spec.truth_modes is not None and spec.truth_modes < cfg.modes:
        raise ValueError(f"[campaign] truth_modes = {spec.truth_modes}: must be >= the "
                         f"model's {cfg.modes} modes")
    lo, hi = cfg.constraints.reference.bounds("base_position")
    for key in ("start", "target"):
        a, b = getattr(spec, key)
        if a < lo or b > hi:
            raise ValueError(f"[campaign] {key} = [{a}, {b}]: must lie in X' base position "
                             f"[{lo}, {hi}]")
