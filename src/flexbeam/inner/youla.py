"""A Youla filter on the Kalman filter's innovation: its realisation, and its design against the move certificate."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import InnerSettings
from ..linalg import expm

__all__ = ["YoulaFilter", "YoulaDesign", "youla_filter", "youla_basis", "youla_design",
           "youla_config_text",
           "DEFAULT_CORNERS", "DEFAULT_RESONANCE_FACTORS", "DESIGN_HORIZON",
           "DEFAULT_SETTLING"]


@dataclass(frozen=True)
class YoulaFilter:
    r"""A stable discrete filter :math:`Q` from the innovation :math:`\nu = y - C\hat x_{k|k-1}`
    (:math:`y = (w, p_b)`) to an input term :math:`r` (V):

    .. math::

        r_k = C_q\,\xi_k + D_q\,\iota_k,\qquad \xi_{k+1} = A_q\,\xi_k + B_q\,\iota_k,
        \qquad u \mathrel{+}= r,\qquad \iota_k = (\nu_k, u_{r,k}).

    The third input, the reference input :math:`u_r`, makes the filter a feedforward too
    (``youla_gains_reference``); it never changes the loop's dynamics, only what the
    reference excites.

    With the filter's model exact, the closed loop is affine in :math:`Q` (Youla): every
    stable :math:`Q` keeps the loop stable, and the loop's responses are those of the law
    without it plus a convolution with :math:`Q`.

    Attributes
    ----------
    A : ndarray (nq, nq)
    B : ndarray (nq, 3)
    C : ndarray (nq,)
    D : ndarray (3,)
        The direct gains; the last (on :math:`u_r`) is 0.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray

    @property
    def n(self) -> int:
        return self.A.shape[0]


def _block_diag(blocks) -> np.ndarray:
    """``scipy.linalg.block_diag`` of square blocks, in numpy (scipy.linalg is 0.15-0.7 s of
    import, which `flexbeam simulate` needs for nothing else)."""
    n = sum(b.shape[0] for b in blocks)
    out = np.zeros((n, n), dtype=np.result_type(*blocks))
    k = 0
    for b in blocks:
        m = b.shape[0]
        out[k:k + m, k:k + m] = b
        k += m
    return out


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
    return _block_diag(blocks), np.concatenate(cols)


def youla_filter(s: InnerSettings) -> YoulaFilter | None:
    r"""The filter of ``[inner] youla_*`` at ``[inner] sample_rate`` (None without one).

    Inputs :math:`(\nu_w, \nu_{p_b}, u_r)`; state :math:`\xi = (\xi_w, \xi_{p_b}[,
    \xi_r])`, the basis of :func:`youla_basis` driven by each innovation (and, with
    ``youla_gains_reference``, by the reference input :math:`u_r`: a feedforward filter, the
    second degree of freedom of the parametrisation); :math:`D_q` = the two direct gains
    (none on :math:`u_r`), :math:`C_q` the gains on the basis states.
    """
    if s.youla_gains_tip is None:
        return None
    Ab, bb = youla_basis(s.youla_corners, s.youla_resonances, s.youla_resonance_damping,
                         1.0 / s.sample_rate)
    nb = Ab.shape[0]
    ch = 2 if s.youla_gains_reference is None else 3
    A = _block_diag([Ab] * ch) if nb else np.zeros((0, 0))
    B = np.zeros((ch * nb, 3))
    for i in range(ch):
        B[i * nb:(i + 1) * nb, i] = bb
    gt, gb = np.asarray(s.youla_gains_tip, float), np.asarray(s.youla_gains_base, float)
    C = np.r_[gt[1:], gb[1:]]
    if ch == 3:
        C = np.r_[C, np.asarray(s.youla_gains_reference, float)]
    return YoulaFilter(A=A, B=B, C=C, D=np.array([gt[0], gb[0], 0.0]))


