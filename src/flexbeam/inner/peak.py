"""Exact worst-case peaks of the sampled inner loop on the declared truth: the l1 certificate."""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace

import numpy as np
from scipy.linalg import solve_discrete_lyapunov

from ..config import CONSTRAINED_OUTPUTS, Config
from ..model.plant import state_space, zoh
from .certificate import Check, CheckList

__all__ = ["SampledLoop", "ChannelPeak", "PeakBound", "LoopPeaks", "L1Certificate",
           "sampled_loop", "loop_peaks", "truth_vertices", "l1_certificate",
           "worst_disturbance", "MismatchPeak", "reference_mismatch_peak", "reference_augmented", "Counterexample", "counterexample", "certificate_text",
           "power_row_norms", "CHANNELS", "CLIP_OUTPUTS", "POWER_CHUNK"]

#: Exogenous inputs of the loop, each bounded sample by sample: the matched disturbance
#: (:math:`|\Delta'| \le d`), the two sensors' quantisation errors (:math:`\le q/2`), and the
#: reference mismatch (the reference model's state and input, within X' and the budget).
CHANNELS = ("disturbance", "quantisation", "reference_mismatch")
#: Signals whose peak must stay below a clip (or band) of the law for it to act linearly.
CLIP_OUTPUTS = ("law_input", "disturbance_estimate", "mode_damping", "lyapunov_level")

#: Samples of the impulse responses summed exactly; the rest is bounded (see :func:`_l1`).
DEFAULT_HORIZON = 60_000
#: Block length of the tail bound (samples).
TAIL_BLOCK = 8192
#: Powers of the loop's matrix formed per matrix product in :func:`_l1` (samples).
POWER_CHUNK = 250


@dataclass(frozen=True)
class SampledLoop:
    r"""The linear part of the shipped inner loop, sampled, in error coordinates.

    The truth :math:`x_t` (``truth_modes`` modes at frequencies ``scale`` times the nominal),
    the Kalman prediction :math:`\hat x_p`, the reference model (one mode) :math:`x_r`,
    with :math:`e_t = x_t - E x_r`, :math:`e_p = \hat x_p - F x_r`:

    .. math::

        \hat e &= e_p + L(C_t e_t - C_e e_p + v),\qquad u - u_r = -G\hat e,\\
        e_t^+ &= A_t e_t + B_t(u - u_r + \Delta') + (A_tE - EA_n)x_r + (B_t - EB_n)u_r,\\
        e_p^+ &= A_e\hat e + B_e(u - u_r) + (A_eF - FA_n)x_r + (B_e - FB_n)u_r,

    with :math:`G` the law's linear part: :math:`K` on the controller's states, 1 on
    :math:`\hat\Delta` and the mode damping :math:`K_\text{modes}`. Valid while no clip acts
    (:math:`|\hat\Delta| \le \bar d`, the damping within its limit, :math:`V \le c_1`,
    :math:`|u| \le u_M`), which the certificate checks.

    Attributes
    ----------
    A : ndarray (n, n)
        Closed-loop matrix on :math:`(e_t, e_p)`.
    inputs : dict
        Channel -> ``(B, bound)``: input matrix ``(n, m)`` and per-column bound ``(m,)``
        (:data:`CHANNELS`).
    feedthrough : dict
        Channel -> ``(m_out, m)`` direct terms of the outputs.
    outputs : dict
        Signal name -> row index into ``C``.
    C : ndarray (n_out, n)
    scale : tuple of float
        Truth frequency scale per mode.
    tip_mass_scale : float
    reference_rows : dict
        Constrained output -> row ``(n_r,)`` with which the truth's own signal is
        :math:`C_t x_t = C_t e_t + C_tE\,x_r` (the first term is the row of ``C``).
    innovation : ndarray (2, n)
        The Kalman filter's innovation :math:`\nu = C_\nu e + v` (the quantisation errors
        :math:`v` enter with the identity).
    law_target : ndarray (n,)
        The column through which an input term added to the law acts on the state (with the
        output ``law_input`` receiving it directly).
    youla_states : int
        The last ``youla_states`` states are the Youla filter's (:mod:`flexbeam.inner.youla`).
    """

    A: np.ndarray
    inputs: dict
    feedthrough: dict
    outputs: dict
    C: np.ndarray
    scale: tuple
    tip_mass_scale: float
    reference_rows: dict = None
    innovation: np.ndarray = None
    law_target: np.ndarray = None
    youla_states: int = 0

    @property
    def spectral_radius(self) -> float:
        return float(max(abs(np.linalg.eigvals(self.A))))


