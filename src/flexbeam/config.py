"""TOML configuration -> typed, validated parameter objects (SI units, input in volts)."""

from __future__ import annotations

import math
import tomllib
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Any

__all__ = [
    "ConfigError",
    "Stage",
    "Beam",
    "Box",
    "Constraints",
    "InnerSettings",
    "OuterSettings",
    "SimulationSettings",
    "Config",
    "CONSTRAINED_OUTPUTS",
    "ESTIMATORS",
    "SWITCHINGS",
    "load_config",
    "parse_config",
]

#: Names of the constrained outputs of the sets X and X', in the order used everywhere.
CONSTRAINED_OUTPUTS = ("tip_deflection", "tip_deflection_rate", "base_position", "base_velocity")


class ConfigError(ValueError):
    """A configuration value violates a condition.

    The message names the file, the key, the value and the violated condition, e.g.
    ``configs/x.toml: stage.mass = -1.0: must be > 0``.

    Attributes
    ----------
    source : str
        File name (or ``"<dict>"``).
    key : str
        Dotted key, e.g. ``"stage.mass"``.
    value : object
        The offending value.
    condition : str
        The violated condition in words.
    """

    def __init__(self, source: str, key: str, value: Any, condition: str):
        self.source, self.key, self.value, self.condition = source, key, value, condition
        super().__init__(f"{source}: {key} = {value!r}: {condition}")

    def __reduce__(self):
        # picklable, so that an error raised in a campaign worker reaches the parent intact
        return (type(self), (self.source, self.key, self.value, self.condition))


@dataclass(frozen=True)
class Stage:
    """Linear motor stage: mass ``M`` (kg), force constant ``k`` (N/V), viscous friction ``b``
    (N s/m), input saturation limit ``u_M`` (V)."""

    mass: float
    force_constant: float
    viscous_friction: float
    input_limit: float


@dataclass(frozen=True)
class Beam:
    """Clamped Euler-Bernoulli beam with a point tip mass.

    ``linear_density`` is :math:`\\rho` = density * width * thickness (kg/m) and
    ``second_moment`` is :math:`I = w t^3 / 12` (m^4).
    """

    length: float
    width: float
    thickness: float
    youngs_modulus: float
    density: float
    tip_mass: float
    damping_ratios: tuple[float, ...]
    measured_frequencies: tuple[float, ...] = ()
    frequency_uncertainty: tuple[float, ...] = (0.0,)
    tip_mass_uncertainty: float = 0.0

    @property
    def linear_density(self) -> float:
        return self.density * self.width * self.thickness

    @property
    def second_moment(self) -> float:
        return self.width * self.thickness**3 / 12.0

    @property
    def tip_mass_ratio(self) -> float:
        """:math:`\\mu = m / (\\rho L)`, the parameter of the frequency equation (4)."""
        return self.tip_mass / (self.linear_density * self.length)

    def damping_ratio(self, i: int) -> float:
        """Damping ratio of mode ``i`` (0-based); the last listed value repeats."""
        r = self.damping_ratios
        return r[min(i, len(r) - 1)]

    def frequency_uncertainty_of(self, i: int) -> float:
        """Declared relative frequency uncertainty :math:`\\delta_i` of truth mode ``i``
        (0-based): the truth's :math:`\\omega_i` lies in :math:`[1-\\delta_i, 1+\\delta_i]`
        times the nominal; the last listed value repeats."""
        r = self.frequency_uncertainty
        return r[min(i, len(r) - 1)]


@dataclass(frozen=True)
class Box:
    """Bounds ``[min, max]`` of each constrained output (keys of :data:`CONSTRAINED_OUTPUTS`)."""

    tip_deflection: tuple[float, float]
    tip_deflection_rate: tuple[float, float]
    base_position: tuple[float, float]
    base_velocity: tuple[float, float]

    def bounds(self, name: str) -> tuple[float, float]:
        return getattr(self, name)

    def as_arrays(self):
        """Return ``(lower, upper)`` as lists ordered like :data:`CONSTRAINED_OUTPUTS`."""
        lo = [self.bounds(n)[0] for n in CONSTRAINED_OUTPUTS]
        hi = [self.bounds(n)[1] for n in CONSTRAINED_OUTPUTS]
        return lo, hi


@dataclass(frozen=True)
class Constraints:
    """The state constraint set X (11) and the reference set X' (13), strictly inside X."""

    state: Box
    reference: Box