#: Corners of the default basis (rad/s): low-passes from 0.1 ms to 0.1 s.
DEFAULT_CORNERS = (6000.0, 2500.0, 1100.0, 500.0, 250.0, 100.0, 50.0, 25.0, 10.0)
#: Resonances of the default basis, as multiples of the first mode's frequency.
DEFAULT_RESONANCE_FACTORS = (0.9, 1.0, 1.1)
#: Damping ratio of the default resonances.
DEFAULT_RESONANCE_DAMPING = 0.1
#: Samples of the impulse responses the design sums (the certificate sums 60000 and bounds
#: the rest).
DESIGN_HORIZON = 30_000
#: Samples of each impulse response modelled sample by sample in a design step (the rest
#: linearly).
DESIGN_HEAD = 4000
#: Moves of each check in a design step's model: up to this many, those whose peak is within
#: this share of the largest (a step can make another move the worst; the feedforward gains
#: change every move's response).
MODEL_MOVES = 12
MODEL_SHARE = 0.8
#: Rejected steps after which the model takes the trial's samples and the step is solved
#: again in the same trust region, before the region shrinks.
MAX_MERGES = 2
#: The settling requirement of a feedforward design from the command line, ``(after, band)``:
#: from 40 ms after each plan's end, the tip-position error within the larger of 50 um (half
#: the settling band of the metrics) and what the starting law leaves (N43).
DEFAULT_SETTLING = (0.04, 5e-5)