def _truth(cfg: Config, scale, tip_mass_scale: float):
    modes = max(cfg.simulation.truth_modes, cfg.modes)
    base = state_space(cfg, modes).modes.omega
    om = tuple(float(w * s) for w, s in zip(base, scale))
    beam = replace(cfg.beam, measured_frequencies=om,
                   tip_mass=cfg.beam.tip_mass * tip_mass_scale)
    return state_space(replace(cfg, beam=beam), modes)


def sampled_loop(cfg: Config, design, scale=None, tip_mass_scale: float = 1.0) -> SampledLoop:
    r"""The loop of :class:`SampledLoop` for ``design`` (with ``[inner] estimator =
    "kalman"``) on the truth at frequency ``scale`` (per truth mode; default all 1).

    Raises
    ------
    ValueError
        For a design without the Kalman filter (the paper's differencing has no finite-order
        linear form of this kind here), or a scale of the wrong length.
    """
    est = design.estimator
    if est is None:
        raise ValueError("the l1 certificate needs [inner] estimator = \"kalman\" (the "
                         "differencing estimator is not modelled)")
    n_modes = max(cfg.simulation.truth_modes, cfg.modes)
    scale = (1.0,) * n_modes if scale is None else tuple(float(s) for s in scale)
    if len(scale) != n_modes:
        raise ValueError(f"scale = {scale}: needs one value per truth mode ({n_modes})")
    T = 1.0 / design.sample_rate
    tm = _truth(cfg, scale, tip_mass_scale)
    ref = design.model
    At, Bt = zoh(tm.A, tm.B, T)
    An, Bn = zoh(ref.A, ref.B, T)
    Bt, Bn = Bt[:, 0], Bn[:, 0]
    nt, ne, nr, l = At.shape[0], est.n, An.shape[0], ref.n_modes
    # embeddings of the reference state: its modes, then the stage (position, velocity)
    E = np.zeros((nt, nr))
    F = np.zeros((ne, nr))
    for j in range(2 * l):
        E[j, j] = F[j, j] = 1.0
    E[nt - 2, nr - 2] = E[nt - 1, nr - 1] = 1.0
    F[est.ref_index[-2], nr - 2] = F[est.ref_index[-1], nr - 1] = 1.0
    Ct = np.vstack([tm.output("tip_deflection"), tm.output("base_position")])
    G = np.zeros(ne)
    G[est.ref_index] = design.K
    G[est.disturbance_index] += 1.0
    G = G + est.K_modes
    # eh = Hx [e_t; e_p] + Hv v
    Hx = np.hstack([est.L @ Ct, np.eye(ne) - est.L @ est.C])
    Hv = est.L
    delay = int(getattr(est, "delay", 0))
    yq = est.youla
    nq = 0 if yq is None else yq.n
    m = nt + ne                           # truth and prediction; then (delay) the held input,
    n = m + delay + nq                    # then the Youla filter's state
    A = np.zeros((n, n))
    A[:nt, :nt] = At
    A[nt:m, :m] = est.A @ Hx
    bu = np.r_[Bt, est.B]
    # the innovation nu = Cin [e_t; e_p] + v; the law u - u_r = -G eh + Cq xi + Dq nu
    Cin = np.hstack([Ct, -est.C])
    law_x = np.zeros(n)
    law_x[:m] = -G @ Hx
    law_v = -G @ Hv
    if nq:
        law_x[:m] += yq.D[:2] @ Cin
        law_x[m + delay:] = yq.C
        law_v = law_v + yq.D[:2]
        A[m + delay:, :m] = yq.B[:, :2] @ Cin
        A[m + delay:, m + delay:] = yq.A
        if yq.D[2] != 0.0:
            raise ValueError("the Youla filter has no direct gain on u_r")
    # the row that receives the law: the plant and the prediction now, or (delay) the held
    # input h = u_{k-1} - u_{r,k-1}, which drives them over the next sample
    target = np.r_[bu, np.zeros(n - m)]
    if delay:
        A[:m, m] = bu
        target = np.eye(n)[m]
    A += np.outer(target, law_x)
    pad = np.zeros(n - m)
    B_dist = np.r_[Bt, np.zeros(ne), pad][:, None]
    B_q = np.vstack([np.zeros((nt, 2)), est.A @ Hv, np.zeros((delay, 2)),
                     np.zeros((nq, 2)) if not nq else yq.B[:, :2]]) + np.outer(target, law_v)
    Mx = np.vstack([At @ E - E @ An, est.A @ F - F @ An, np.zeros((n - m, nr))])
    Mu = np.r_[Bt - E @ Bn, est.B - F @ Bn, pad]
    if nq:
        Mu[m + delay:] = yq.B[:, 2]              # the filter's feedforward states (u_r)
    # the reference's base position never enters (translation invariance): drop its column
    keep = [j for j in range(nr) if j != nr - 2]
    if np.max(np.abs(Mx[:, nr - 2])) > 1e-9 * max(1.0, np.max(np.abs(Mx))):
        raise ValueError("the loop is not translation invariant in the base position")
    B_ref = np.hstack([Mx[:, keep], Mu[:, None]])
    # bounds of the reference mismatch inputs: X' on the reference's outputs (one mode:
    # w = phi_1 q_1, w' = phi_1 q_1'), the stage velocity, and the u_r budget
    Xp = cfg.constraints.reference
    phi = ref.output("tip_deflection")
    ref_bound = []
    for j in keep:
        if j < 2 * l:
            if l != 1:
                raise ValueError("the reference mismatch bound needs a one-mode reference")
            name = "tip_deflection" if j % 2 == 0 else "tip_deflection_rate"
            lo, hi = Xp.bounds(name)
            ref_bound.append(max(abs(lo), abs(hi)) / abs(phi[0]))
        else:
            lo, hi = Xp.bounds("base_velocity")
            ref_bound.append(max(abs(lo), abs(hi)))
    ref_bound.append(design.reference_input_limit)
    q = cfg.simulation.sensor_resolution
    if delay:
        # u_{r,k-1} - u_{r,k}: the reference input changes one sample before the plant sees
        # it (bounded by twice the budget)
        B_ref = np.hstack([B_ref, np.r_[bu, pad][:, None]])
        ref_bound.append(2.0 * design.reference_input_limit)
    inputs = {"disturbance": (B_dist, np.array([design.disturbance_bound])),
              "quantisation": (B_q, np.array([q / 2, q / 2])),
              "reference_mismatch": (B_ref, np.array(ref_bound))}
    # outputs: the four constrained errors, then the clipped signals, then P^(1/2) z
    rows, names = [], []
    for k in CONSTRAINED_OUTPUTS:
        rows.append(np.r_[tm.output(k), np.zeros(ne), pad])
        names.append(k)
    Hx_ = np.hstack([Hx, np.zeros((ne, delay + nq))])
    rows += [law_x, Hx_[est.disturbance_index], est.K_modes @ Hx_]
    names += ["law_input", "disturbance_estimate", "mode_damping"]
    Lp = np.linalg.cholesky(design.P).T            # z'Pz = |Lp z|^2
    zrows = Lp @ Hx_[est.ref_index]
    rows += list(zrows)
    names += [f"_z{i}" for i in range(zrows.shape[0])]
    C = np.array(rows)
    D_q = np.vstack([np.zeros((4, 2)), law_v, Hv[est.disturbance_index], est.K_modes @ Hv,
                     Lp @ Hv[est.ref_index]])
    feed = {"disturbance": np.zeros((C.shape[0], 1)), "quantisation": D_q,
            "reference_mismatch": np.zeros((C.shape[0], B_ref.shape[1]))}
    return SampledLoop(A=A, inputs=inputs, feedthrough=feed,
                       outputs={k: i for i, k in enumerate(names)}, C=C, scale=scale,
                       tip_mass_scale=float(tip_mass_scale),
                       reference_rows={k: tm.output(k) @ E for k in CONSTRAINED_OUTPUTS},
                       innovation=np.hstack([Cin, np.zeros((2, n - m))]), law_target=target,
                       youla_states=nq)


