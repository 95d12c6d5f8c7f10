"""Excitation signals for identifying the rig (chirp, multisine, PRBS), checked on the model."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..config import Config
from ..model.beam import BeamModes, beam_modes
from ..model.plant import state_space_from_modes, zoh

__all__ = ["SIGNALS", "STABILISER", "Excitation", "ExcitationError", "excitation",
           "write_excitation", "read_excitation", "EXCITATION_FORMAT", "default_band",
           "default_period",
           "model_modes", "stabiliser_gains", "simulate_linear"]

#: Broadband signal types.
SIGNALS = ("chirp", "multisine", "prbs")

#: The closed loop the experiment runs under (also written in the log header).
STABILISER = ("stiff base PD of C3 (kp = 12000 V/m, kd = 150 V s/m, no integrator) on the "
              "measured p_b, with the feedforward M/k a_r of the reference")

#: Fraction of the room left in X that the default amplitude uses (on the worst model).
DEFAULT_MARGIN = 0.5
#: Frequencies of the slow stage sweep (Hz) and their weights: large strokes at low
#: frequency so that the viscous and Coulomb terms are visible (b/M_b ~ 2 1/s).
SWEEP_FREQUENCIES = (0.25, 0.6)
SWEEP_WEIGHTS = (0.6, 0.4)
#: Duration of the stage part: a 3 s minimum-jerk move to the centre of X', 20 s of sweep
#: (2.5 s raised-cosine ramps), a 2 s minimum-jerk move to the start of the carrier.
MOVE_TIME, SWEEP_TIME, RAMP_TIME, REST_TIME = 3.0, 20.0, 2.5, 2.0
#: The beam part's carrier: the base reference moves at constant speed over this fraction
#: of X' (base position), reached by a 2 s smooth velocity ramp, so that the stage slides in
#: one direction and the Coulomb friction is a constant force rather than stick-slip; at
#: most :data:`CARRIER_SPEED_LIMIT` (m/s).
CARRIER_FRACTION, CARRIER_RAMP, CARRIER_SPEED_LIMIT = 0.8, 2.0, 0.01


class ExcitationError(ValueError):
    """An excitation that cannot be built or would leave X or u_M (the message has the
    numbers)."""


@dataclass(frozen=True)
class Excitation:
    r"""An excitation for the rig: a base reference :math:`(p_r, \dot p_r, \ddot p_r)` for the
    stabiliser and an additive voltage :math:`r(t)`; the command is

    .. math::

        u = r + \frac{M}{k}\ddot p_r - k_p(p_b - p_r) - k_d(\dot p_b - \dot p_r)

    Samples ``[0, beam_start)`` are the stage part (a move and a slow sweep, ``r = 0``);
    from ``beam_start`` the broadband ``signal`` repeats with period ``period_samples``
    while the base is held; periods from ``analysis_start`` are averaged (the earlier ones
    let the transients decay).

    Attributes
    ----------
    sample_rate : float
        Hz (the inner rate).
    reference : ndarray, (n, 3)
        :math:`p_r, \dot p_r, \ddot p_r` (m, m/s, m/s^2).
    voltage : ndarray, (n,)
        :math:`r` (V).
    signal, band, amplitude
        The broadband signal, its band (Hz) and its peak (V).
    period_samples, beam_start, analysis_start : int
    kp, kd : float
        The stabiliser's gains (V/m, V s/m).
    peaks : dict
        Worst case over the model's uncertainty of each checked quantity: ``{name: (peak,
        limit)}`` (SI units, V for the input).
    """

    sample_rate: float
    reference: np.ndarray
    voltage: np.ndarray
    signal: str
    band: tuple[float, float]
    amplitude: float
    period_samples: int
    beam_start: int
    analysis_start: int
    kp: float
    kd: float
    peaks: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.voltage)

    @property
    def t(self) -> np.ndarray:
        return np.arange(self.n) / self.sample_rate

    @property
    def duration(self) -> float:
        return self.n / self.sample_rate

    @property
    def periods(self) -> int:
        """Averaged periods."""
        return (self.n - self.analysis_start) // self.period_samples


def stabiliser_gains() -> tuple[float, float]:
    """``(kp, kd)`` of the experiment's stabiliser: C3's PD (:data:`PAPER_PID`)."""
    from ..baselines.base import PAPER_PID

    return PAPER_PID["kp"], PAPER_PID["kd"]


def model_modes(cfg: Config, scale: float = 1.0) -> BeamModes:
    """The config's beam modes (``max(truth_modes, modes)`` of them), every frequency times
    ``scale`` (for the uncertainty)."""
    bm = beam_modes(cfg.beam, cfg.stage, max(cfg.simulation.truth_modes, cfg.modes))
    return replace(bm, omega=bm.omega * scale) if scale != 1.0 else bm


def simulate_linear(cfg: Config, exc_reference: np.ndarray, voltage: np.ndarray,
                    kp: float, kd: float, scale: float = 1.0) -> dict:
    r"""The excitation on the config's linear model (no friction, exact sensors) under the
    stabiliser, on the C fast loop; returns the peaks of :math:`|w|, |\dot w|, |\dot p_b|,
    |u|` and the range of :math:`p_b`."""
    from .. import runtime

    bm = model_modes(cfg, scale)
    model = state_space_from_modes(bm, cfg.stage.force_constant, cfg.stage.viscous_friction)
    dt = 1.0 / cfg.inner.sample_rate
    Ad, Bd = zoh(model.A, model.B, dt)
    ff = cfg.stage.mass / cfg.stage.force_constant
    ref = np.array(exc_reference, dtype=float)
    ref[:, 2] += voltage / ff
    loop = runtime.PidLoop(Ad=Ad, Bd=Bd[:, 0], tip_row=model.output("tip_position"),
                           x0=np.zeros(model.n_states), kp=kp, ki=0.0, kd=kd, feedforward=ff,
                           phi1_tip=1.0, quantum=0.0, coulomb=0.0, stick_velocity=0.0,
                           input_limit=1e300, dt=dt)
    log, _ = loop.run(ref, np.zeros(len(ref)))
    f = {name: log[:, i] for i, name in enumerate(runtime.SIM_LOG_FIELDS)}
    return {"tip_deflection": float(np.max(np.abs(f["tip_deflection"]))),
            "tip_deflection_rate": float(np.max(np.abs(f["tip_deflection_rate"]))),
            "base_position": (float(f["base_position"].min()), float(f["base_position"].max())),
            "base_velocity": float(np.max(np.abs(f["base_velocity"]))),
            "input": float(np.max(np.abs(f["u"])))}


def _unit_signal(signal: str, band, P: int, fs: float, seed: int) -> tuple[np.ndarray, int]:
    """One period (peak 1) of the broadband signal; PRBS may shorten the period to a whole
    number of bits. Returns ``(period, P)``."""
    f1, f2 = band
    if signal == "multisine":
        # Schroeder phases on every line k/T in the band: a low crest factor, flat spectrum
        k = np.arange(P // 2 + 1)
        f = k * fs / P
        lines = np.flatnonzero((f >= f1) & (f <= f2))
        K = len(lines)
        X = np.zeros(P // 2 + 1, dtype=complex)
        j = np.arange(1, K + 1)
        X[lines] = np.exp(-1j * np.pi * j * (j - 1) / K)
        x = np.fft.irfft(X, n=P)
    elif signal == "chirp":
        from scipy.signal import chirp

        t = np.arange(P) / fs
        x = chirp(t, f0=f1, t1=P / fs, f1=f2, method="logarithmic", phi=-90.0)
    elif signal == "prbs":
        from scipy.signal import max_len_seq

        spb = max(1, int(round(fs / (2.5 * f2))))    # bit clock 2.5 f2: -1.5 dB at f2
        nbits = int(math.floor(math.log2(P / spb + 1)))
        if nbits < 4:
            raise ExcitationError(f"--band = {f1:g},{f2:g}: a PRBS needs at least 15 bits per "
                                  f"period ({P} samples, {spb} per bit)")
        seq = max_len_seq(nbits, state=np.r_[1, np.random.default_rng(seed).integers(
            0, 2, nbits - 1)])[0]
        x = np.repeat(2.0 * seq - 1.0, spb)
        P = len(x)
    else:
        raise ExcitationError(f"--signal = {signal!r}: must be one of {', '.join(SIGNALS)}")
    x = x - x.mean()
    return x / np.max(np.abs(x)), P


def _stage_reference(cfg: Config, fs: float, end: float | None = None) -> np.ndarray:
    """Move to the centre c of X' (minimum jerk), a two-sine sweep around it, a move to
    ``end`` (default: stay at c)."""
    bm = model_modes(cfg)
    Xp = cfg.constraints.reference
    lo, hi = Xp.bounds("base_position")
    c = 0.5 * (lo + hi)
    r_i = np.abs(bm.phi_tip * bm.Mq)
    w_max = min(abs(b) for b in cfg.constraints.state.bounds("tip_deflection"))
    a_lim = 0.3 * w_max / float(np.sum(r_i / bm.omega**2))    # quasi-static deflection
    v_lim = 0.5 * min(abs(b) for b in Xp.bounds("base_velocity"))
    wts, frs = np.array(SWEEP_WEIGHTS), np.array(SWEEP_FREQUENCIES)
    A = min(0.8 * 0.5 * (hi - lo), v_lim / (2 * np.pi * wts @ frs),
            a_lim / ((2 * np.pi) ** 2 * wts @ frs**2))
    n = int(round((MOVE_TIME + SWEEP_TIME + REST_TIME) * fs))
    t = np.arange(n) / fs
    s = np.clip(t / MOVE_TIME, 0, 1)
    p = c * (10 * s**3 - 15 * s**4 + 6 * s**5)
    ts = t - MOVE_TIME
    inside = (ts >= 0) & (ts <= SWEEP_TIME)
    win = np.where(inside, 1.0, 0.0)
    ramp_in, ramp_out = ts < RAMP_TIME, ts > SWEEP_TIME - RAMP_TIME
    win = np.where(inside & ramp_in, 0.5 - 0.5 * np.cos(np.pi * ts / RAMP_TIME), win)
    win = np.where(inside & ramp_out, 0.5 - 0.5 * np.cos(np.pi * (SWEEP_TIME - ts) / RAMP_TIME),
                   win)
    p = p + A * win * sum(w * np.sin(2 * np.pi * f * ts) for w, f in zip(wts, frs))
    if end is not None:
        s2 = np.clip((ts - SWEEP_TIME) / REST_TIME, 0, 1)
        p = p + (end - c) * (10 * s2**3 - 15 * s2**4 + 6 * s2**5)
    v = np.gradient(p, 1.0 / fs)
    a = np.gradient(v, 1.0 / fs)
    return np.column_stack([p, v, a])


def _check(cfg: Config, reference, voltage, kp, kd) -> dict:
    """Worst case of every quantity over the frequency scales 1 and 1 +- delta (the config's
    largest ``frequency_uncertainty``)."""
    delta = max(cfg.beam.frequency_uncertainty)
    worst: dict = {}
    for s in sorted({1.0, 1.0 - delta, 1.0 + delta}):
        pk = simulate_linear(cfg, reference, voltage, kp, kd, s)
        for k, v in pk.items():
            if k == "base_position":
                old = worst.get(k, (np.inf, -np.inf))
                worst[k] = (min(old[0], v[0]), max(old[1], v[1]))
            else:
                worst[k] = max(worst.get(k, 0.0), v)
    return worst


def _limits(cfg: Config) -> dict:
    X = cfg.constraints.state
    return {"tip_deflection": min(abs(b) for b in X.bounds("tip_deflection")),
            "tip_deflection_rate": min(abs(b) for b in X.bounds("tip_deflection_rate")),
            "base_position": X.bounds("base_position"),
            "base_velocity": min(abs(b) for b in X.bounds("base_velocity")),
            "input": cfg.stage.input_limit}


def _violations(peaks: dict, limits: dict) -> list[str]:
    out = []
    for k, pk in peaks.items():
        lim = limits[k]
        if k == "base_position":
            if pk[0] < lim[0] or pk[1] > lim[1]:
                out.append(f"base_position reaches [{pk[0]:.4g}, {pk[1]:.4g}] m outside X = "
                           f"[{lim[0]:g}, {lim[1]:g}] m")
        elif pk > lim:
            unit = {"tip_deflection": "m", "tip_deflection_rate": "m/s",
                    "base_velocity": "m/s", "input": "V"}[k]
            what = "u_M" if k == "input" else "its X bound"
            out.append(f"|{k}| reaches {pk:.4g} {unit} > {what} {lim:g} {unit}")
    return out


def default_period(cfg: Config) -> tuple[float, float]:
    """``(period, settle)`` in seconds: a period that puts about two frequency lines in the
    half-power band :math:`2\\zeta_1\\omega_1` of mode 1 (4 to 40 s), and a settling time of
    six decay times :math:`1/(\\zeta_1\\omega_1)`."""
    bm = model_modes(cfg)
    zeta = max(float(bm.damping[0]), 0.002)
    f1 = float(bm.omega[0]) / (2 * np.pi)
    period = float(min(40.0, max(4.0, math.ceil(1.0 / (zeta * f1)))))
    return period, 6.0 / (zeta * float(bm.omega[0]))


def default_band(cfg: Config) -> tuple[float, float]:
    """Half the first mode's frequency to 1.3 times the last modelled one (Hz)."""
    bm = model_modes(cfg)
    return (round(0.5 * float(bm.omega[0]) / (2 * np.pi), 2),
            round(1.3 * float(bm.omega[-1]) / (2 * np.pi), 1))


