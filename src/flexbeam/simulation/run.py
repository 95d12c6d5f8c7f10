"""Run any controller by name on the truth plant: C1, C2, C3, C4, ZV, ZVD and Ruckig on C fast loops."""

from __future__ import annotations

import time

import numpy as np

from .. import runtime
from ..config import Config
from ..inner.design import InnerDesign, design_inner
from .closed_loop import SimulationResult, simulate_c1
from .disturbance import Disturbance
from .truth import TruthSimulator, position_noise

__all__ = ["CONTROLLER_NAMES", "simulate", "simulate_baseline", "target_samples"]

#: Every controller ``flexbeam simulate --controller`` accepts, in the order of the comparison.
CONTROLLER_NAMES = ("c1", "c2", "c3", "c4", "zv", "zvd", "ruckig")


def simulate_baseline(cfg: Config, controller, *, duration: float, target,
                      disturbance: Disturbance, x0=None, design: InnerDesign | None = None,
                      noise_seed: int = 0, controller_cfg: Config | None = None,
                      engine: str = "c") -> SimulationResult:
    """Simulate a :class:`~flexbeam.baselines.Controller` on the same plant and sensors as
    C1's loop (adversarial disturbances need C1's z and are not available).

    ``cfg`` is the truth (plant, friction, sensors); the controller is tuned on
    ``controller_cfg`` (default ``cfg``), so that a campaign can perturb the one and not the
    other. With ``engine="c"``, the reference of the whole run is computed first and the
    controller runs on a C fast loop: the motor PID of
    :class:`~flexbeam.baselines.TrackingController` (C3, ZV, ZVD, the jerk-limited move) and
    C4's PD with its strain term on ``flexbeam_pid_run``, C2's linear state feedback on
    ``flexbeam_linear_run``. Any other controller, and ``engine="python"``, calls the
    controller's Python ``command`` every sample on the same C plant
    (:class:`~flexbeam.simulation.truth.TruthSimulator`): the cross-check of the C laws."""
    from ..baselines import Context, LinearStateFeedback, StrainFeedback, TrackingController

    if disturbance.kind == "adversarial":
        raise ValueError("--disturbance adversarial needs C1's z^T P B; use it with c1")
    if engine not in ("c", "python"):
        raise ValueError(f"engine = {engine!r}: must be 'c' or 'python'")
    t0 = time.perf_counter()
    ccfg = controller_cfg or cfg
    design = design or design_inner(ccfg)
    dt = 1.0 / design.sample_rate
    tr = TruthSimulator(cfg, dt, x0=x0)
    controller.start(Context(cfg=ccfg, design=design, dt=dt), tr.x)
    n = int(round(duration / dt))
    t = dt * np.arange(n)
    delta = disturbance.samples(t)
    sigma_n = cfg.simulation.position_noise
    noise = position_noise(noise_seed, sigma_n, n) if sigma_n > 0 else np.zeros((n, 2))
    kind = type(controller).command
    loop = None
    if engine == "c" and kind in (TrackingController.command, StrainFeedback.command,
                                  LinearStateFeedback.command):
        targets = target_samples(target, t)
        plant = dict(Ad=tr.Ad, Bd=tr.Bd, tip_row=tr.tip_row, x0=tr.x, quantum=tr.q,
                     coulomb=tr.coulomb, stick_velocity=tr.stick_velocity,
                     input_limit=tr.u_max, dt=dt)
        if kind is LinearStateFeedback.command:
            ref = np.zeros((n, len(controller.K)))
            ref[:, -2] = controller.setpoint_samples(t, targets)
            loop = runtime.LinearLoop(K=controller.K, PB=controller.PB, gamma=controller.gamma,
                                      phi1_tip=controller.ctx.phi1_tip, **plant)
        else:
            ref = controller.reference_samples(t, targets)
            g = controller.gains
            if kind is StrainFeedback.command:     # PD + strain term, no integral, no ff
                gains = dict(kp=g["kp"], ki=0.0, kd=g["kd"], feedforward=0.0,
                             strain_gain=controller.kg, strain_unit=controller.strain_unit,
                             strain_row=tr.strain_row)
            else:
                gains = dict(kp=g["kp"], ki=g["ki"], kd=g["kd"], feedforward=controller.ff)
            loop = runtime.PidLoop(phi1_tip=1.0, **gains, **plant)
        try:
            log, _ = loop.run(ref, delta, noise)
        except FloatingPointError:
            raise FloatingPointError(f"controller {controller.name} returned a non-finite u"
                                     ) from None
        return _result(t, log, targets, design, t0)
    log = np.zeros((n, len(runtime.SIM_LOG_FIELDS)))
    targets = np.empty(n)
    u_max = cfg.stage.input_limit
    for k in range(n):
        meas = tr.measure(noise[k])
        p = target(t[k])
        u = float(controller.command(t[k], meas, p))
        if not np.isfinite(u):
            raise FloatingPointError(f"controller {controller.name} returned u = {u} at t = {t[k]}")
        s_u = tr.saturate(u)
        log[k, :7] = (u, s_u) + tr.true_outputs()
        log[k, 8] = runtime_status(u, u_max)
        targets[k] = p
        tr.step(s_u + delta[k])
    return _result(t, log, targets, design, t0)