def power_row_norms(C, A, W, count: int, chunk: int = POWER_CHUNK):
    r""":math:`\sqrt{c_iA^kWA^{k\top}c_i^\top}` for :math:`k <` ``count``, per row
    :math:`c_i` of :math:`C`: shape ``(count, p)``. The rows :math:`CA^k` are formed
    ``chunk`` powers at a time: the first ``chunk`` by :math:`R_{k+1} = R_kA`, then
    :math:`R_{k+m} = R_kA^m`, so that each chunk, and its quadratic forms, is one matrix
    product (these norms enter only the bounds of tails; on the default config they agree
    with the sample-by-sample recursion within 4e-8 relative: docs/paper-notes.md N45)."""
    p, n = C.shape
    m = max(1, min(chunk, count))
    R, Rk = np.empty((m, p, n)), np.array(C, dtype=float)
    for i in range(m):
        R[i] = Rk
        Rk = Rk @ A
    Am = np.linalg.matrix_power(A, m)
    flat = R.reshape(m * p, n)
    out = np.empty((count, p))
    for k0 in range(0, count, m):
        c = min(m, count - k0)
        rows = flat[:c * p]
        out[k0:k0 + c] = np.sqrt(np.maximum(np.einsum("ij,ij->i", rows @ W, rows),
                                            0.0)).reshape(c, p)
        flat = flat @ Am
    return out