def excitation(cfg: Config, signal: str = "multisine", band: tuple[float, float] | None = None,
               amplitude: float | None = None, duration: float | None = None,
               periods: int = 8, seed: int = 0, carrier: bool = True) -> Excitation:
    r"""Build an excitation and check it on the config's model under the stabiliser
    (:data:`STABILISER`).

    The stage part moves the base to the centre of X' and sweeps it with two slow sines
    (:data:`SWEEP_FREQUENCIES`), large enough for the friction terms, small enough that the
    quasi-static deflection :math:`\sum_i |\varphi_i(L)M_{qi}|\,\ddot p_b/\omega_i^2` stays
    under 30 % of X. The beam part adds the periodic broadband ``signal`` (peak ``amplitude``
    V) while the base follows a slow constant-speed carrier across
    :data:`CARRIER_FRACTION` of X' (``carrier=True``; else it is held at the centre): a
    sliding stage sees a constant Coulomb force, a held one sticks and slips at random
    (the noise of the velocity feedback), which distorts the base-to-tip response near the
    first mode (docs/paper-notes.md N34). Every sample is simulated on the linear model with the
    config's frequencies times 1 and :math:`1\pm\delta` (``[beam] frequency_uncertainty``);
    the worst case of :math:`|w|, |\dot w|, p_b, |\dot p_b|` must lie in X and :math:`|u|`
    within :math:`u_M`.

    Parameters
    ----------
    signal : {"chirp", "multisine", "prbs"}
        Periodic log chirp over each period; Schroeder-phase multisine on every line in the
        band; maximum-length binary sequence with a bit clock of 2.5 ``band[1]``.
    band : (f1, f2), Hz
        Default :func:`default_band`.
    amplitude : float, V
        Peak of r; default: :data:`DEFAULT_MARGIN` of the largest one the model allows.
    duration : float, s
        Default: the stage part, the settling and ``periods`` periods.
    periods : int
        Averaged periods when ``duration`` is not given (at least 4).
    carrier : bool
        The base slides during the beam part (default) or is held.

    Raises
    ------
    ExcitationError
        Naming the parameter, its value and the condition, or, for a signal that would leave
        X or u_M, the peaks and the largest admissible amplitude.
    """
    fs = cfg.inner.sample_rate
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ExcitationError(f"--seed = {seed!r}: must be an integer >= 0")
    if signal not in SIGNALS:
        raise ExcitationError(f"--signal = {signal!r}: must be one of {', '.join(SIGNALS)}")
    if band is None:
        band = default_band(cfg)
    f1, f2 = (float(b) for b in band)
    if not (np.isfinite(f1) and np.isfinite(f2) and 0 < f1 < f2):
        raise ExcitationError(f"--band = {f1:g},{f2:g}: must be 0 < F1 < F2 (Hz)")
    if not f2 < 0.4 * fs:
        raise ExcitationError(f"--band = {f1:g},{f2:g}: F2 must be below 0.4 x the sample "
                              f"rate = {0.4 * fs:g} Hz")
    T, settle = default_period(cfg)
    if 1.0 / T > f1 / 2:
        T = math.ceil(2.0 / f1)      # at least two lines below f1
    P = int(round(T * fs))
    unit, P = _unit_signal(signal, (f1, f2), P, fs, seed)
    T = P / fs
    n_settle = max(1, math.ceil(settle / T))
    lo, hi = cfg.constraints.reference.bounds("base_position")
    start = lo + 0.5 * (1 - CARRIER_FRACTION) * (hi - lo) if carrier else None
    stage = _stage_reference(cfg, fs, start)
    n0 = len(stage)
    if duration is None:
        n_avg = periods
    else:
        if not (np.isfinite(duration) and duration > 0):
            raise ExcitationError(f"--duration = {duration!r}: must be finite and > 0 (s)")
        n_avg = int((duration * fs - n0) // P) - n_settle
    if n_avg < 4:
        need = (n0 + (n_settle + 4) * P) / fs
        raise ExcitationError(f"--duration = {duration!r} s: too short for 4 averaged "
                              f"periods of {T:g} s after {n_settle} settling period(s) and the "
                              f"{n0 / fs:g} s stage part: needs >= {need:g} s")
    n_per = n_settle + n_avg
    n = n0 + n_per * P
    reference = np.zeros((n, 3))
    reference[:n0] = stage
    reference[n0:, 0] = stage[-1, 0]
    if carrier:
        tb = np.arange(n - n0) / fs
        speed = min(CARRIER_SPEED_LIMIT, CARRIER_FRACTION * (hi - lo) / (tb[-1] + 1 / fs))
        sr = np.clip(tb / CARRIER_RAMP, 0, 1)     # velocity: minimum-jerk 0 -> speed
        vel = speed * (10 * sr**3 - 15 * sr**4 + 6 * sr**5)
        pos = np.cumsum(vel) / fs
        reference[n0:, 0] += pos - pos[0]
        reference[n0:, 1] = vel
        reference[n0:, 2] = np.gradient(vel, 1 / fs)
    kp, kd = stabiliser_gains()
    limits = _limits(cfg)
    if amplitude is None:
        probe = np.zeros(n0 + (n_settle + 1) * P)
        probe[n0:] = np.tile(unit, n_settle + 1)
        pk = _check(cfg, reference[:len(probe)] * 0.0, probe, kp, kd)
        c = stage[-1, 0]
        room = {"tip_deflection": limits["tip_deflection"],
                "tip_deflection_rate": limits["tip_deflection_rate"],
                "base_velocity": limits["base_velocity"], "input": limits["input"],
                "base_position": min(c - limits["base_position"][0],
                                     limits["base_position"][1] - c)}
        per_volt = {k: (max(abs(v[0]), abs(v[1])) if k == "base_position" else v)
                    for k, v in pk.items()}
        amplitude = DEFAULT_MARGIN * min(room[k] / per_volt[k] for k in room if per_volt[k] > 0)
    amplitude = float(amplitude)
    if not (np.isfinite(amplitude) and amplitude > 0):
        raise ExcitationError(f"--amplitude = {amplitude!r}: must be finite and > 0 (V)")
    voltage = np.zeros(n)
    voltage[n0:] = amplitude * np.tile(unit, n_per)
    peaks = _check(cfg, reference, voltage, kp, kd)
    bad = _violations(peaks, limits)
    if bad:
        # the broadband part is linear in the amplitude: the largest one that fits
        probe = voltage.copy()
        probe[:n0] = 0.0
        probe = probe[:n0 + (n_settle + 1) * P]
        pb = _check(cfg, reference[:len(probe)] * 0.0, probe, kp, kd)
        c = stage[-1, 0]
        ratio = min(limits["tip_deflection"] / pb["tip_deflection"],
                    limits["tip_deflection_rate"] / pb["tip_deflection_rate"],
                    limits["base_velocity"] / pb["base_velocity"],
                    limits["input"] / pb["input"])
        raise ExcitationError(
            f"--amplitude = {amplitude:g} V ({signal}, band {f1:g}-{f2:g} Hz) would leave the "
            f"limits on the model (frequencies x 1, 1 +- {max(cfg.beam.frequency_uncertainty):g}"
            f", under the {STABILISER}): " + "; ".join(bad)
            + f"; the largest amplitude the model allows is about {amplitude * ratio:.3g} V")
    return Excitation(sample_rate=fs, reference=reference, voltage=voltage, signal=signal,
                      band=(f1, f2), amplitude=amplitude, period_samples=P, beam_start=n0,
                      analysis_start=n0 + n_settle * P, kp=kp, kd=kd,
                      peaks={k: (v, limits[k]) for k, v in peaks.items()})


#: First line of an excitation file.
EXCITATION_FORMAT = "# flexbeam excitation, format 1"
#: Columns and units of an excitation file.
EXCITATION_COLUMNS = ("t", "p_ref", "v_ref", "a_ref", "r")
EXCITATION_UNITS = ("s", "m", "m/s", "m/s^2", "V")


def write_excitation(exc: Excitation, path) -> None:
    """Write ``exc`` (atomically): a first line :data:`EXCITATION_FORMAT`, ``# key = value``
    lines (sample_rate, signal, band, amplitude, period_samples, beam_start,
    analysis_start, kp, kd, stabiliser), the column row :data:`EXCITATION_COLUMNS`, the unit
    row :data:`EXCITATION_UNITS`, one row per sample."""
    from ..files import atomic_write

    head = {"sample_rate": repr(exc.sample_rate), "signal": exc.signal,
            "band": f"{exc.band[0]!r},{exc.band[1]!r}", "amplitude": repr(exc.amplitude),
            "period_samples": exc.period_samples, "beam_start": exc.beam_start,
            "analysis_start": exc.analysis_start, "kp": repr(exc.kp), "kd": repr(exc.kd),
            "stabiliser": STABILISER}
    data = np.column_stack([exc.t, exc.reference, exc.voltage])
    with atomic_write(path, "w", newline="\n") as fh:
        fh.write(EXCITATION_FORMAT + "\n")
        for k, v in head.items():
            fh.write(f"# {k} = {v}\n")
        fh.write(",".join(EXCITATION_COLUMNS) + "\n" + ",".join(EXCITATION_UNITS) + "\n")
        np.savetxt(fh, data, fmt="%.17g", delimiter=",")


def read_excitation(path) -> Excitation:
    """Read a file of :func:`write_excitation`.

    Raises
    ------
    ExcitationError
        Naming the file, the key or column, the sample and the condition.
    """
    src = str(path)
    try:
        with open(path, encoding="utf-8") as fh:
            first = fh.readline().strip()
            if first != EXCITATION_FORMAT:
                raise ExcitationError(f"{src}: line 1 = {first[:60]!r}: must be "
                                      f"{EXCITATION_FORMAT!r}")
            head, line = {}, fh.readline()
            while line.startswith("#"):
                k, _, v = line[1:].partition("=")
                head[k.strip()] = v.strip()
                line = fh.readline()
            names = [c.strip() for c in line.split(",")]
            units = [c.strip() for c in fh.readline().split(",")]
            rows = fh.read().splitlines()
    except OSError as exc:
        raise ExcitationError(f"{src}: cannot be read ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise ExcitationError(f"{src}: not UTF-8 text (byte {exc.start})") from None
    if tuple(names) != EXCITATION_COLUMNS or tuple(units) != EXCITATION_UNITS:
        raise ExcitationError(f"{src}: columns {names} with units {units}: must be "
                              f"{list(EXCITATION_COLUMNS)} with units {list(EXCITATION_UNITS)}")
    try:
        fs = float(head["sample_rate"])
        f1, f2 = (float(x) for x in head["band"].split(","))
        ints = {k: int(head[k]) for k in ("period_samples", "beam_start", "analysis_start")}
        kp, kd, amp = float(head["kp"]), float(head["kd"]), float(head["amplitude"])
        signal = head["signal"]
    except (KeyError, ValueError) as exc:
        raise ExcitationError(f"{src}: header: a key is missing or not a number ({exc})") \
            from None
    try:
        data = np.loadtxt(rows, delimiter=",", ndmin=2)
    except ValueError as exc:
        raise ExcitationError(f"{src}: a sample is not 5 numbers ({exc})") from None
    for j, c in enumerate(EXCITATION_COLUMNS):
        bad = np.flatnonzero(~np.isfinite(data[:, j]))
        if len(bad):
            raise ExcitationError(f"{src}: column '{c}', sample {bad[0]}: not finite")
    d = np.diff(data[:, 0])
    bad = np.flatnonzero(np.abs(d - 1.0 / fs) > 1e-6 / fs)
    if len(bad):
        raise ExcitationError(f"{src}: column 't', sample {bad[0] + 1}: not on the grid of "
                              f"sample_rate = {fs:g} Hz")
    return Excitation(sample_rate=fs, reference=np.ascontiguousarray(data[:, 1:4]),
                      voltage=np.ascontiguousarray(data[:, 4]), signal=signal, band=(f1, f2),
                      amplitude=amp, kp=kp, kd=kd, **ints)
