"""A Youla filter on the Kalman filter's innovation: its realisation, and its design against the move certificate."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import block_diag, expm

from ..config import InnerSettings

__all__ = ["YoulaFilter", "YoulaDesign", "youla_filter", "youla_basis", "youla_design",
           "youla_config_text",
           "DEFAULT_CORNERS", "DEFAULT_RESONANCE_FACTORS", "DESIGN_HORIZON"]


@dataclass(frozen=True)
class YoulaFilter:
    r"""A stable discrete filter :math:`Q` from the innovation :math:`\nu = y - C\hat x_{k|k-1}`
    (:math:`y = (w, p_b)`) to an input term :math:`r` (V):

    .. math::

        r_k = C_q\,\xi_k + D_q\,\nu_k,\qquad \xi_{k+1} = A_q\,\xi_k + B_q\,\nu_k,
        \qquad u \mathrel{+}= r.

    With the filter's model exact, the closed loop is affine in :math:`Q` (Youla): every
    stable :math:`Q` keeps the loop stable, and the loop's responses are those of the law
    without it plus a convolution with :math:`Q`.

    Attributes
    ----------
    A : ndarray (nq, nq)
    B : ndarray (nq, 2)
    C : ndarray (nq,)
    D : ndarray (2,)
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray

    @property
    def n(self) -> int:
        return self.A.shape[0]


def youla_basis(corners, resonances, damping: float, sample_period: float):
    r"""The basis filters of one measured signal, as one state-space pair ``(A_b, b_b)``.

    Per corner :math:`a` (rad/s) the exact ZOH of :math:`a/(s+a)`:
    :math:`\xi^+ = e^{-aT}\xi + (1-e^{-aT})\nu`. Per resonance :math:`\omega` (rad/s) the ZOH of
    :math:`\dot\xi = \begin{bmatrix}-\zeta\omega & -\omega_d\\ \omega_d & -\zeta\omega
    \end{bmatrix}\xi + \begin{bmatrix}\omega\\0\end{bmatrix}\nu`, :math:`\omega_d =
    \omega\sqrt{1-\zeta^2}`, whose two states span :math:`\{s, 1\}/(s^2+2\zeta\omega s+\omega^2)`.
    All poles lie inside the unit circle, so every gain vector gives a stable :math:`Q`."""
    blocks, cols = [], []
    T = float(sample_period)
    for a in corners:
        p = float(np.exp(-a * T))
        blocks.append(np.array([[p]]))
        cols.append(np.array([1.0 - p]))
    for w in resonances:
        wd = w * np.sqrt(1.0 - damping**2)
        Ac = np.array([[-damping * w, -wd], [wd, -damping * w]])
        Bc = np.array([w, 0.0])
        M = np.zeros((3, 3))
        M[:2, :2], M[:2, 2] = Ac * T, Bc * T
        E = expm(M)
        blocks.append(E[:2, :2])
        cols.append(E[:2, 2])
    if not blocks:
        return np.zeros((0, 0)), np.zeros(0)
    return block_diag(*blocks), np.concatenate(cols)


def youla_filter(s: InnerSettings) -> YoulaFilter | None:
    """The filter of ``[inner] youla_*`` at ``[inner] sample_rate`` (None without one).

    State :math:`\\xi = (\\xi_w, \\xi_{p_b})`, the basis of :func:`youla_basis` driven by each
    innovation; :math:`D_q` = the two direct gains, :math:`C_q` the gains on the basis states.
    """
    if s.youla_gains_tip is None:
        return None
    Ab, bb = youla_basis(s.youla_corners, s.youla_resonances, s.youla_resonance_damping,
                         1.0 / s.sample_rate)
    nb = Ab.shape[0]
    A = block_diag(Ab, Ab) if nb else np.zeros((0, 0))
    B = np.zeros((2 * nb, 2))
    B[:nb, 0], B[nb:, 1] = bb, bb
    gt, gb = np.asarray(s.youla_gains_tip, float), np.asarray(s.youla_gains_base, float)
    return YoulaFilter(A=A, B=B, C=np.r_[gt[1:], gb[1:]], D=np.array([gt[0], gb[0]]))


#: Corners of the default basis (rad/s): low-passes from 0.1 ms to 0.1 s.
DEFAULT_CORNERS = (6000.0, 2500.0, 1100.0, 500.0, 250.0, 100.0, 50.0, 25.0, 10.0)
#: Resonances of the default basis, as multiples of the first mode's frequency.
DEFAULT_RESONANCE_FACTORS = (0.9, 1.0, 1.1)
#: Damping ratio of the default resonances.
DEFAULT_RESONANCE_DAMPING = 0.1
#: Samples of the impulse responses the design sums (the certificate sums 60000 and bounds
#: the rest).
DESIGN_HORIZON = 30_000
#: Samples apart of the peaks of one move response linearised as separate rows.
_PEAK_SEPARATION = 100
#: Peaks per move response linearised.
_PEAKS = 4