def _l1(A, B, C, D, horizon, block=TAIL_BLOCK, chunk=POWER_CHUNK):
    r"""``(exact, tail)`` of :func:`_l1_sums`, remembered across processes
    (:func:`flexbeam.cache.cached_arrays`, namespace ``l1``): keyed on the four matrices
    (dtype, shape, memory order and bytes), ``horizon``, ``block``, ``chunk``, scipy's
    version and the bytes of this file, so that any change of an input or of the code
    misses. The stored arrays are the computed ones, bit for bit (docs/paper-notes.md N45,
    session 14)."""
    from pathlib import Path

    from ..cache import cached_arrays, distribution_version

    arrays = tuple(np.asarray(a) for a in (A, B, C, D))
    key = ("l1", distribution_version("scipy"), int(horizon), int(block), int(chunk)) + tuple(
        x for a in arrays for x in (bool(a.flags.c_contiguous), bool(a.flags.f_contiguous), a))

    def compute():
        exact, tail = _l1_sums(*arrays, horizon, block=block, chunk=chunk)
        return {"exact": exact, "tail": tail}

    value = cached_arrays("l1", key, (Path(__file__),), compute)
    return value["exact"], value["tail"]


def _l1_sums(A, B, C, D, horizon, block=TAIL_BLOCK, chunk=POWER_CHUNK):
    r""":math:`\sum_{k\ge0} |h_k|` per (output, input) pair, :math:`h_0 = D`,
    :math:`h_{k+1} = CA^kB`: summed exactly over ``horizon`` samples, plus a bound of the
    tail. With :math:`M` = ``block`` and :math:`S` from :math:`(A^M)^TSA^M - S = -I`,
    :math:`\|A^{jM}x\|_S \le \gamma^j\|x\|_S`, :math:`\gamma^2 = 1 - 1/\lambda_{max}(S)`,
    so :math:`\sum_{k\ge N}|cA^kb| \le \sum_{i<M}\|cA^i\|_{S^{-1}}\,
    \|A^Nb\|_S / (1-\gamma)`.

    The states :math:`A^kb` of each input column come from the recursion
    :math:`x_{k+1} = Ax_k` (products by :math:`A^m`, fewer of them, lost 25 to 400 times
    more accuracy on the default config's badly scaled loop: docs/paper-notes.md N45); their outputs
    ``chunk`` samples at a time are one matrix product."""
    total = np.abs(D).astype(float)
    p, n = C.shape
    m = max(1, min(chunk, horizon))
    CT = np.ascontiguousarray(C.T)
    Xs = np.empty((m, n))
    X = np.empty((n, B.shape[1]))
    for col in range(B.shape[1]):
        x = np.array(B[:, col], dtype=float)
        for k0 in range(0, horizon, m):
            c = min(m, horizon - k0)
            for i in range(c):
                Xs[i] = x
                x = A @ x
            total[:, col] += np.abs(Xs[:c] @ CT).sum(axis=0)
        X[:, col] = x
    AM = np.linalg.matrix_power(A, block)
    S = solve_discrete_lyapunov(AM.T, np.eye(A.shape[0]))
    S = 0.5 * (S + S.T)
    lam = np.linalg.eigvalsh(S)
    if not lam[0] > 0:
        raise ValueError("the closed loop is not stable (no Lyapunov matrix)")
    gamma = np.sqrt(max(0.0, 1.0 - 1.0 / lam[-1]))
    Si = np.linalg.inv(S)
    acc = power_row_norms(C, A, Si, block, chunk).sum(axis=0)
    xS = np.sqrt(np.maximum(np.einsum("ij,ij->j", X, S @ X), 0.0))
    tail = np.outer(acc, xS) / (1.0 - gamma)
    return total, tail