@dataclass(frozen=True)
class YoulaDesign:
    r"""Result of :func:`youla_design`: the gains of the Youla filter and how they were found.

    Attributes
    ----------
    settings : InnerSettings
        ``[inner]`` with the filter (basis and gains).
    worst : float
        The largest check of the move certificate over its limit, as the design evaluates it
        (impulse responses summed over ``horizon`` samples, no tail bound), and of the
        settling requirement when one was given: below 1 is the design's target, the
        certificate (:func:`flexbeam.inner.moves.move_certificate`) decides.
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
            f"youla_gains_base = {fmt(s.youla_gains_base)}   # V/m"]
            + ([f"youla_gains_reference = {fmt(s.youla_gains_reference)}   # V/V"]
               if s.youla_gains_reference is not None else [])) + "\n"


def _features(loop, nb):
    """Rows ``Fs`` (P, n) and ``Fv`` (P, 2) of the filter's features: per measured signal its
    innovation, then its basis states, then (feedforward) the basis states driven by
    :math:`u_r` (the order of the gains)."""
    n, nq = loop.A.shape[0], loop.youla_states
    Fs, Fv = [], []
    for i in range(2):
        Fs.append(loop.innovation[i])
        Fv.append(np.eye(2)[i])
        for j in range(nb):
            Fs.append(np.eye(n)[n - nq + i * nb + j])
            Fv.append(np.zeros(2))
    for j in range(nq - 2 * nb):
        Fs.append(np.eye(n)[n - nq + 2 * nb + j])
        Fv.append(np.zeros(2))
    return np.array(Fs), np.array(Fv)


class _CheckModel:
    r"""The convex model of one check in the gain step :math:`\delta` (normalised by its
    limit): the worst move's samples and the first ``head`` samples of each channel's impulse
    response affine in :math:`\delta` (exact derivatives), the rest of each response linear.

    .. math::

        m(\delta) = \frac1{\text{lim}}\Big(\max_i |y_i + G_i\delta| + f
        + \sum_j b_j\big(\|h_j + J_j\delta\|_1 + \tau_j + t_j^T\delta\big)\Big)
    """

    def __init__(self, label, limit, y, G, floor, bounds, heads, jacobians, tails, tail_grads):
        self.label, self.limit = label, float(limit)
        self.y, self.G, self.floor = y, G, float(floor)
        self.bounds, self.heads, self.J = bounds, heads, jacobians
        self.tails, self.tail_grads = tails, tail_grads

    def merged(self, other, shift):
        """This model with the move samples of ``other``, a model of the same check made at
        the gains ``shift`` away, moved here to first order (:math:`y - G\,\text{shift}`):
        the samples that became the worst there (exact for the feedforward gains, on which
        the moves' responses are affine)."""
        out = _CheckModel(self.label, self.limit, np.r_[self.y, other.y - other.G @ shift],
                          np.vstack([self.G, other.G]), self.floor, self.bounds, self.heads,
                          self.J, self.tails, self.tail_grads)
        return out

    def value(self, delta):
        """``(value, subgradient)`` of the model at ``delta`` (the reference of the stacked
        :class:`_Models`, which the design uses)."""
        ym = self.y + self.G @ delta
        i = int(np.argmax(np.abs(ym)))
        val = abs(ym[i]) + self.floor
        grad = np.sign(ym[i]) * self.G[i]
        for b, h, J, tau, tg in zip(self.bounds, self.heads, self.J, self.tails,
                                    self.tail_grads):
            r = h + J @ delta
            val += b * (np.abs(r).sum() + tau + tg @ delta)
            grad = grad + b * (np.sign(r) @ J + tg)
        return val / self.limit, grad / self.limit


def _conv_head(a, B, n):
    """First ``n`` samples of the convolution of ``a`` (m,) with each column of ``B``
    (m, ...) (FFT)."""
    m = max(len(a), B.shape[0])
    nfft = 1 << int(np.ceil(np.log2(2 * m)))
    fa = np.fft.rfft(a, nfft)
    fb = np.fft.rfft(B, nfft, axis=0)
    return np.fft.irfft(fa.reshape((-1,) + (1,) * (B.ndim - 1)) * fb, nfft, axis=0)[:n]


def _states(A, B, Ak, Bk, u):
    """The state of ``x+ = A x + B u`` at every inner sample from rest, for an input held
    over blocks of ``len(Ak)`` samples (one value of ``u`` per block): ``Ak[i] = A^i``,
    ``Bk[i] = sum_{l<i} A^l B``."""
    na = Bk.shape[1]
    A_sub = A @ Ak[-1]
    B_sub = A @ Bk[-1] + B
    starts = np.empty((len(u), na))
    x = np.zeros(na)
    for j, uj in enumerate(u):
        starts[j] = x
        x = A_sub @ x + B_sub * uj
    X = np.einsum("inm,jm->jin", Ak, starts) + u[:, None, None] * Bk[None]
    return X.reshape(-1, na)


def _vertex_model(cfg, design, loop, family, names, limits, horizon, head, nb, settle=None):
    """The :class:`_CheckModel` of each check of the move certificate at one vertex (``nb``
    basis states per signal), and with ``settle = (after, limits)`` the settling requirement:
    the tip-position error of each move (no disturbance) from ``after`` seconds after its
    plan's end, over that move's limit (``limits``, one per move)."""
    from .moves import move_response
    from .peak import reference_augmented

    A = loop.A
    n = A.shape[0]
    Fs, Fv = _features(loop, nb)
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
    head = min(head, horizon)
    # the moves: exact peaks from the certificate's own response, derivatives on the worst
    mr = move_response(cfg, design, family, loop=loop,
                       settle_after=None if settle is None else settle[0])
    sub = int(round(family.sample_period * design.sample_rate))   # move_response checks it
    Aa, Ba = reference_augmented(loop, design)
    nr = design.model.A.shape[0]
    pad = np.zeros(Aa.shape[0] - n - nr)
    out, runs = [], {}
    na = Aa.shape[0]
    Ak, Bk = np.empty((sub, na, na)), np.empty((sub, na))
    Ak[0], Bk[0] = np.eye(na), 0.0
    for i in range(1, sub):
        Ak[i], Bk[i] = Aa @ Ak[i - 1], Aa @ Bk[i - 1] + Ba

    def run(jj):
        """Move ``jj`` (its plan, then 1 s at rest): ``(u, states, features)``, each once."""
        u = np.repeat(np.r_[family.plans[jj],
                            np.zeros(int(round(1.0 / family.sample_period)))], sub)
        if jj not in runs:
            X = _states(Aa, Ba, Ak, Bk, u[::sub])
            runs[jj] = (X, X[:, :n] @ Fs.T)
        return (u,) + runs[jj]

    def largest(y, share):
        """Indices of the samples within ``share`` of the largest (at most 400)."""
        keep = np.flatnonzero(np.abs(y) >= share * np.abs(y).max())
        return keep if keep.size <= 400 else keep[np.argsort(-np.abs(y[keep]))[:400]]

    for o, k in enumerate(names):
        # channels: head affine, tail linear (the correlation of its signs with T2)
        J = _conv_head(T2[:head, o], S[:head], head)         # (head, P, 3)
        tails, tgrads = [], []
        for j in range(3):
            sg = np.sign(h[:, o, j])
            sg[:head] = 0.0
            w = np.fft.irfft(np.fft.rfft(sg[::-1], 2 * horizon)
                             * np.fft.rfft(T2[:, o], 2 * horizon), 2 * horizon)[:horizon][::-1]
            tails.append(float(np.abs(h[head:, o, j]).sum()))
            tgrads.append(w @ S[:, :, j])
        Tl_full = np.r_[T2[:, o], np.zeros(max(0, max(len(p) for p in family.plans) * sub
                                                  + int(round(1.0 / family.sample_period))
                                                  * sub - horizon))]
        ref = (loop.reference_rows[k] if k in loop.reference_rows and k != "base_position"
               else np.zeros(nr))
        ys, Gs = [], []
        for jj in mr.worst_moves(k, count=MODEL_MOVES, share=MODEL_SHARE):   # near-worst
            u, X, phi = run(jj)
            y = X @ np.r_[loop.C[rows_out[o]], ref, pad] + (u if k == "input" else 0.0)
            keep = largest(y, 0.9)
            ys.append(y[keep])
            Gs.append(_conv_head(Tl_full[:len(u)], phi, len(u))[keep])   # (m, P)
        y, G = np.concatenate(ys), np.vstack(Gs)
        floor = max(0.0, mr.peaks[k] - np.abs(y).max())
        out.append(_CheckModel(f"{k}@{'x'.join(f'{v:g}' for v in loop.scale)}", limits[k],
                               y, G, floor, bounds,
                               [h[:head, o, j] for j in range(3)],
                               [J[:, :, j] for j in range(3)], tails, tgrads))
    if settle is not None:
        # the tip-position error p_b - p_r + w (the reference at rest at p_ed by then)
        ob, ow = names.index("base_position"), names.index("tip_deflection")
        Tl = T2[:, ob] + T2[:, ow]
        row = np.r_[loop.C[rows_out[ob]] + loop.C[rows_out[ow]],
                    loop.reference_rows["tip_deflection"], pad]
        ys, Gs = [], []
        ratio = mr.per_move["settling"] / settle[1]
        order = np.argsort(-ratio)[:MODEL_MOVES]
        for jj in [int(j) for j in order if ratio[j] >= MODEL_SHARE * ratio[order[0]]]:
            u, X, phi = run(jj)
            first = len(family.plans[jj]) * sub + int(np.ceil(settle[0] * design.sample_rate))
            y = (X @ row)[first:]
            keep = largest(y, 0.5)
            Tf = np.r_[Tl, np.zeros(max(0, len(u) - horizon))][:len(u)]
            ys.append(y[keep] / settle[1][jj])
            Gs.append(_conv_head(Tf, phi, len(u))[first:][keep] / settle[1][jj])
        out.append(_CheckModel(f"settling@{'x'.join(f'{v:g}' for v in loop.scale)}",
                               1.0, np.concatenate(ys), np.vstack(Gs), 0.0, [], [], [],
                               [], []))
    return out


class _Models:
    """Every :class:`_CheckModel` stacked, evaluated at once: ``values(delta)`` gives the
    value and subgradient of each."""

    def __init__(self, models):
        self.models = models
        self.limit = np.array([m.limit for m in models])
        self.floor = np.array([m.floor for m in models])
        self.y = np.concatenate([m.y for m in models])
        self.G = np.vstack([m.G for m in models])
        self.y_start = np.cumsum([0] + [m.y.size for m in models])[:-1]
        h, J, w, seg, tau, tg = [], [], [], [], [], []
        for i, m in enumerate(models):
            for b, hh, JJ, t, g in zip(m.bounds, m.heads, m.J, m.tails, m.tail_grads):
                h.append(hh)
                J.append(JJ)
                w.append(np.full(hh.size, b))
            tau.append(sum((b * t for b, t in zip(m.bounds, m.tails)), 0.0))
            tg.append(sum((b * g for b, g in zip(m.bounds, m.tail_grads)),
                          np.zeros(m.G.shape[1])))
            seg.append(sum(hh.size for hh in m.heads))
        self.h, self.J, self.w = np.concatenate(h), np.vstack(J), np.concatenate(w)
        self.indptr = np.cumsum([0] + seg)
        self.h_row = np.repeat(np.arange(len(models)), seg)     # the model of each sample
        self.tau, self.tg = np.array(tau), np.array(tg)
        self.y_end = np.r_[self.y_start[1:], self.y.size]

    def values(self, delta):
        ym = self.y + self.G @ delta
        a = np.abs(ym)
        peak = np.maximum.reduceat(a, self.y_start)
        # the sample of each peak, for its subgradient
        idx = np.array([s + int(np.argmax(a[s:e])) for s, e in zip(self.y_start, self.y_end)])
        r = self.h + self.J @ delta
        val = peak + self.floor + np.bincount(self.h_row, weights=self.w * np.abs(r),
                                              minlength=len(self.models)) \
            + self.tau + self.tg @ delta
        from scipy.sparse import csr_matrix

        seg = csr_matrix((self.w * np.sign(r), np.arange(r.size), self.indptr),
                         shape=(len(self.models), r.size))
        grad = np.sign(ym[idx])[:, None] * self.G[idx] + seg @ self.J + self.tg
        return val / self.limit, grad / self.limit[:, None]


def _model_step(models, radius, scale, max_cuts: int = 150, tol: float = 1e-3):
    """Minimise the largest model check over :math:`|\delta_p| \le` ``radius`` ``scale_p``
    (Kelley's cutting planes, HiGHS): ``(delta, model value, lower bound)``."""
    from scipy.optimize import linprog

    stack = _Models(models)
    P = scale.size
    z = np.zeros(P)
    best_z, best = z, np.inf
    A_rows, b_rows = [], []
    lower = -np.inf
    for _ in range(max_cuts):
        vals, grads = stack.values(z * scale)
        F = float(vals.max())
        if F < best:
            best, best_z = F, z
        near = vals >= F - 0.3 * abs(F)                      # the cuts that can bind
        gs = grads[near] * scale
        A_rows.append(np.hstack([gs, -np.ones((gs.shape[0], 1))]))
        b_rows.append(gs @ z - vals[near])
        res = linprog(np.r_[np.zeros(P), 1.0], A_ub=np.vstack(A_rows),
                      b_ub=np.concatenate(b_rows),
                      bounds=[(-radius, radius)] * P + [(None, None)], method="highs")
        if res.status != 0:
            break
        lower = float(res.x[-1])
        if best - lower <= tol * max(abs(best), 1e-12):
            break
        z = res.x[:P]
    return best_z * scale, best, lower


def _with_gains(cfg, design, theta, nb):
    from dataclasses import replace

    ref = theta[2 * nb + 2:]
    s = replace(cfg.inner, youla_gains_tip=tuple(float(x) for x in theta[:nb + 1]),
                youla_gains_base=tuple(float(x) for x in theta[nb + 1:2 * nb + 2]),
                youla_gains_reference=(tuple(float(x) for x in ref)
                                       if cfg.inner.youla_gains_reference is not None
                                       else None))
    est = replace(design.estimator, youla=youla_filter(s))
    return s, replace(design, estimator=est)


def youla_design(cfg, design=None, *, corners=DEFAULT_CORNERS, resonances=None,
                 damping: float = DEFAULT_RESONANCE_DAMPING, iterations: int = 20,
                 horizon: int = DESIGN_HORIZON, head: int = DESIGN_HEAD,
                 trust_radius: float = 1.0, family=None, vertices=None,
                 reference: bool = False, feedback: bool = True,
                 settling: tuple | None = None, progress: bool = False,
                 callback=None) -> YoulaDesign:
    r"""Gains of a Youla filter that minimise the largest check of the move certificate.

    The checks are those of :func:`flexbeam.inner.moves.move_certificate` at each of its
    vertices: for each signal :math:`y` the move's peak plus :math:`d\|h_{\Delta\to y}\|_1 +
    \tfrac q2\|h_{v\to y}\|_1`, over its limit. The loop is affine in the filter's gains
    only on the filter's own model; on the declared truth it is not, so the design is a
    sequential convex programme with a trust region. At each iterate the impulse responses
    and the near-worst moves' responses (:data:`MODEL_MOVES` per check) are made affine in
    the gain step, with exact derivatives
    (the derivative of a response in a gain is the convolution of the response from the
    law's input with that gain's feature), over the first ``head`` samples (the rest of each
    l1 norm is linearised); the largest check of that convex model is minimised within the
    trust region by cutting planes (HiGHS), and the step is kept if the largest true check
    decreases (then the region grows). Else the trial's samples are merged into the model
    and the step solved again in the same region (:data:`MAX_MERGES` times, exact for the
    feedforward gains), and then the region shrinks. Only stable loops are accepted.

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
    head : int
        Samples of each response modelled sample by sample in a step.
    trust_radius : float
        Initial trust region, in units of the largest normalised effect of each gain.
    family : MoveFamily, optional
        The moves (default :func:`~flexbeam.inner.moves.move_family`, the certificate's
        grid; ``flexbeam design --exact-moves`` checks every length).
    vertices : list of tuple, optional
        Frequency scales (default :func:`~flexbeam.inner.moves.move_vertices`).
    reference : bool
        Design the feedforward gains too (``youla_gains_reference``: the basis driven by
        :math:`u_r`), from 0 when the config has none. The moves' responses are affine in
        them exactly; the disturbance's and the quantum's do not depend on them.
    feedback : bool
        Design the gains on the innovations (else they stay as given: with ``reference``, a
        design of the feedforward alone, on which the checks are convex).
    settling : (float, float), optional
        ``(after, band)``: also require the tip-position error of every move (no
        disturbance), from ``after`` (s) after its plan's end on, to stay within the larger
        of ``band`` (m) and what the starting law leaves on that move, as one more check over
        its limit at each vertex: the design may not slow the settling. A performance goal,
        not part of the certificate; without it a feedforward can lag the reference, which
        lowers its peaks and lengthens the move.
    progress : bool
        A progress bar on stderr.
    callback : callable, optional
        ``callback(result)`` after every accepted step, with the :class:`YoulaDesign` of the
        iterate so far (to write a checkpoint of a long design, or to stop it by raising).

    Returns
    -------
    YoulaDesign
    """
    from dataclasses import replace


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
    if settling is not None and not (len(settling) == 2 and settling[0] >= 0
                                     and settling[1] > 0):
        raise ValueError(f"settling = {settling!r}: needs (after >= 0 s, band > 0 m)")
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
    if reference and s.youla_gains_reference is None:
        s = replace(s, youla_gains_reference=(0.0,) * nb)
        cfg = replace(cfg, inner=s)
    theta = np.r_[s.youla_gains_tip, s.youla_gains_base,
                  s.youla_gains_reference or ()].astype(float)
    if design is None:
        design = design_inner(cfg)
    if family is None:
        family = move_family(cfg, design, progress=progress)
    scales = move_vertices(cfg) if vertices is None else [tuple(v) for v in vertices]
    limits = {k: v[0] for k, v in move_limits(cfg, design).items()}
    names = [k for k in MOVE_SIGNALS if k in limits]

    from .moves import move_response

    settle_limits = {}
    if settling is not None:              # per vertex and move: the start's, at least band
        _, des0 = _with_gains(cfg, design, theta, nb)
        for v in scales:
            mr = move_response(cfg, des0, family, loop=sampled_loop(cfg, des0, v),
                               settle_after=settling[0])
            settle_limits[tuple(v)] = np.maximum(mr.per_move["settling"], settling[1])

    def evaluate(th):
        _, des = _with_gains(cfg, design, th, nb)
        models, rho = [], 0.0
        for v in scales:
            loop = sampled_loop(cfg, des, v)
            rho = max(rho, loop.spectral_radius)
            if not loop.spectral_radius < 1.0:
                return np.inf, rho, None
            models += _vertex_model(cfg, des, loop, family, names, limits, horizon, head, nb,
                                    None if settling is None
                                    else (settling[0], settle_limits[tuple(v)]))
        return float(_Models(models).values(np.zeros(th.size))[0].max()), rho, models

    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=iterations, desc="youla design", unit="it", leave=False)
    worst, rho, models = evaluate(theta)
    if models is None:
        raise ValueError(f"the starting loop is unstable at a vertex (spectral radius "
                         f"{rho:.6g})")
    start, history, radius = worst, [], float(trust_radius)

    def _result(th, value):
        settings, _ = _with_gains(cfg, design, th, nb)
        return YoulaDesign(settings=settings, worst=float(value), start=float(start),
                           history=tuple(history), spectral_radius=float(rho))

    merges = 0
    for _ in range(iterations):
        G = _Models(models).values(np.zeros(theta.size))[1]
        scale = 1.0 / np.maximum(np.abs(G).max(axis=0), 1e-300)
        if not feedback:
            scale[:2 * nb + 2] = 0.0
        delta, predicted, _ = _model_step(models, radius, scale)
        trial = theta + delta
        w_new, rho_new, models_new = evaluate(trial)
        accepted = w_new < worst
        history.append((float(w_new), float(predicted), radius, bool(accepted)))
        if accepted:
            gain = (worst - w_new) / max(worst - predicted, 1e-300)
            theta, worst, rho, models = trial, w_new, rho_new, models_new
            merges = 0
            if gain > 0.5:
                radius *= 2.0
            if callback is not None:
                callback(_result(theta, worst))
        elif models_new is not None and merges < MAX_MERGES:
            # the model missed where the trial's peaks went: add its samples, same region
            models = [m.merged(t, delta) for m, t in zip(models, models_new)]
            merges += 1
        else:
            radius *= 0.3
            merges = 0
        if bar is not None:
            bar.set_postfix(worst=f"{worst:.4f}", radius=f"{radius:.3g}")
            bar.update()
        if radius < 1e-4:
            break
    if bar is not None:
        bar.close()
    return _result(theta, worst)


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