@dataclass(frozen=True)
class YoulaDesign:
    r"""Result of :func:`youla_design`: the gains of the Youla filter and how they were found.

    Attributes
    ----------
    settings : InnerSettings
        ``[inner]`` with the filter (basis and gains).
    worst : float
        The largest check of the move certificate over its limit, as the design evaluates it
        (impulse responses summed over ``horizon`` samples, no tail bound): below 1 is the
        design's target, the certificate (:func:`flexbeam.inner.moves.move_certificate`)
        decides.
    start : float
        The same for the law without the filter (or the filter it started from).
    history : tuple of tuple
        Per iteration ``(worst, predicted, trust_radius, accepted)``.
    spectral_radius : float
        Largest over the vertices.
    """

    settings: InnerSettings
    worst: float
    start: float
    history: tuple
    spectral_radius: float

    def toml(self) -> str:
        """The ``[inner]`` lines of the filter, to paste into a config."""
        s = self.settings

        def fmt(v):
            return "[" + ", ".join(f"{x:.10g}" for x in v) + "]"

        return "\n".join([
            f"youla_corners = {fmt(s.youla_corners)}   # rad/s",
            f"youla_resonances = {fmt(s.youla_resonances)}   # rad/s",
            f"youla_resonance_damping = {s.youla_resonance_damping:.10g}",
            f"youla_gains_tip = {fmt(s.youla_gains_tip)}   # V/m",
            f"youla_gains_base = {fmt(s.youla_gains_base)}   # V/m"]) + "\n"


def _features(loop):
    """Rows ``Fs`` (P, n) and ``Fv`` (P, 2) of the filter's features: per measured signal its
    innovation, then its basis states (the order of the gains)."""
    n, nq = loop.A.shape[0], loop.youla_states
    nb = nq // 2
    Fs, Fv = [], []
    for i in range(2):
        Fs.append(loop.innovation[i])
        Fv.append(np.eye(2)[i])
        for j in range(nb):
            Fs.append(np.eye(n)[n - nq + i * nb + j])
            Fv.append(np.zeros(2))
    return np.array(Fs), np.array(Fv)


def _vertex_rows(cfg, design, loop, family, names, limits, horizon):
    """Value and gradient (per gain) of each check of the move certificate at one vertex,
    normalised by its limit: rows ``(value, grad, label)``."""
    from scipy.signal import fftconvolve

    from .moves import _MoveLoop, move_response
    from .peak import reference_augmented

    A = loop.A
    n = A.shape[0]
    Fs, Fv = _features(loop)
    P = Fs.shape[0]
    rows_out = [loop.outputs["law_input" if k == "input" else k] for k in names]
    C = loop.C[rows_out]
    no = len(names)
    B = np.hstack([loop.inputs["disturbance"][0], loop.inputs["quantisation"][0]])
    bounds = np.r_[loop.inputs["disturbance"][1], loop.inputs["quantisation"][1]]
    D = np.hstack([loop.feedthrough["disturbance"][rows_out],
                   loop.feedthrough["quantisation"][rows_out]])
    i_law = names.index("input")
    # impulse responses: outputs h (H, no, 3), features S (H, P, 3), injection T2 (H, no)
    CF = np.vstack([C, Fs])
    h = np.empty((horizon, no, 3))
    S = np.empty((horizon, P, 3))
    T2 = np.empty((horizon, no))
    h[0], S[0] = D, np.hstack([np.zeros((P, 1)), Fv])
    T2[0] = 0.0
    T2[0, i_law] = 1.0
    M = np.hstack([B, loop.law_target[:, None]])
    for k in range(1, horizon):
        Y = CF @ M
        h[k], S[k], T2[k] = Y[:no, :3], Y[no:, :3], Y[:no, 3]
        M = A @ M
    norms = np.abs(h).sum(axis=0)                          # (no, 3)
    grads = np.empty((no, 3, P))
    for o in range(no):
        for j in range(3):
            sg = np.sign(h[:, o, j])
            w = fftconvolve(sg[::-1], T2[:, o])[:horizon][::-1]
            grads[o, j] = w @ S[:, :, j]
    # the moves: exact peaks from the certificate's own response, gradients from the worst
    mr = move_response(cfg, design, family, loop=loop)
    ml = _MoveLoop(cfg, design, family.sample_period, loop)
    Aa, Ba = reference_augmented(loop, design)
    nr = design.model.A.shape[0]
    pad = np.zeros(Aa.shape[0] - n - nr)
    out = []
    for o, k in enumerate(names):
        chan = norms[o] @ bounds
        gchan = grads[o].T @ bounds
        lim = limits[k]
        j = int(np.argmin(np.abs(family.distances - mr.at[k])))
        u = np.repeat(np.r_[family.plans[j], np.zeros(int(round(1.0 / family.sample_period)))],
                      ml.sub)
        ref = (loop.reference_rows[k] if k in loop.reference_rows and k != "base_position"
               else np.zeros(nr))
        row = np.r_[loop.C[rows_out[o]], ref, pad]
        X = np.empty((len(u), Aa.shape[0]))
        x = np.zeros(Aa.shape[0])
        for i, ui in enumerate(u):
            X[i] = x
            x = Aa @ x + Ba * ui
        y = X @ row + (u if k == "input" else 0.0)
        phi = X[:, :n] @ Fs.T                               # (len, P)
        order = np.argsort(-np.abs(y))
        picked = []
        for i in order:
            if all(abs(i - p) >= _PEAK_SEPARATION for p in picked):
                picked.append(int(i))
            if len(picked) == _PEAKS:
                break
        Tl = T2[:, o] if len(u) <= horizon else np.r_[T2[:, o], np.zeros(len(u) - horizon)]
        for i in picked:
            g = Tl[:i + 1][::-1] @ phi[:i + 1] * np.sign(y[i])
            val = abs(y[i]) if i != picked[0] else max(abs(y[i]), mr.peaks[k])
            out.append(((val + chan) / lim, (g + gchan) / lim, f"{k}@{loop.scale}"))
    return out