@dataclass(frozen=True)
class ChannelPeak:
    """The bound of one signal from one input channel: ``value`` = ``exact`` + ``tail``."""

    exact: float
    tail: float

    @property
    def value(self) -> float:
        return self.exact + self.tail


@dataclass(frozen=True)
class PeakBound:
    r"""Worst-case peak of one signal over every admissible input sequence:
    :math:`\sup_k |y_k| \le \sum_c \sum_j \|h_{c,j}\|_1 \bar w_{c,j}` (exact for one
    channel; the sum over channels is a bound)."""

    signal: str
    by_channel: dict

    @property
    def value(self) -> float:
        return float(sum(p.value for p in self.by_channel.values()))


@dataclass(frozen=True)
class LoopPeaks:
    """Peaks of every signal of one :class:`SampledLoop`."""

    loop: SampledLoop
    peaks: dict
    spectral_radius: float

    def __getitem__(self, name: str) -> PeakBound:
        return self.peaks[name]


def loop_peaks(loop: SampledLoop, horizon: int = DEFAULT_HORIZON,
               channels=CHANNELS) -> LoopPeaks:
    r"""Every signal's worst-case peak per channel (see :func:`_l1`). The Lyapunov level
    :math:`V = |L_Pz|^2` is bounded by :math:`\sum_i (\sup|(L_Pz)_i|)^2`.

    Raises
    ------
    ValueError
        If the loop is not stable.
    """
    rho = loop.spectral_radius
    if not rho < 1.0:
        raise ValueError(f"the sampled loop at frequency scale {loop.scale} is not stable "
                         f"(spectral radius {rho:.6g})")
    per = {}
    for ch in channels:
        B, bound = loop.inputs[ch]
        exact, tail = _l1(loop.A, B, loop.C, loop.feedthrough[ch], horizon)
        per[ch] = (exact @ bound, tail @ bound)
    peaks = {}
    for name, i in loop.outputs.items():
        if name.startswith("_z"):
            continue
        peaks[name] = PeakBound(name, {ch: ChannelPeak(float(per[ch][0][i]), float(per[ch][1][i]))
                                       for ch in channels})
    zi = [i for k, i in loop.outputs.items() if k.startswith("_z")]
    level = {}
    for ch in channels:
        # the square of a sum of per-channel peaks: accumulate per component first
        level[ch] = (per[ch][0][zi], per[ch][1][zi])
    comp = sum(level[ch][0] + level[ch][1] for ch in channels)
    v = float(np.sum(comp ** 2))
    share = {ch: float(np.sum((level[ch][0] + level[ch][1]) * comp)) for ch in channels}
    tot = sum(share.values()) or 1.0
    peaks["lyapunov_level"] = PeakBound("lyapunov_level", {
        ch: ChannelPeak(v * share[ch] / tot, 0.0) for ch in channels})
    return LoopPeaks(loop=loop, peaks=peaks, spectral_radius=rho)


def truth_vertices(cfg: Config, combinations: bool = False) -> list[tuple]:
    r"""Frequency scales checked: nominal and :math:`1 \pm \delta_i` on every mode at once,
    or (``combinations``) every combination of :math:`\{1-\delta_i, 1, 1+\delta_i\}`."""
    n = max(cfg.simulation.truth_modes, cfg.modes)
    d = [cfg.beam.frequency_uncertainty_of(i) for i in range(n)]
    if combinations:
        return sorted(set(itertools.product(*[(1 - x, 1.0, 1 + x) for x in d])))
    out = [tuple([1.0] * n)]
    if any(d):
        out += [tuple(1 - x for x in d), tuple(1 + x for x in d)]
    return out