@dataclass(frozen=True)
class InnerSettings:
    r"""Inner-loop design settings (section V); any of them may be left out.

    Exactly one of ``gains`` (K), ``poles`` (placement) or ``lqr_weights`` (diagonal of the
    LQR state weight, with ``lqr_input_weight``) selects K; ``epsilon``, ``c1``, ``c2`` are
    chosen by Steps 1-3 when absent. ``integrator_gain`` is :math:`\gamma` of (25);
    ``integrator_bound`` is the projection bound :math:`\bar d` of (26) (default: ``d``).
    ``relax_factor``: outside Omega the law returns to the linear one at
    ``relax_factor * c2`` (0, the default: the paper's :math:`\sigma_1` everywhere outside;
    docs/paper-notes.md N13).

    ``estimator``: ``"differencing"`` (the paper: :math:`q_1 = w/\varphi_1(L)`, velocities by
    backward differences, :math:`\hat\Delta` by the projection integrator (25)-(26)) or
    ``"kalman"`` (a steady-state Kalman filter on the measured :math:`w` and :math:`p_b` with
    ``estimator_modes`` beam modes and a matched-disturbance state; :math:`z` is its estimate
    of the controller's states and :math:`\hat\Delta` its disturbance estimate clipped to
    :math:`\pm\bar d`; docs/paper-notes.md N26). Its process noise: ``estimator_mode_noise``
    and ``estimator_stage_noise`` (m/s^2, per sample on each modal and the stage velocity),
    ``estimator_disturbance_noise`` (V/sqrt(s), random walk of the disturbance);
    ``estimator_measurement_noise`` (m, standard deviation; default 0.5 um / sqrt(12), the
    quantisation of the rig's sensors); ``estimator_mode_damping``: damping ratio added to the
    estimated modes beyond the controller's by velocity feedback (0: none), clipped to
    ``estimator_mode_damping_limit`` (V), which the reference budget reserves.
    ``computation_delay``: 0, or 1 when the input computed from the measurement of sample
    :math:`k` reaches the plant at sample :math:`k+1` (one sample of computation); the
    simulator applies it so, and the Kalman filter predicts with the input actually applied.
    ``switching``: ``"paper"`` (:math:`\sigma_1` of (18)), ``"one_step"`` (the input that
    minimises V one sample ahead, clipped to :math:`\pm D'`; docs/paper-notes.md N27) or
    ``"none"`` (:math:`\sigma = Kz` everywhere: a linear law that Lemma 1 does not cover).

    ``lqg_output_weights`` (with ``estimator = "kalman"``): K and the feedback on the
    estimated higher modes from one discrete LQR on the filter's model at ``sample_rate``,
    with the state weight :math:`\sum_h (q_h c_h)^T(q_h c_h)` over the outputs
    ``w, w', p_b, p_b'`` (:math:`q_h` in 1/m, s/m, 1/m, s/m), plus
    ``lqg_mode_weights[i]``:math:`^2` on the velocity of each estimated mode beyond the
    controller's, and ``lqr_input_weight`` on :math:`u^2`; that feedback is clipped to
    ``estimator_mode_damping_limit`` (docs/paper-notes.md N31).

    ``reference_budget`` (V, with ``switching = "none"`` only): the bound :math:`\bar u_r`
    of the planner's input. Without it the budget is :math:`u_M - \bar d - \varepsilon -`
    the mode-damping clip, as for the switching law; with it the budget is the one given, and
    what certifies it is the certificate of the moves (:mod:`flexbeam.inner.moves`), which
    checks :math:`|u| \le u_M` itself (docs/paper-notes.md N36).

    ``youla_corners`` (rad/s), ``youla_resonances`` (rad/s), ``youla_resonance_damping``,
    ``youla_gains_tip``, ``youla_gains_base`` (with ``estimator = "kalman"`` and
    ``switching = "none"``): a stable filter :math:`Q` on the Kalman filter's innovation
    :math:`\nu = y - C\hat x_{k|k-1}` added to the input (a Youla parameter of the law:
    :math:`u \mathrel{+}= Q\nu`). For each measured signal (tip, base), :math:`Q` is a direct
    gain plus a sum of basis filters, the exact ZOH of :math:`a/(s+a)` for each corner
    :math:`a` and of :math:`\omega^2/(s^2+2\zeta\omega s+\omega^2)` (state form with
    output its first state) for each resonance; each gains list holds the direct gain, then
    one gain per basis state (1 per corner, 2 per resonance), in V/m. Designed by
    :func:`flexbeam.inner.youla.youla_design` (docs/paper-notes.md N41).
    ``youla_gains_reference`` (optional, V/V): the same basis driven by the reference input
    :math:`u_r`, one gain per basis state (no direct gain), added to the input too: a
    feedforward filter, the second degree of freedom of the parametrisation. It changes
    nothing in the loop's dynamics, only what the reference excites (docs/paper-notes.md N42).
    """

    gains: tuple[float, ...] | None = None
    poles: tuple[complex, ...] | None = None
    lqr_weights: tuple[float, ...] | None = None
    lqr_input_weight: float = 1.0
    computation_delay: int = 0
    lqg_output_weights: tuple[float, ...] | None = None
    lqg_mode_weights: tuple[float, ...] | None = None
    lyapunov_weights: tuple[float, ...] | None = None
    epsilon: float | None = None
    c1: float | None = None
    c2: float | None = None
    c1_fraction: float = 0.8
    c2_fraction: float = 0.95
    relax_factor: float = 0.0
    integrator_gain: float = 0.0
    integrator: bool = True
    integrator_bound: float | None = None
    sample_rate: float = 5000.0
    spillover_modes: int = 3
    estimator: str = "differencing"
    estimator_modes: int = 3
    estimator_mode_noise: float = 3.0
    estimator_stage_noise: float = 0.3
    estimator_disturbance_noise: float = 20.0
    estimator_measurement_noise: float = 1.4433756729740645e-07
    estimator_mode_damping: float = 0.0
    estimator_mode_damping_limit: float = 0.2
    switching: str = "paper"
    reference_budget: float | None = None
    youla_corners: tuple[float, ...] = ()
    youla_resonances: tuple[float, ...] = ()
    youla_resonance_damping: float = 0.1
    youla_gains_tip: tuple[float, ...] | None = None
    youla_gains_base: tuple[float, ...] | None = None
    youla_gains_reference: tuple[float, ...] | None = None

    @property
    def youla_size(self) -> int:
        """States of the Youla filter per measured signal (0: no filter)."""
        if self.youla_gains_tip is None:
            return 0
        return len(self.youla_corners) + 2 * len(self.youla_resonances)