def _with_gains(cfg, design, theta, nb):
    from dataclasses import replace

    s = replace(cfg.inner, youla_gains_tip=tuple(float(x) for x in theta[:nb + 1]),
                youla_gains_base=tuple(float(x) for x in theta[nb + 1:]))
    est = replace(design.estimator, youla=youla_filter(s))
    return s, replace(design, estimator=est)


def youla_design(cfg, design=None, *, corners=DEFAULT_CORNERS, resonances=None,
                 damping: float = DEFAULT_RESONANCE_DAMPING, iterations: int = 20,
                 horizon: int = DESIGN_HORIZON, trust_radius: float = 0.3, family=None,
                 vertices=None, progress: bool = False) -> YoulaDesign:
    r"""Gains of a Youla filter that minimise the largest check of the move certificate.

    The checks are those of :func:`flexbeam.inner.moves.move_certificate` at each of its
    vertices: for each signal :math:`y` the move's peak plus :math:`d\|h_{\Delta\to y}\|_1 +
    \tfrac q2\|h_{v\to y}\|_1`, over its limit. The loop is affine in the filter's gains
    only on the filter's own model; on the declared truth it is not, so the design is a
    sequential linear programme with a trust region: at each iterate every check is
    linearised exactly in the gains (the derivative of an impulse response in a gain is the
    convolution of the response from the law's input with the response of that gain's
    feature), the largest linearised check is minimised within the trust region (HiGHS), and
    the step is kept if the largest true check decreases (then the region grows), else the
    region shrinks. Only stable loops are accepted.

    Parameters
    ----------
    cfg : Config
        With ``[inner] estimator = "kalman"``, ``switching = "none"``; its ``youla_*`` keys,
        if any, are the starting point (their basis is kept).
    design : InnerDesign, optional
    corners, resonances, damping
        The basis (:func:`youla_basis`) when the config has none; ``resonances`` default to
        the first mode's frequency times :data:`DEFAULT_RESONANCE_FACTORS`.
    iterations : int
    horizon : int
        Samples of the impulse responses summed.
    trust_radius : float
        Initial trust region, in units of the largest normalised effect of each gain.
    family : MoveFamily, optional
        The moves (default :func:`~flexbeam.inner.moves.move_family`).
    vertices : list of tuple, optional
        Frequency scales (default :func:`~flexbeam.inner.moves.move_vertices`).
    progress : bool
        A progress bar on stderr.

    Returns
    -------
    YoulaDesign
    """
    from dataclasses import replace

    from scipy.optimize import linprog

    from .design import design_inner
    from .moves import MOVE_SIGNALS, move_family, move_limits, move_vertices
    from .peak import sampled_loop

    s = cfg.inner
    if s.estimator != "kalman" or s.switching != "none":
        raise ValueError(f"[inner] estimator = {s.estimator!r}, switching = {s.switching!r}: "
                         f"the Youla filter needs estimator = \"kalman\" and switching = \"none\"")
    if iterations < 0:
        raise ValueError(f"iterations = {iterations!r}: must be >= 0")
    if horizon < 1000:
        raise ValueError(f"horizon = {horizon!r}: must be >= 1000 samples")
    if s.youla_gains_tip is None:
        if resonances is None:
            from ..model.plant import state_space
            w1 = float(state_space(cfg, 1).modes.omega[0])
            resonances = tuple(w1 * f for f in DEFAULT_RESONANCE_FACTORS)
        nb = len(corners) + 2 * len(resonances)
        s = replace(s, youla_corners=tuple(float(c) for c in corners),
                    youla_resonances=tuple(float(r) for r in resonances),
                    youla_resonance_damping=float(damping),
                    youla_gains_tip=(0.0,) * (nb + 1), youla_gains_base=(0.0,) * (nb + 1))
        cfg = replace(cfg, inner=s)
    nb = s.youla_size
    theta = np.r_[s.youla_gains_tip, s.youla_gains_base].astype(float)
    if design is None:
        design = design_inner(cfg)
    if family is None:
        family = move_family(cfg, design, progress=progress)
    scales = move_vertices(cfg) if vertices is None else [tuple(v) for v in vertices]
    limits = {k: v[0] for k, v in move_limits(cfg, design).items()}
    names = [k for k in MOVE_SIGNALS if k in limits]

    def evaluate(th):
        _, des = _with_gains(cfg, design, th, nb)
        rows, rho = [], 0.0
        for v in scales:
            loop = sampled_loop(cfg, des, v)
            rho = max(rho, loop.spectral_radius)
            if not loop.spectral_radius < 1.0:
                return np.inf, rho, None
            rows += _vertex_rows(cfg, des, loop, family, names, limits, horizon)
        return max(r[0] for r in rows), rho, rows

    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=iterations, desc="youla design", unit="it", leave=False)
    worst, rho, rows = evaluate(theta)
    if rows is None:
        raise ValueError(f"the starting loop is unstable at a vertex (spectral radius "
                         f"{rho:.6g})")
    start, history, radius = worst, [], float(trust_radius)
    for _ in range(iterations):
        G = np.array([r[1] for r in rows])
        vals = np.array([r[0] for r in rows])
        scale = 1.0 / np.maximum(np.abs(G).max(axis=0), 1e-300)
        Gs = G * scale
        P = theta.size
        # min t  s.t.  vals + Gs z <= t,  |z| <= radius
        A_ub = np.hstack([Gs, -np.ones((len(vals), 1))])
        res = linprog(np.r_[np.zeros(P), 1.0], A_ub=A_ub, b_ub=-vals,
                      bounds=[(-radius, radius)] * P + [(None, None)], method="highs")
        if res.status != 0:
            raise ValueError(f"youla design: the linear programme failed ({res.message})")
        trial = theta + res.x[:P] * scale
        w_new, rho_new, rows_new = evaluate(trial)
        predicted = float(res.x[-1])
        accepted = w_new < worst
        history.append((float(w_new), predicted, radius, bool(accepted)))
        if accepted:
            gain = (worst - w_new) / max(worst - predicted, 1e-300)
            theta, worst, rho, rows = trial, w_new, rho_new, rows_new
            if gain > 0.5:
                radius *= 1.5
        else:
            radius *= 0.4
        if bar is not None:
            bar.set_postfix(worst=f"{worst:.4f}", radius=f"{radius:.3g}")
            bar.update()
        if radius < 1e-4:
            break
    if bar is not None:
        bar.close()
    settings, _ = _with_gains(cfg, design, theta, nb)
    return YoulaDesign(settings=settings, worst=float(worst), start=float(start),
                       history=tuple(history), spectral_radius=float(rho))


def youla_config_text(text: str, result: YoulaDesign) -> str:
    """``text`` (a TOML config) with the ``youla_*`` keys of its ``[inner]`` table replaced by
    those of ``result`` (comments and every other line kept)."""
    lines = text.splitlines()
    start = next((i for i, ln in enumerate(lines) if ln.strip().split("#")[0].strip()
                  == "[inner]"), None)
    new = result.toml().splitlines()
    if start is None:
        return text.rstrip("\n") + "\n\n[inner]\n" + "\n".join(new) + "\n"
    end = next((i for i in range(start + 1, len(lines))
                if lines[i].lstrip().startswith("[")), len(lines))
    body = [ln for ln in lines[start + 1:end]
            if not ln.strip().split("=")[0].strip().startswith("youla_")]
    while body and not body[-1].strip():
        body.pop()
    out = lines[:start + 1] + body + new + ([""] if end < len(lines) else []) + lines[end:]
    return "\n".join(out) + "\n"