@dataclass(frozen=True)
class L1Certificate(CheckList):
    r"""The certificate of the sampled loop on the declared truth by exact worst-case peaks.

    At every frequency vertex: the loop is stable, the law stays linear (its clips and the
    band :math:`V \le c_1` are never reached) and the errors stay within :math:`X - X'`, for
    every disturbance :math:`|\Delta'| \le d`, quantisation error :math:`\le q/2` and
    reference within X' and the budget. Where every check holds, the peaks bound the loop as
    it runs (from rest on the reference, at these vertices; between them the peaks are not
    proven monotone, see docs/paper-notes.md N30).

    Attributes
    ----------
    checks : tuple of Check
        Per vertex and signal: the bound (``value``), the limit and the margin.
    vertices : tuple of LoopPeaks
    worst : Check
        The check with the least relative margin.
    """

    checks: tuple
    vertices: tuple
    notes: tuple = ()


def _limits(cfg: Config, design) -> dict:
    X, Xp = cfg.constraints.state, cfg.constraints.reference
    lim = {}
    for k in CONSTRAINED_OUTPUTS:
        (lo, hi), (plo, phi) = X.bounds(k), Xp.bounds(k)
        lim[k] = (min(hi - phi, plo - lo), f"X - X' margin of {k}")
    est = design.estimator
    lim["law_input"] = (design.input_limit - design.reference_input_limit,
                        "u_M - u_r budget: the input never saturates")
    lim["disturbance_estimate"] = (design.integrator_bound,
                                   "dbar: the clip of Delta_hat never acts")
    lim["mode_damping"] = (est.modes_limit if np.any(est.K_modes) else np.inf,
                           "the clip of the mode damping never acts")
    if design.switching != "none":     # a linear law has no band to stay in
        lim["lyapunov_level"] = (design.c1, "c1: the switching term never acts (sigma = Kz)")
    return lim


def l1_certificate(cfg: Config, design, combinations: bool = False,
                   horizon: int = DEFAULT_HORIZON) -> L1Certificate:
    """Check the sampled loop at every vertex of :func:`truth_vertices`, and with a tip mass
    at each end of ``[beam] tip_mass_uncertainty`` when the tip mass is not 0 (see
    :class:`L1Certificate`)."""
    lim = _limits(cfg, design)
    checks, verts = [], []
    dm = cfg.beam.tip_mass_uncertainty if cfg.beam.tip_mass > 0 else 0.0
    masses = (1.0,) if dm == 0 else (1.0 - dm, 1.0, 1.0 + dm)
    for s, m in itertools.product(truth_vertices(cfg, combinations), masses):
        loop = sampled_loop(cfg, design, s, tip_mass_scale=m)
        tag = "x".join(f"{v:g}" for v in s) + ("" if m == 1.0 else f",tip mass x{m:g}")
        rho = loop.spectral_radius
        checks.append(Check(f"stable@{tag}", rho, 1.0, "<",
                            f"spectral radius of the sampled loop, frequencies x {tag}"))
        if not rho < 1.0:
            continue
        lp = loop_peaks(loop, horizon)
        verts.append(lp)
        for name, (limit, what) in lim.items():
            if not np.isfinite(limit):
                continue
            pb = lp[name]
            parts = ", ".join(f"{ch} {p.value:.3g}" for ch, p in pb.by_channel.items())
            checks.append(Check(f"{name}@{tag}", pb.value, limit, "<=",
                                f"worst-case peak ({parts}) <= {what}"))
    return L1Certificate(checks=tuple(checks), vertices=tuple(verts))


def worst_disturbance(loop: SampledLoop, signal: str, duration: float,
                      sample_rate: float) -> np.ndarray:
    r"""The disturbance sequence (V, one value per sample, ``duration`` long) that drives
    ``signal`` to its disturbance-channel peak at the last sample:
    :math:`\Delta'_k = d\,\mathrm{sign}(h_{N-k})` with :math:`h` the impulse response."""
    N = int(round(duration * sample_rate))
    if N < 2:
        raise ValueError(f"duration = {duration!r}: needs at least two samples")
    B, bound = loop.inputs["disturbance"]
    c = loop.C[loop.outputs[signal]]
    h = np.empty(N)
    x = B[:, 0].copy()
    h[0] = 0.0
    for k in range(1, N):
        h[k] = c @ x
        x = loop.A @ x
    return bound[0] * np.sign(h[::-1])