def target_samples(target, t: np.ndarray) -> np.ndarray:
    """:math:`p_{ed}` at the times ``t`` (a target with a ``samples`` method is evaluated
    on the whole array at once)."""
    many = getattr(target, "samples", None)
    if many is not None:
        return np.asarray(many(t), dtype=float)
    return np.array([target(tk) for tk in t], dtype=float)


def _result(t, log, targets, design, t0) -> SimulationResult:
    out = {name: log[:, i] for i, name in enumerate(runtime.SIM_LOG_FIELDS)}
    out["status"] = out["status"].astype(int)
    out["target"] = targets
    out["u_r"] = np.zeros(len(t))
    return SimulationResult(t=t, log=out, x_ref=np.zeros((0, 4)), wall_time_s=time.perf_counter() - t0,
                            design=design)


def runtime_status(u: float, u_max: float) -> int:
    return 16 if abs(u) > u_max else 0


def simulate(cfg: Config, name: str, *, duration: float, target, disturbance: Disturbance,
             design: InnerDesign | None = None, seed: int = 0,
             controller_cfg: Config | None = None, planner=None, x0=None,
             law=None, law_fallback: str = "controller") -> SimulationResult:
    """Simulate the controller ``name`` (one of :data:`CONTROLLER_NAMES`).

    ``cfg`` gives the truth plant and sensors; ``controller_cfg`` (default ``cfg``), or the
    prebuilt ``design`` and ``planner``, the controller. ``x0`` is the truth's start state.
    ``law`` (an :class:`~flexbeam.outer.explicit.ExplicitLaw`) runs C1's outer loop from the
    explicit law, with the fallbacks ``law_fallback`` of
    :func:`~flexbeam.simulation.closed_loop.simulate_c1` (default: the C controller's own);
    the baselines ignore them.

    Raises
    ------
    ValueError
        For an unknown name.
    """
    if name == "c1":
        if design is None and controller_cfg is not None:
            design = design_inner(controller_cfg)
        return simulate_c1(cfg, duration=duration, target=target, disturbance=disturbance,
                           design=design, noise_seed=seed, planner=planner, x0=x0, law=law,
                           law_fallback=law_fallback)
    from ..baselines import BASELINES            # not imported by a C1 run

    if name not in BASELINES:
        raise ValueError(f"--controller = {name!r}: must be one of {', '.join(CONTROLLER_NAMES)}")
    return simulate_baseline(cfg, BASELINES[name](), duration=duration, target=target,
                             disturbance=disturbance, design=design, noise_seed=seed,
                             controller_cfg=controller_cfg, x0=x0)
