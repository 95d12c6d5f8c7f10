"""Inner-loop design (section V): K, P, epsilon, c1, c2 by Steps 1-3, and a sound certificate."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..config import CONSTRAINED_OUTPUTS, Config, InnerSettings
from ..linalg import solve_continuous_are, solve_continuous_lyapunov
from ..model.plant import StateSpaceModel, state_space, zoh
from .certificate import Certificate, Check, ellipsoid_extent, min_ratio_on_ellipsoid, sigma_bound
from .estimator import ModalEstimator, design_estimator, lqg_gains
from .law import InnerLawParameters
from .sampled import SampledInvariance, sampled_invariant_level

__all__ = ["DesignError", "InnerDesign", "feedback_gain", "lyapunov_matrix", "design_inner",
           "proposal", "OUTPUT_ROWS"]

#: Constrained output name -> row name of :attr:`StateSpaceModel.outputs`.
OUTPUT_ROWS = {"tip_deflection": "tip_deflection", "tip_deflection_rate": "tip_deflection_rate",
               "base_position": "base_position", "base_velocity": "base_velocity"}

LYAPUNOV_RESIDUAL_LIMIT = 1e-9


class DesignError(ValueError):
    """The design cannot be computed (e.g. K not stabilising, P not positive definite)."""


@dataclass(frozen=True)
class InnerDesign:
    r"""A designed inner loop (16)-(18), (24)-(26) with its certificate.

    .. math::

        u = u_r - \sigma(Kz_r) - \hat\Delta,\qquad
        (A-BK)^TP + P(A-BK) = -Q,\qquad \Omega = \{z: z^TPz \le c_2\}

    Attributes
    ----------
    model : StateSpaceModel
        Controller model (l modes).
    K : ndarray (n,)
        Feedback gain.
    Q, P : ndarray (n, n)
        Lyapunov weight and solution; ``PB`` = :math:`PB`.
    epsilon, c1, c2 : float
        :math:`\varepsilon`, :math:`c_1 < c_2` of (17)-(18).
    c_relax : float
        Level beyond Omega where the law is linear again (``<= c2``: never).
    disturbance_bound : float
        :math:`d` of (12) (V).
    integrator, integrator_gain, integrator_bound : bool, float, float
        Whether (24)-(26) is used, :math:`\gamma`, and the projection bound :math:`\bar d`.
    sigma_disturbance : float
        :math:`D` used in (18): :math:`d + \bar d` with the integrator (the paper's ``2d`` when
        :math:`\bar d = d`), else :math:`d`.
    input_limit : float
        :math:`u_M`.
    kappa : float
        :math:`K P^{-1} K^T`.
    mu_star : float
        :func:`~flexbeam.inner.certificate.min_ratio_on_ellipsoid`.
    reference_input_limit : float
        Certified budget for :math:`|u_r|`: :math:`u_M - \bar d - \sup_\Omega|\sigma|`, less
        the clip of the higher-mode damping with the Kalman filter.
    sampled : SampledInvariance
        Worst excursion :math:`\rho` of :math:`V/c_2` found for the law sampled at
        ``sample_rate`` (docs/paper-notes.md N20).
    sampled_certificate : Certificate
        The checks of the sampled loop: the state margins and the budget on
        :math:`V \le \rho c_2`. Not part of ``certificate`` (the continuous-time Lemma 1).
    c2_limit_input, c2_limit_state : float
        :math:`\varepsilon^2/\kappa` and :math:`\min_h (\text{margin}_h^2 / h^TP^{-1}h)`.
    steady_state_bound : float
        Lemma 2: :math:`\sqrt{\min(c_2,c_3)}\sqrt{CP^{-1}C^T}`.
    sample_rate : float
        Inner-loop rate (Hz).
    certificate : Certificate
    estimator : ModalEstimator or None
        The Kalman filter of ``[inner] estimator = "kalman"`` (None: the paper's differencing
        and projection integrator).
    switching : str
        ``[inner] switching``.
    step_row : ndarray (n,)
        :math:`B_d^TPA_d / B_d^TPB_d` at ``sample_rate`` (the one-step switching term).
    """

    model: StateSpaceModel
    K: np.ndarray
    Q: np.ndarray
    P: np.ndarray
    PB: np.ndarray
    epsilon: float
    c1: float
    c2: float
    c_relax: float
    disturbance_bound: float
    integrator: bool
    integrator_gain: float
    integrator_bound: float
    sigma_disturbance: float
    input_limit: float
    kappa: float
    mu_star: float
    reference_input_limit: float
    sampled: SampledInvariance
    sampled_certificate: Certificate
    c2_limit_input: float
    c2_limit_state: float
    c3: float
    steady_state_bound: float
    lyapunov_residual: float
    sample_rate: float
    certificate: Certificate
    estimator: ModalEstimator | None = None
    switching: str = "paper"
    step_row: np.ndarray | None = None

    @property
    def closed_loop_poles(self) -> np.ndarray:
        """Eigenvalues of :math:`A - BK`, sorted by real part."""
        ev = np.linalg.eigvals(self.model.A - self.model.B @ self.K[None, :])
        return ev[np.lexsort((ev.imag, ev.real))]

    @property
    def certified(self) -> bool:
        return self.certificate.certified

    @property
    def sampled_certified(self) -> bool:
        """The checks of :attr:`sampled_certificate` hold at ``sample_rate``."""
        return self.sampled_certificate.certified

    @property
    def P_inv(self) -> np.ndarray:
        return np.linalg.inv(self.P)


# ----------------------------------------------------------------------------------- Step 1
def feedback_gain(model: StateSpaceModel, settings: InnerSettings) -> np.ndarray:
    """K from ``[inner] gains``, pole placement (``poles``) or LQR (``lqr_weights``).

    Raises
    ------
    DesignError
        If none is given, or placement/LQR fails.
    """
    A, B = model.A, model.B
    if settings.gains is not None:
        return np.asarray(settings.gains, dtype=float)
    if settings.poles is not None:
        poles = np.asarray(settings.poles, dtype=complex)
        try:
            from scipy.signal import place_poles   # 0.75 s of import, rarely needed

            res = place_poles(A, B, poles)
        except ValueError as exc:
            raise DesignError(f"inner.poles = {poles.tolist()}: pole placement failed ({exc})"
                              ) from None
        return np.asarray(res.gain_matrix[0], dtype=float)
    if settings.lqr_weights is not None:
        Qw = np.diag(settings.lqr_weights)
        R = np.array([[settings.lqr_input_weight]])
        try:
            X = solve_continuous_are(A, B, Qw, R)
        except (ValueError, np.linalg.LinAlgError) as exc:
            raise DesignError(f"inner.lqr_weights: the Riccati equation has no stabilising "
                              f"solution ({exc})") from None
        return (np.linalg.solve(R, B.T @ X))[0]
    raise DesignError("inner: give one of gains, poles or lqr_weights to define K")


def lyapunov_matrix(A_cl: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, float]:
    r"""Solve :math:`A_{cl}^TP + PA_{cl} = -Q`; return ``P`` and the relative residual.

    Raises
    ------
    DesignError
        If :math:`A_{cl}` is not Hurwitz or P is not positive definite.
    """
    ev = np.linalg.eigvals(A_cl)
    if not np.all(ev.real < 0):
        raise DesignError(f"A - BK is not Hurwitz: eigenvalue {ev[np.argmax(ev.real)]:.6g} "
                          f"has real part >= 0")
    P = solve_continuous_lyapunov(A_cl.T, -Q)
    P = 0.5 * (P + P.T)
    res = A_cl.T @ P + P @ A_cl + Q
    rel = float(np.linalg.norm(res) / max(np.linalg.norm(Q), np.finfo(float).tiny))
    try:
        np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        raise DesignError("the Lyapunov solution P is not positive definite") from None
    return P, rel


def _margins(cfg: Config) -> dict[str, float]:
    X, Xp = cfg.constraints.state, cfg.constraints.reference
    out = {}
    for k in CONSTRAINED_OUTPUTS:
        (lo, hi), (plo, phi) = X.bounds(k), Xp.bounds(k)
        out[k] = min(hi - phi, plo - lo)
    return out


# -------------------------------------------------------------------------- Steps 1-3 + (19)
def design_inner(cfg: Config, *, K=None, epsilon=None, c1=None, c2=None,
                 model: StateSpaceModel | None = None) -> InnerDesign:
    r"""Design the inner loop from ``cfg`` (Steps 1-3) and certify it (see
    :func:`_design_inner`).

    Raises
    ------
    DesignError
        When the design cannot be computed: a numerical failure (an overflow, a singular or
        non-finite matrix) is reported with the config's name, never returned as NaN.
    """
    with np.errstate(over="raise", invalid="raise", divide="raise"):
        try:
            return _design_inner(cfg, K=K, epsilon=epsilon, c1=c1, c2=c2, model=model)
        except DesignError:
            raise
        except (np.linalg.LinAlgError, OverflowError, FloatingPointError,
                ZeroDivisionError) as exc:
            raise DesignError(f"{cfg.source}: the inner-loop design failed numerically "
                              f"({type(exc).__name__}: {exc}); check the magnitudes of the "
                              "config's values") from None


def _design_inner(cfg: Config, *, K=None, epsilon=None, c1=None, c2=None,
                  model: StateSpaceModel | None = None) -> InnerDesign:
    r"""Design the inner loop from ``cfg`` (Steps 1-3) and certify it.

    K (Step 1) comes from the config unless given. :math:`\varepsilon` (Step 2), when not
    given, is the smallest value for which the input condition does not bind before the state
    margins: :math:`\varepsilon = \sqrt{\kappa\, c_{2,\text{state}}}`; :math:`c_2` (Step 3) is
    ``c2_fraction`` times the smaller of the two limits, and :math:`c_1` is ``c1_fraction``
    times :math:`c_2`. Given values are used as they are and only checked.

    Returns
    -------
    InnerDesign
        Its ``certificate`` says which conditions hold; a failing design is returned, not
        raised, so that it can be reported.
    """
    s = cfg.inner
    model = model or state_space(cfg)
    n = model.n_states
    kalman = s.estimator == "kalman"
    try:
        estimator = design_estimator(cfg, model) if kalman else None
        if estimator is not None and s.lqg_output_weights is not None:
            K_lqg, K_modes = lqg_gains(cfg, estimator, model.n_modes)
            estimator = replace(estimator, K_modes=K_modes,
                                modes_limit=s.estimator_mode_damping_limit)
            if K is None:
                K = K_lqg
    except ValueError as exc:
        raise DesignError(str(exc)) from None
    K = feedback_gain(model, s) if K is None else np.asarray(K, dtype=float).ravel()
    if K.shape != (n,):
        raise DesignError(f"K has {K.size} entries, the model has {n} states")
    Q = np.diag(s.lyapunov_weights) if s.lyapunov_weights is not None else np.eye(n)
    A_cl = model.A - model.B @ K[None, :]
    P, residual = lyapunov_matrix(A_cl, Q)
    P_inv = np.linalg.inv(P)
    PB = (P @ model.B)[:, 0]
    kappa = float(K @ P_inv @ K)
    d = cfg.disturbance_bound
    # with the Kalman filter, Delta_hat is its disturbance estimate clipped to +-dbar
    d_bar = ((s.integrator_bound if s.integrator_bound is not None else d)
             if (s.integrator or kalman) else 0.0)
    D = d + d_bar
    u_M = cfg.stage.input_limit
    margins = _margins(cfg)
    extents1 = {k: ellipsoid_extent(P_inv, model.output(OUTPUT_ROWS[k]), 1.0) for k in margins}
    c2_state = min(margins[k] ** 2 / extents1[k] ** 2 for k in margins)

    eps = s.epsilon if epsilon is None else float(epsilon)
    if eps is None:
        eps = float(np.sqrt(kappa * c2_state))
    c2_input = eps**2 / kappa
    c2v = s.c2 if c2 is None else float(c2)
    if c2v is None:
        c2v = s.c2_fraction * min(c2_input, c2_state)
    c1v = s.c1 if c1 is None else float(c1)
    if c1v is None:
        c1v = s.c1_fraction * c2v
    mu_star = min_ratio_on_ellipsoid(P, Q, PB)
    Ad, Bd = zoh(model.A, model.B, 1.0 / s.sample_rate)
    step_row = (Bd[:, 0] @ P @ Ad) / float(Bd[:, 0] @ P @ Bd[:, 0])
    # |sigma| on Omega; with switching = "none" sigma = Kz, so eps (Step 2) bounds it there
    s_max = eps if s.switching == "none" else sigma_bound(kappa, mu_star, eps, D, c1v, c2v)
    # the feedback on the estimated higher modes takes its clip out of the budget (N26, N31)
    damping_reserve = (s.estimator_mode_damping_limit
                       if estimator is not None and np.any(estimator.K_modes) else 0.0)
    budget = u_M - d_bar - s_max - damping_reserve
    if s.reference_budget is not None:       # a linear law: the move certificate checks |u|
        if not s.reference_budget < u_M:
            raise DesignError(f"{cfg.source}: inner.reference_budget = {s.reference_budget!r}: "
                              f"must be < stage.input_limit = {u_M!r}")
        budget = float(s.reference_budget)
    law = InnerLawParameters(
        K=K, P=P, Q=Q, PB=PB, c1=c1v, c2=c2v, c_relax=s.relax_factor * c2v, epsilon=eps,
        sigma_disturbance=D, integrator=s.integrator or kalman, integrator_bound=d_bar,
        integrator_gain=s.integrator_gain, dt=1.0 / s.sample_rate, input_limit=u_M,
        switching=s.switching, step_row=step_row)
    sampled = _sampled(law, model, d)
    rho = max(1.0, sampled.ratio)
    s_max_sampled = sigma_bound(kappa, mu_star, eps, D, c1v, rho * c2v)
    sampled_certificate = Certificate((
        Check("sampled_state_margins", rho, c2_state / c2v, "<=",
              f"sampled at {s.sample_rate:g} Hz, V reaches rho c2 (seeded worst-case search, "
              f"{sampled.starts} trajectories, worst: {sampled.worst_disturbance}): rho c2 <= "
              f"the c2 limit of the state margins"),
        Check("sampled_no_saturation", s_max_sampled, u_M - d_bar - damping_reserve - budget, "<=",
              "sup|sigma| on V <= rho c2 leaves the certified |u_r| budget unsaturated"),
    ))

    # Lemma 2 (with the estimation error bound D when the integrator is used)
    lam_max_P = float(np.linalg.eigvalsh(P)[-1])
    lam_min_Q = float(np.linalg.eigvalsh(Q)[0])
    Qinv = np.linalg.inv(Q)
    c3 = float(4 * lam_max_P * (PB @ Qinv @ Qinv @ PB) * D**2 / lam_min_Q)
    ss_bound = float(np.sqrt(min(c2v, c3)) * np.sqrt(model.C[0] @ P_inv @ model.C[0]))

    ev = np.linalg.eigvals(A_cl)
    checks = [
        Check("lemma_1_covers_the_law", 0.0 if s.switching == "none" else 1.0, 0.0, ">",
              "the law has the switching term of (17) that Lemma 1 is about "
              "(1: yes; 0: switching = none, a linear law)"),
        Check("assumption_1", d, u_M, "<", "Assumption 1 (12): d < u_M"),
        Check("closed_loop_hurwitz", float(ev.real.max()), 0.0, "<",
              "Step 1: A - BK Hurwitz (largest real part < 0)"),
        Check("lyapunov_residual", residual, LYAPUNOV_RESIDUAL_LIMIT, "<=",
              "||A_cl^T P + P A_cl + Q|| / ||Q||"),
        Check("lyapunov_positive_definite", float(np.linalg.eigvalsh(P)[0]), 0.0, ">",
              "lambda_min(P) > 0"),
        Check("epsilon_positive", eps, 0.0, ">", "Step 2: epsilon > 0"),
        Check("c1_below_c2", c1v, c2v, "<", "(17): 0 < c1 < c2"),
        Check("c2_input", c2v, c2_input, "<",
              "(19) first line: c2 < eps^2 / (K P^-1 K^T), so |Kz| < eps in Omega"),
    ]
    for k in CONSTRAINED_OUTPUTS:
        checks.append(Check(f"margin_{k}", extents1[k] * np.sqrt(c2v), margins[k], "<=",
                            f"(19) generalised: sqrt(c2 h^T P^-1 h) <= margin of {k} "
                            f"between X and X'"))
    checks.append(Check("reference_input_budget", budget, 0.0, ">",
                        "no saturation in Omega: u_M - dbar - sup|sigma| > 0 "
                        "(the certified |u_r| budget replacing u_M - d - eps of (27))"))
    notes = []
    paper_budget = u_M - d - eps
    if s.integrator and paper_budget > budget:
        notes.append(f"the paper's budget u_M - d - eps = {paper_budget:.6g} V would allow "
                     f"saturation with the integrator; the certified budget is {budget:.6g} V")
    if s.switching == "one_step":
        notes.append("switching = one_step: beyond c1 the law uses clip(B_d'P A_d z / B_d'P B_d, "
                     "+-D') instead of sigma_1; the budget above holds (|sigma| <= D'), but "
                     "Lemma 1's shell argument covers it only where the clip is active, so its "
                     "invariance rests on the sampled search (N27)")
    if not sampled_certificate.certified:
        notes.append(f"sampled at {s.sample_rate:g} Hz the loop is not certified: V reaches "
                     f"{sampled.ratio:.4g} c2 ({sampled.worst_disturbance}); the certificate "
                     f"above is the continuous-time Lemma 1")
    if s.switching == "none":
        notes.append("switching = none: sigma = Kz everywhere, a linear law; Lemma 1 does not "
                     "cover it (no switching term), so the conditions above certify nothing "
                     "about it; its certificate is the one of the moves below (N36)"
                     + ("" if s.reference_budget is not None else
                        ", and the budget u_M - dbar - eps - clip assumes |Kz| <= eps, which "
                        "holds in Omega only"))
    if c1v <= 0 or c2v <= 0:
        raise DesignError(f"c1 = {c1v!r}, c2 = {c2v!r}: must be > 0")
    return InnerDesign(
        model=model, K=K, Q=Q, P=P, PB=PB, epsilon=eps, c1=c1v, c2=c2v,
        c_relax=s.relax_factor * c2v, disturbance_bound=d,
        integrator=s.integrator or kalman, integrator_gain=s.integrator_gain,
        integrator_bound=d_bar, sigma_disturbance=D, input_limit=u_M, kappa=kappa, mu_star=mu_star,
        reference_input_limit=budget, sampled=sampled,
        sampled_certificate=sampled_certificate, c2_limit_input=c2_input, c2_limit_state=c2_state, c3=c3,
        steady_state_bound=ss_bound, lyapunov_residual=residual, sample_rate=s.sample_rate,
        certificate=Certificate(tuple(checks), tuple(notes)),
        estimator=estimator,
        switching=s.switching, step_row=step_row,
    )


_SAMPLED_CACHE: dict = {}


def _sampled(law: InnerLawParameters, model: StateSpaceModel, d: float) -> SampledInvariance:
    """:func:`sampled_invariant_level` of ``law``, cached on its exact numbers (the search
    is seeded, so equal inputs give equal results)."""
    key = (law.K.tobytes(), law.P.tobytes(), law.Q.tobytes(), model.A.tobytes(),
           model.B.tobytes(), law.c1, law.c2, law.c_relax, law.epsilon, law.sigma_disturbance,
           law.integrator, law.integrator_bound, law.integrator_gain, law.dt, d, law.switching)
    if key not in _SAMPLED_CACHE:
        if len(_SAMPLED_CACHE) > 256:
            _SAMPLED_CACHE.clear()
        _SAMPLED_CACHE[key] = _sampled_on_disk(key, law, model, d)
    return _SAMPLED_CACHE[key]


def _sampled_on_disk(key, law, model, d) -> SampledInvariance:
    """The search, remembered across processes (:func:`flexbeam.cache.cached_arrays`, keyed
    on the same numbers and on the code of the search and of the law)."""
    from dataclasses import asdict, fields
    from pathlib import Path

    from ..cache import cached_arrays
    from . import law as law_module, sampled as sampled_module

    def compute():
        return asdict(sampled_invariant_level(law, model.A, model.B, d))

    value = cached_arrays("sampled", key, (Path(sampled_module.__file__), Path(law_module.__file__)),
                          compute)
    kw = {f.name: value[f.name] for f in fields(SampledInvariance)}
    for f in fields(SampledInvariance):
        if f.name != "worst_z0":
            kw[f.name] = np.asarray(kw[f.name]).item()
    kw["worst_z0"] = np.array(kw["worst_z0"], dtype=float)
    return SampledInvariance(**kw)


def proposal(cfg: Config, design: InnerDesign) -> InnerDesign:
    """Steps 2-3 redone with the same K and Q: epsilon, c1, c2 chosen to pass.

    Used to propose values when a given set fails; it may itself fail (then no choice of
    epsilon, c1, c2 certifies this K with this d and u_M).
    """
    inner = replace(cfg.inner, epsilon=None, c1=None, c2=None)
    return design_inner(replace(cfg, inner=inner), K=design.K, model=design.model)