@dataclass(frozen=True)
class Counterexample:
    r"""The disturbance of the nominal vertex that drives a constrained error furthest beyond
    its margin (the disturbance channel alone), for ``flexbeam simulate --disturbance
    file:PATH --target 0``.

    Attributes
    ----------
    signal : str
        Constrained output.
    values : ndarray
        :math:`\Delta'_k` (V), one per inner sample.
    period : float
        Inner sample period (s).
    linear_peak : float
        The peak of ``signal`` that this sequence gives on the linear loop at its last sample.
    margin : float
        The X - X' margin of ``signal``.
    """

    signal: str
    values: np.ndarray
    period: float
    linear_peak: float
    margin: float


def counterexample(cfg: Config, design, duration: float = 3.0) -> Counterexample:
    """The :class:`Counterexample` of the nominal truth (see :func:`worst_disturbance`)."""
    loop = sampled_loop(cfg, design)
    lp = loop_peaks(loop, channels=("disturbance",))
    lim = _limits(cfg, design)
    signal = max(CONSTRAINED_OUTPUTS,
                 key=lambda k: lp[k].by_channel["disturbance"].value / lim[k][0])
    rate = design.sample_rate
    v = worst_disturbance(loop, signal, duration, rate)
    # the linear loop's response to it, at the last sample
    B = loop.inputs["disturbance"][0][:, 0]
    c = loop.C[loop.outputs[signal]]
    x = np.zeros(loop.A.shape[0])
    for w in v[:-1]:
        x = loop.A @ x + B * w
    return Counterexample(signal=signal, values=v, period=1.0 / rate,
                          linear_peak=float(abs(c @ x)), margin=lim[signal][0])


def certificate_text(cert: L1Certificate) -> str:
    """Lines for ``flexbeam design``: per vertex, every check with value, limit and margin,
    and the share of each channel."""
    lines = ["  the sampled loop on the declared truth, exact worst-case peaks (l1) over every "
             "reference within X' and the budget, linear while no clip acts: "
             + ("CERTIFIED" if cert.certified else "NOT CERTIFIED")]
    for c in cert.checks:
        name, _, tag = c.name.partition("@")
        margin = c.limit - c.value
        lines.append(f"    [{'ok' if c.ok else 'FAIL'}] x{tag:<12s} {name:22s} {c.value:11.4g} "
                     f"{c.relation} {c.limit:<9.4g} margin {margin:+.3g}")
    w = cert.worst
    lines.append(f"    worst: {w.name}, {w.value / w.limit:.3g} x its limit ({w.description})")
    return "\n".join(lines)


@dataclass(frozen=True)
class MismatchPeak:
    r"""The exact worst case of one error over admissible references (see
    :func:`reference_mismatch_peak`).

    Attributes
    ----------
    signal : str
    value : float
        :math:`\max |e(N)|` over the admissible :math:`u_r` sequences.
    u_r : ndarray
        The maximising sequence, one value per planning step from rest.
    horizon : float
        Its length (s).
    box_bound : float
        The reference-mismatch channel of :func:`loop_peaks` (the reference anywhere in X' at
        every sample): an upper bound of ``value``.
    """

    signal: str
    value: float
    u_r: np.ndarray
    horizon: float
    box_bound: float


def reference_augmented(loop: SampledLoop, design) -> tuple[np.ndarray, np.ndarray]:
    r"""The loop driven by the reference itself: the state :math:`(e, x_r[, u_{r,k-1}])`
    with the reference model at the inner rate, and :math:`u_r` (one value per inner sample)
    as the only input, the reference-mismatch channel of :class:`SampledLoop` closed through
    the reference's state. Returns ``(A_a, B_a)``."""
    T = 1.0 / design.sample_rate
    An, Bn = zoh(design.model.A, design.model.B, T)
    n, nr = loop.A.shape[0], An.shape[0]
    B_ref = loop.inputs["reference_mismatch"][0]
    keep = [j for j in range(nr) if j != nr - 2]
    delay = B_ref.shape[1] - len(keep) - 1       # a u_{r,k-1} - u_{r,k} column with the delay
    na = n + nr + delay
    Aa = np.zeros((na, na))
    Aa[:n, :n] = loop.A
    Aa[:n, n + np.array(keep)] = B_ref[:, :len(keep)]
    Aa[n:n + nr, n:n + nr] = An
    Ba = np.r_[B_ref[:, len(keep)], Bn[:, 0], np.zeros(delay)]
    if delay:               # the last u_r as a state: the step u_{r,k-1} - u_{r,k}
        step = B_ref[:, len(keep) + 1]
        Aa[:n, na - 1] = step
        Ba[:n] -= step
        Ba[na - 1] = 1.0
    return Aa, Ba