#: Values of ``[inner] switching``: the term of (17) beyond c1.
SWITCHINGS = ("paper", "one_step", "none")

#: The fewest entries of a horizon table (``[outer] horizon_table``): its local fits need
#: that many neighbours (:data:`flexbeam.outer.horizon_table.NEIGHBOURS`).
HORIZON_TABLE_MIN = 12
#: Values of ``[inner] estimator``: how the law's state z and Delta_hat are obtained.
ESTIMATORS = ("differencing", "kalman")


@dataclass(frozen=True)
class OuterSettings:
    """Outer-loop settings (section VI): replanning period ``T`` and planning grid ``Ts``.

    ``horizon_table``: entries of the table of minimum horizons from moving starts that
    begins each replan's horizon search mid-move (:mod:`flexbeam.outer.horizon_table`;
    0: none, the search begins at the last minimum horizon). Each entry keeps a Farkas
    certificate of the horizon below its own, which proves that horizon infeasible at
    nearby starts without a solve. Made once per grid (about 7 ms of CPU an entry, its
    certificate's LP included) and remembered across processes. With 6000 entries a
    mid-move replan is 1.0-1.2 ms at the median; its long-horizon solves are about 2.5x
    faster with DAQP compiled for the CPU (``make native-daqp``; docs/paper-notes.md N47,
    session 19)."""

    period: float = 0.02
    sample_period: float = 0.005
    max_horizon: int = 400
    horizon_table: int = 0


@dataclass(frozen=True)
class SimulationSettings:
    """Truth plant and sensors of the simulator (section VIII): ``truth_modes`` modes,
    Coulomb friction (N), position-sensor resolution (m), sticking velocity (m/s), and the
    standard deviation of white noise on the measured positions (m; 0: none)."""

    truth_modes: int = 3
    coulomb_friction: float = 0.0
    sensor_resolution: float = 0.5e-6
    stick_velocity: float = 1e-4
    position_noise: float = 0.0


@dataclass(frozen=True)
class Config:
    """A whole validated configuration."""

    stage: Stage
    beam: Beam
    modes: int
    constraints: Constraints
    disturbance_bound: float
    inner: InnerSettings = field(default_factory=InnerSettings)
    outer: OuterSettings = field(default_factory=OuterSettings)
    simulation: SimulationSettings = field(default_factory=SimulationSettings)
    source: str = "<dict>"


# --------------------------------------------------------------------------- validation helpers
#: Largest magnitude of any number in a config: beyond, products of a few of them overflow
#: (a beam of length 1e308 m has no modes to compute). Physical values are far below it.
MAGNITUDE_LIMIT = 1e15


def _short(v):
    """A value for an error message: a huge integer by its number of digits."""
    if isinstance(v, int) and not isinstance(v, bool) and abs(v) > 10**30:
        return f"<integer of {len(str(abs(v)))} digits>"
    if isinstance(v, list):
        return [_short(x) for x in v]
    return v


def _default(cls, name: str):
    """The default of field ``name`` of the dataclass ``cls``: each default is written once,
    in the dataclass, and the reader takes it from there."""
    for f in fields(cls):
        if f.name == name:
            if f.default is MISSING:
                raise KeyError(f"{cls.__name__}.{name} has no default")
            return f.default
    raise KeyError(f"{cls.__name__} has no field {name!r}")


class _Reader:
    def __init__(self, source: str):
        self.source = source

    def fail(self, key, value, condition):
        raise ConfigError(self.source, key, value, condition)

    def table(self, data: dict, key: str, allowed: set[str], required: bool = True) -> dict:
        if key not in data:
            if required:
                self.fail(key, None, "missing section")
            return {}
        t = data[key]
        if not isinstance(t, dict):
            self.fail(key, t, "must be a table")
        for k in t:
            if k not in allowed:
                self.fail(f"{key}.{k}", t[k], f"unknown key (allowed: {', '.join(sorted(allowed))})")
        return t

    def number(self, t: dict, section: str, key: str, *, default=None, positive=False,
               nonneg=False, integer=False, minimum=None):
        full = f"{section}.{key}"
        if key not in t:
            if default is None:
                self.fail(full, None, "missing key")
            return default
        v = t[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(full, v, "must be a number")
        if integer and not isinstance(v, int):
            self.fail(full, v, "must be an integer")
        if isinstance(v, int) and abs(v) > MAGNITUDE_LIMIT:
            self.fail(full, _short(v), f"must be at most {MAGNITUDE_LIMIT:.0e} in magnitude")
        if not math.isfinite(v):
            self.fail(full, v, "must be finite")
        if abs(v) > MAGNITUDE_LIMIT:
            self.fail(full, v, f"must be at most {MAGNITUDE_LIMIT:.0e} in magnitude")
        if v == 0:
            v = 0 * v + 0          # -0.0 is 0.0
        if positive and not v > 0:
            self.fail(full, v, "must be > 0")
        if nonneg and not v >= 0:
            self.fail(full, v, "must be >= 0")
        if minimum is not None and v < minimum:
            self.fail(full, v, f"must be >= {minimum}")
        return int(v) if integer else float(v)

    def number_list(self, t, section, key, *, required=True, positive=False, nonneg=False,
                    length=None, allow_complex_pairs=False):
        full = f"{section}.{key}"
        if key not in t:
            if required:
                self.fail(full, None, "missing key")
            return None
        v = t[key]
        if not isinstance(v, list) or (required and len(v) == 0):
            self.fail(full, v, "must be a non-empty list of numbers")
        out = []
        for x in v:
            if allow_complex_pairs and isinstance(x, list):
                if len(x) != 2 or not all(isinstance(y, (int, float)) and not isinstance(y, bool)
                                          for y in x):
                    self.fail(full, v, "pole entries must be numbers or [re, im] pairs")
                out.append(complex(x[0], x[1]))
                continue
            if isinstance(x, bool) or not isinstance(x, (int, float)) or (
                    isinstance(x, int) and abs(x) > MAGNITUDE_LIMIT) or not math.isfinite(x):
                self.fail(full, _short(v), "must be a list of finite numbers")
            if abs(x) > MAGNITUDE_LIMIT:
                self.fail(full, v, f"every entry must be at most {MAGNITUDE_LIMIT:.0e} in "
                          "magnitude")
            if positive and not x > 0:
                self.fail(full, v, "every entry must be > 0")
            if nonneg and not x >= 0:
                self.fail(full, v, "every entry must be >= 0")
            out.append(float(x))
        if length is not None and len(out) != length:
            self.fail(full, v, f"must have exactly {length} entries")
        return tuple(out)

    def interval(self, t, section, key):
        full = f"{section}.{key}"
        if key not in t:
            self.fail(full, None, "missing key")
        v = self.number_list(t, section, key, length=2)
        if not v[0] < v[1]:
            self.fail(full, list(v), "must be [min, max] with min < max")
        return (v[0], v[1])


_BOX_KEYS = set(CONSTRAINED_OUTPUTS)


def parse_config(data: dict, source: str = "<dict>") -> Config:
    """Validate a parsed TOML document and return a :class:`Config`.

    Raises
    ------
    ConfigError
        With file, key, value and the violated condition.
    """
    r = _Reader(source)
    allowed_sections = {"stage", "beam", "model", "constraints", "reference_constraints",
                        "disturbance", "inner", "outer", "simulation"}
    for k in data:
        if k not in allowed_sections:
            r.fail(k, data[k], f"unknown section (allowed: {', '.join(sorted(allowed_sections))})")

    s = r.table(data, "stage", {"mass", "force_constant", "viscous_friction", "input_limit"})
    stage = Stage(
        mass=r.number(s, "stage", "mass", positive=True),
        force_constant=r.number(s, "stage", "force_constant", positive=True),
        viscous_friction=r.number(s, "stage", "viscous_friction", nonneg=True),
        input_limit=r.number(s, "stage", "input_limit", positive=True),
    )

    b = r.table(data, "beam", {"length", "width", "thickness", "youngs_modulus", "density",
                               "tip_mass", "damping_ratios", "measured_frequencies",
                               "frequency_uncertainty", "tip_mass_uncertainty"})
    measured = r.number_list(b, "beam", "measured_frequencies", required=False, positive=True)
    if measured is not None and any(measured[i] >= measured[i + 1] for i in range(len(measured) - 1)):
        r.fail("beam.measured_frequencies", list(measured), "must be strictly increasing")
    damping = r.number_list(b, "beam", "damping_ratios", nonneg=True)
    if any(x >= 1 for x in damping):
        r.fail("beam.damping_ratios", list(damping), "every entry must be < 1 (underdamped modes)")
    freq_unc = r.number_list(b, "beam", "frequency_uncertainty", required=False, nonneg=True)
    if freq_unc is not None and any(x >= 0.5 for x in freq_unc):
        r.fail("beam.frequency_uncertainty", list(freq_unc), "every entry must be < 0.5")
    mass_unc = r.number(b, "beam", "tip_mass_uncertainty", default=_default(Beam, "tip_mass_uncertainty"), nonneg=True)
    if mass_unc >= 1.0:
        r.fail("beam.tip_mass_uncertainty", mass_unc, "must be < 1")
    beam = Beam(
        length=r.number(b, "beam", "length", positive=True),
        width=r.number(b, "beam", "width", positive=True),
        thickness=r.number(b, "beam", "thickness", positive=True),
        youngs_modulus=r.number(b, "beam", "youngs_modulus", positive=True),
        density=r.number(b, "beam", "density", positive=True),
        tip_mass=r.number(b, "beam", "tip_mass", nonneg=True),
        damping_ratios=damping,
        measured_frequencies=measured or (),
        frequency_uncertainty=tuple(freq_unc) if freq_unc else (0.0,),
        tip_mass_uncertainty=mass_unc,
    )

    m = r.table(data, "model", {"modes"})
    modes = r.number(m, "model", "modes", integer=True, minimum=1)
    if modes > 40:
        r.fail("model.modes", modes, "must be <= 40")

    boxes = {}
    for sec in ("constraints", "reference_constraints"):
        t = r.table(data, sec, _BOX_KEYS)
        boxes[sec] = Box(**{k: r.interval(t, sec, k) for k in CONSTRAINED_OUTPUTS})
    X, Xp = boxes["constraints"], boxes["reference_constraints"]
    for k in CONSTRAINED_OUTPUTS:
        (lo, hi), (plo, phi) = X.bounds(k), Xp.bounds(k)
        if not (lo < plo and phi < hi):
            r.fail(f"reference_constraints.{k}", [plo, phi],
                   f"X' must lie strictly inside X = [{lo!r}, {hi!r}]")

    dsec = r.table(data, "disturbance", {"bound"})
    d = r.number(dsec, "disturbance", "bound", nonneg=True)
    if not d < stage.input_limit:
        r.fail("disturbance.bound", d, f"Assumption 1 needs d < u_M = {stage.input_limit!r}")

    inner = _parse_inner(r, data, modes)
    o = r.table(data, "outer", {"period", "sample_period", "max_horizon", "horizon_table"},
                required=False)
    outer = OuterSettings(
        period=r.number(o, "outer", "period", default=_default(OuterSettings, "period"), positive=True),
        sample_period=r.number(o, "outer", "sample_period", default=_default(OuterSettings, "sample_period"), positive=True),
        max_horizon=r.number(o, "outer", "max_horizon", default=_default(OuterSettings, "max_horizon"), integer=True, minimum=1),
        horizon_table=r.number(o, "outer", "horizon_table", default=_default(OuterSettings, "horizon_table"), integer=True, minimum=0),
    )
    if outer.period > 10.0:
        r.fail("outer.period", outer.period, "must be <= 10 s")
    if outer.max_horizon > 100_000:
        r.fail("outer.max_horizon", outer.max_horizon, "must be <= 100000")
    if 0 < outer.horizon_table < HORIZON_TABLE_MIN or outer.horizon_table > 1_000_000:
        r.fail("outer.horizon_table", outer.horizon_table,
               f"must be 0 (no table) or {HORIZON_TABLE_MIN}..1000000 entries")
    ratio = outer.period / outer.sample_period
    if abs(ratio - round(ratio)) > 1e-9 * ratio:
        r.fail("outer.sample_period", outer.sample_period,
               f"must divide outer.period = {outer.period!r} into a whole number of steps")
    t = r.table(data, "simulation", {"truth_modes", "coulomb_friction", "sensor_resolution",
                                     "stick_velocity", "position_noise"}, required=False)
    sim = SimulationSettings(
        truth_modes=r.number(t, "simulation", "truth_modes", default=_default(SimulationSettings, "truth_modes"), integer=True, minimum=1),
        coulomb_friction=r.number(t, "simulation", "coulomb_friction", default=_default(SimulationSettings, "coulomb_friction"), nonneg=True),
        sensor_resolution=r.number(t, "simulation", "sensor_resolution", default=_default(SimulationSettings, "sensor_resolution"),
                                   nonneg=True),
        stick_velocity=r.number(t, "simulation", "stick_velocity", default=_default(SimulationSettings, "stick_velocity"), nonneg=True),
        position_noise=r.number(t, "simulation", "position_noise", default=_default(SimulationSettings, "position_noise"), nonneg=True),
    )
    if sim.truth_modes > 20:
        r.fail("simulation.truth_modes", sim.truth_modes, "must be <= 20")
    if inner.sample_rate > 1e6:
        r.fail("inner.sample_rate", inner.sample_rate, "must be <= 1e6 Hz")
    per_period = inner.sample_rate * outer.period
    if abs(per_period - round(per_period)) > 1e-9 * per_period or round(per_period) < 1:
        r.fail("inner.sample_rate", inner.sample_rate,
               f"must be a whole multiple of the outer rate 1/outer.period = "
               f"{1 / outer.period:g} Hz (at least one inner sample per period)")
    return Config(stage=stage, beam=beam, modes=modes, constraints=Constraints(X, Xp),
                  disturbance_bound=d, inner=inner, outer=outer, simulation=sim, source=source)


#: Most states of the Youla filter per input (the C runtime holds the three inputs' states,
#: the two innovations and u_r, within FLEXBEAM_MAX_YOULA_STATES = 120).
MAX_YOULA_STATES = 40


def _parse_youla(r: _Reader, t: dict) -> dict:
    """The ``youla_*`` keys of ``[inner]`` (see :class:`InnerSettings`)."""
    corners = r.number_list(t, "inner", "youla_corners", required=False, positive=True)
    res = r.number_list(t, "inner", "youla_resonances", required=False, positive=True)
    zeta = r.number(t, "inner", "youla_resonance_damping",
                    default=_default(InnerSettings, "youla_resonance_damping"), positive=True)
    if not zeta < 1:
        r.fail("inner.youla_resonance_damping", zeta, "must be < 1 (a resonant pair)")
    corners, res = tuple(corners or ()), tuple(res or ())
    size = len(corners) + 2 * len(res)
    if size > MAX_YOULA_STATES:
        r.fail("inner.youla_corners", list(corners), f"with inner.youla_resonances: "
               f"{size} states per signal, must be <= {MAX_YOULA_STATES}")
    gains = {}
    for key in ("youla_gains_tip", "youla_gains_base"):
        g = r.number_list(t, "inner", key, required=False, length=size + 1)
        gains[key] = None if g is None else tuple(g)
    g = r.number_list(t, "inner", "youla_gains_reference", required=False, length=size)
    gains["youla_gains_reference"] = None if g is None else tuple(g)
    if g is not None and gains["youla_gains_tip"] is None:
        r.fail("inner.youla_gains_reference", list(g), "needs inner.youla_gains_tip and "
               "inner.youla_gains_base")
    if (gains["youla_gains_tip"] is None) != (gains["youla_gains_base"] is None):
        given = "youla_gains_tip" if gains["youla_gains_tip"] is not None else "youla_gains_base"
        other = "youla_gains_base" if given == "youla_gains_tip" else "youla_gains_tip"
        r.fail("inner." + given, list(gains[given]), f"needs inner.{other} too")
    if gains["youla_gains_tip"] is None and (corners or res):
        r.fail("inner.youla_corners", list(corners), "needs inner.youla_gains_tip and "
               "inner.youla_gains_base")
    return {"youla_corners": corners, "youla_resonances": res,
            "youla_resonance_damping": zeta, **gains}


def _parse_inner(r: _Reader, data: dict, modes: int) -> InnerSettings:
    keys = {"gains", "poles", "lqr_weights", "lqr_input_weight", "lyapunov_weights", "epsilon",
            "c1", "c2", "c1_fraction", "c2_fraction", "relax_factor", "integrator_gain",
            "integrator", "integrator_bound", "sample_rate", "spillover_modes", "estimator",
            "estimator_modes", "estimator_mode_noise", "estimator_stage_noise",
            "estimator_disturbance_noise", "estimator_measurement_noise",
            "estimator_mode_damping", "estimator_mode_damping_limit", "switching",
            "lqg_output_weights", "lqg_mode_weights", "computation_delay", "reference_budget",
            "youla_corners", "youla_resonances", "youla_resonance_damping",
            "youla_gains_tip", "youla_gains_base", "youla_gains_reference"}
    t = r.table(data, "inner", keys, required=False)
    n = 2 * modes + 2
    gains = r.number_list(t, "inner", "gains", required=False, length=n)
    poles = r.number_list(t, "inner", "poles", required=False, allow_complex_pairs=True)
    lqr = r.number_list(t, "inner", "lqr_weights", required=False, nonneg=True, length=n)
    lqg = r.number_list(t, "inner", "lqg_output_weights", required=False, nonneg=True, length=4)
    lqg_modes = r.number_list(t, "inner", "lqg_mode_weights", required=False, nonneg=True)
    chosen = [k for k, v in (("gains", gains), ("poles", poles), ("lqr_weights", lqr),
                             ("lqg_output_weights", lqg)) if v is not None]
    if len(chosen) > 1:
        r.fail("inner." + chosen[1], t[chosen[1]], f"give only one of gains, poles, lqr_weights, "
               f"lqg_output_weights (also given: inner.{chosen[0]})")
    if lqg_modes is not None and lqg is None:
        r.fail("inner.lqg_mode_weights", list(lqg_modes), "needs inner.lqg_output_weights")
    if poles is not None:
        if len(poles) != n:
            r.fail("inner.poles", t["poles"], f"must have exactly {n} entries")
        if any(p.real >= 0 for p in poles):
            r.fail("inner.poles", t["poles"], "every pole must have a negative real part")
    lyap = r.number_list(t, "inner", "lyapunov_weights", required=False, positive=True, length=n)
    integ = t.get("integrator", _default(InnerSettings, "integrator"))
    if not isinstance(integ, bool):
        r.fail("inner.integrator", integ, "must be true or false")
    s = InnerSettings(
        gains=gains, poles=poles, lqr_weights=lqr, lqg_output_weights=lqg,
        lqg_mode_weights=lqg_modes,
        computation_delay=r.number(t, "inner", "computation_delay", default=_default(InnerSettings, "computation_delay"), integer=True,
                                   minimum=0),
        lqr_input_weight=r.number(t, "inner", "lqr_input_weight", default=_default(InnerSettings, "lqr_input_weight"), positive=True),
        lyapunov_weights=lyap,
        epsilon=r.number(t, "inner", "epsilon", positive=True) if "epsilon" in t else None,
        c1=r.number(t, "inner", "c1", positive=True) if "c1" in t else None,
        c2=r.number(t, "inner", "c2", positive=True) if "c2" in t else None,
        c1_fraction=r.number(t, "inner", "c1_fraction", default=_default(InnerSettings, "c1_fraction"), positive=True),
        c2_fraction=r.number(t, "inner", "c2_fraction", default=_default(InnerSettings, "c2_fraction"), positive=True),
        relax_factor=r.number(t, "inner", "relax_factor", default=_default(InnerSettings, "relax_factor"), nonneg=True),
        integrator_gain=r.number(t, "inner", "integrator_gain", default=_default(InnerSettings, "integrator_gain"), nonneg=True),
        integrator=integ,
        integrator_bound=(r.number(t, "inner", "integrator_bound", nonneg=True)
                          if "integrator_bound" in t else None),
        sample_rate=r.number(t, "inner", "sample_rate", default=_default(InnerSettings, "sample_rate"), positive=True),
        spillover_modes=r.number(t, "inner", "spillover_modes", default=_default(InnerSettings, "spillover_modes"), integer=True, minimum=1),
        estimator=t.get("estimator", _default(InnerSettings, "estimator")),
        estimator_modes=r.number(t, "inner", "estimator_modes", default=_default(InnerSettings, "estimator_modes"), integer=True,
                                 minimum=1),
        estimator_mode_noise=r.number(t, "inner", "estimator_mode_noise", default=_default(InnerSettings, "estimator_mode_noise"),
                                      positive=True),
        estimator_stage_noise=r.number(t, "inner", "estimator_stage_noise", default=_default(InnerSettings, "estimator_stage_noise"),
                                       positive=True),
        estimator_disturbance_noise=r.number(t, "inner", "estimator_disturbance_noise",
                                             default=_default(InnerSettings, "estimator_disturbance_noise"), positive=True),
        estimator_measurement_noise=r.number(t, "inner", "estimator_measurement_noise",
                                             default=_default(InnerSettings, "estimator_measurement_noise"), positive=True),
        estimator_mode_damping=r.number(t, "inner", "estimator_mode_damping", default=_default(InnerSettings, "estimator_mode_damping"),
                                        nonneg=True),
        estimator_mode_damping_limit=r.number(t, "inner", "estimator_mode_damping_limit",
                                              default=_default(InnerSettings, "estimator_mode_damping_limit"), nonneg=True),
        switching=t.get("switching", _default(InnerSettings, "switching")),
        reference_budget=(r.number(t, "inner", "reference_budget", positive=True)
                          if "reference_budget" in t else None),
        **_parse_youla(r, t),
    )
    if s.computation_delay > 1:
        r.fail("inner.computation_delay", s.computation_delay,
               "must be 0 or 1 (samples between measuring and applying the input)")
    if s.switching not in SWITCHINGS:
        r.fail("inner.switching", s.switching, f"must be one of {', '.join(SWITCHINGS)}")
    if s.reference_budget is not None and s.switching != "none":
        r.fail("inner.reference_budget", s.reference_budget,
               f"needs inner.switching = \"none\" (the budget of the {s.switching!r} switching "
               f"law follows from Lemma 1)")
    if s.estimator not in ESTIMATORS:
        r.fail("inner.estimator", s.estimator, f"must be one of {', '.join(ESTIMATORS)}")
    if s.estimator_modes < modes or s.estimator_modes > 20:
        r.fail("inner.estimator_modes", s.estimator_modes,
               f"must be >= model.modes = {modes} and <= 20")
    if lqg is not None:
        if s.estimator != "kalman":
            r.fail("inner.lqg_output_weights", list(lqg), "needs inner.estimator = \"kalman\" "
                   f"(not {s.estimator!r})")
        if s.estimator_mode_damping > 0:
            r.fail("inner.estimator_mode_damping", s.estimator_mode_damping,
                   "must be 0 with inner.lqg_output_weights (the LQR gives the feedback on "
                   "the higher modes)")
        extra = s.estimator_modes - modes
        if lqg_modes is not None and len(lqg_modes) != extra:
            r.fail("inner.lqg_mode_weights", list(lqg_modes),
                   f"needs one value per estimated mode beyond the model's ({extra})")
    if s.youla_gains_tip is not None:
        if s.estimator != "kalman":
            r.fail("inner.youla_gains_tip", list(s.youla_gains_tip),
                   f"needs inner.estimator = \"kalman\" (not {s.estimator!r})")
        if s.switching != "none":
            r.fail("inner.youla_gains_tip", list(s.youla_gains_tip),
                   f"needs inner.switching = \"none\" (not {s.switching!r}): the filter "
                   f"is certified by the move certificate of a linear law")
    if s.spillover_modes > 40:
        r.fail("inner.spillover_modes", s.spillover_modes, "must be <= 40")
    for key in ("c1_fraction", "c2_fraction"):
        if not getattr(s, key) < 1:
            r.fail(f"inner.{key}", getattr(s, key), "must be < 1")
    if 0 < s.relax_factor <= 1:
        r.fail("inner.relax_factor", s.relax_factor, "must be 0 (sigma_1 everywhere outside "
               "Omega) or > 1")
    if s.c1 is not None and s.c2 is not None and not s.c1 < s.c2:
        r.fail("inner.c1", s.c1, f"must be < inner.c2 = {s.c2!r}")
    return s


def load_config(path: str | Path) -> Config:
    """Read and validate a TOML configuration file.

    Raises
    ------
    ConfigError
        On a missing file, a TOML syntax error or any violated condition.
    """
    p = Path(path)
    src = str(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(src, "<file>", src, f"cannot be read ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(src, "<file>", src, f"cannot be read as UTF-8 (byte {exc.start}: "
                          f"{exc.reason})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(src, "<file>", src, f"is not valid TOML ({exc})") from None
    return parse_config(data, source=src)