def reference_mismatch_peak(cfg: Config, design, signal: str, scale=None,
                            horizon: float = 2.0) -> MismatchPeak:
    r"""The largest error ``signal`` that the reference mismatch alone can cause, over every
    reference the outer loop may send: from rest, :math:`u_r` held over each planning step
    :math:`T_s` within the budget, the reference's outputs within X' at every planning step
    (the base position left free). An LP (HiGHS) in the :math:`u_r` sequence:

    .. math::

        \max_{|u_{r,j}| \le \bar u_r} \; |g^T u_r| \quad\text{s.t.}\quad
        \underline{x}' \le R_i u_r \le \overline{x}'

    with :math:`g` the response of the error at the last sample to each step's :math:`u_r`
    through the reference model, the mismatch and the loop (:class:`SampledLoop`), and
    :math:`R_i` the reference's outputs at step :math:`i`.

    Raises
    ------
    ValueError
        If the LP fails (never returned as a number).
    """
    from scipy.optimize import linprog

    loop = sampled_loop(cfg, design, scale)
    T = 1.0 / design.sample_rate
    sub = int(round(cfg.outer.sample_period / T))
    steps = int(round(horizon / cfg.outer.sample_period))
    if steps < 2:
        raise ValueError(f"horizon = {horizon!r} s: needs at least two planning steps")
    Aa, Ba = reference_augmented(loop, design)
    n, nr = loop.A.shape[0], design.model.A.shape[0]
    delay = Aa.shape[0] - n - nr
    c = np.r_[loop.C[loop.outputs[signal]], np.zeros(nr + delay)]
    rows = [k for k in CONSTRAINED_OUTPUTS if k != "base_position"]
    Hr = np.array([design.model.output(k) for k in rows])
    N = steps * sub
    hy, hr = np.zeros(N + 1), np.zeros((N + 1, len(rows)))
    x = Ba.copy()
    for k in range(1, N + 1):
        hy[k] = c @ x
        hr[k] = Hr @ x[n:n + nr]
        x = Aa @ x
    cy = np.r_[0.0, np.cumsum(hy)]
    cr = np.vstack([np.zeros(len(rows)), np.cumsum(hr, axis=0)])
    j = np.arange(steps)
    # step j holds samples [sub j, sub j + sub); its effect at sample m is sum of h[m - s]
    g = cy[N - sub * j + 1] - cy[N - sub * j - sub + 1]
    A_ub, b_ub = [], []
    Xp = cfg.constraints.reference
    for o, name in enumerate(rows):
        lo, hi = Xp.bounds(name)
        R = np.zeros((steps, steps))
        for i in range(1, steps + 1):
            jj = np.arange(i)
            R[i - 1, :i] = cr[sub * (i - jj) + 1, o] - cr[sub * (i - jj) - sub + 1, o]
        A_ub += [R, -R]
        b_ub += [np.full(steps, hi), np.full(steps, -lo)]
    bud = design.reference_input_limit
    r = linprog(-g, A_ub=np.vstack(A_ub), b_ub=np.concatenate(b_ub),
                bounds=[(-bud, bud)] * steps, method="highs")
    if r.status != 0:
        raise ValueError(f"the reference-mismatch LP for {signal} failed: {r.message}")
    box = loop_peaks(loop, channels=("reference_mismatch",))[signal]
    return MismatchPeak(signal=signal, value=float(-r.fun), u_r=np.asarray(r.x),
                        horizon=steps * cfg.outer.sample_period,
                        box_bound=box.by_channel["reference_mismatch"].value)
