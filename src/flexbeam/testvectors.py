"""Reference data for the C tests: Python computes, writes raw little-endian float64, C replays."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

__all__ = ["REFERENCE_RIG", "reference_law", "inner_cases", "saturate_vectors",
           "propagate_vectors", "inner_vectors", "write_all"]

#: A fixed rig (the HIWIN numbers with some damping) so that the vectors do not depend on the
#: shipped configuration files.
REFERENCE_RIG = {
    "stage": {"mass": 15.0, "force_constant": 45.0, "viscous_friction": 32.0, "input_limit": 10.0},
    "beam": {"length": 0.4, "width": 3.98e-2, "thickness": 2.4e-3, "youngs_modulus": 71.7e9,
             "density": 2.7e3, "tip_mass": 0.0, "damping_ratios": [0.01, 0.005],
             "measured_frequencies": [72.5, 490.0, 1567.0]},
    "model": {"modes": 1},
    "constraints": {"tip_deflection": [-0.005, 0.005], "tip_deflection_rate": [-0.08, 0.08],
                    "base_position": [-0.05, 0.45], "base_velocity": [-2.05, 2.05]},
    "reference_constraints": {"tip_deflection": [-0.0048, 0.0048],
                              "tip_deflection_rate": [-0.05, 0.05],
                              "base_position": [-0.01, 0.41], "base_velocity": [-2.0, 2.0]},
    "disturbance": {"bound": 100.0 / 45.0},
    "inner": {"gains": [38.0, 38.0, 12000.0, 150.0],
              "lyapunov_weights": [38.774117, 0.38774117, 1.0e11, 1.0e6],
              "epsilon": 1.653, "integrator": True, "integrator_gain": 0.0024,
              "integrator_bound": 1.0, "relax_factor": 4.0},   # the C tests cover the blend too
}


def reference_law():
    """The inner-law parameters of :data:`REFERENCE_RIG` (a certified design)."""
    from .config import parse_config
    from .inner.design import design_inner
    from .inner.law import law_parameters

    return law_parameters(design_inner(parse_config(REFERENCE_RIG, source="REFERENCE_RIG")))


def inner_cases(p, count: int, seed: int):
    """Seeded states ``(x, x_r, u_r, delta_hat)`` that exercise every branch of the law.

    A quarter each: inside the linear region, near the c1 shell, near the c2 shell (both
    sides), and on zero crossings of z^T P B (z projected onto PB^perp, plus tiny offsets);
    a few exact special points (z = 0, z^T P B = 0 exactly).
    """
    rng = np.random.default_rng(seed)
    n = p.n
    L = np.linalg.cholesky(p.P)
    dirs = rng.normal(size=(count, n))
    y = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    z = np.linalg.solve(L.T, y.T).T                       # z^T P z = 1
    kind = np.arange(count) % 4
    rel = rng.uniform(-1e-6, 1e-6, count)
    level = np.where(kind == 0, rng.uniform(0, p.c1, count),
                     np.where(kind == 1, p.c1 * (1 + rel),
                              np.where(kind == 2, p.c2 * (1 + 100 * rel),
                                       rng.uniform(0, 1.5 * max(p.c2, p.c_relax), count))))
    z = z * np.sqrt(level)[:, None]
    cross = kind == 3
    pb = p.PB / (p.PB @ p.PB)
    z[cross] -= np.outer(z[cross] @ p.PB, pb) * (1 - rng.uniform(-1e-3, 1e-3, cross.sum()))[:, None]
    x_r = rng.normal(0, 1, (count, n)) * np.r_[np.full(n - 2, 1e-4), 0.2, 1.0]
    x = x_r + z
    u_r = rng.uniform(-4, 4, count)
    dh = rng.uniform(-p.integrator_bound, p.integrator_bound, count)
    dh[:5] = [p.integrator_bound, -p.integrator_bound, 0.0, 0.0, 0.0]
    x[0] = x_r[0]                                          # z = 0
    return x, x_r, u_r, dh


def inner_vectors(seed: int = 3, cases: int = 1000) -> np.ndarray:
    """Reference data for ``flexbeam_inner_step``: the parameters, then per case the inputs and
    the Python law's outputs ``(u, delta_hat_next, status, V, sigma)``."""
    from .inner.law import inner_step

    p = reference_law()
    x, x_r, u_r, dh = inner_cases(p, cases, seed)
    r = inner_step(p, dh, x, x_r, u_r)
    n = p.n
    head = [float(n), float(cases), float(p.integrator)] + list(p.K) + list(p.P.ravel()) \
        + list(p.Q.ravel()) + list(p.PB) + [p.c1, p.c2, p.c_relax, p.epsilon, p.sigma_disturbance,
                                            p.integrator_bound, p.integrator_gain, p.dt,
                                            p.input_limit]
    rows = np.column_stack([x, x_r, u_r, dh, r.u, r.delta_hat, r.status, r.V, r.sigma])
    return np.r_[np.array(head), rows.ravel()]


def _saturate_reference(u: float, u_max: float) -> float:
    if np.isnan(u):
        return 0.0
    return float(min(max(u, -u_max), u_max))


def saturate_vectors(seed: int = 1) -> np.ndarray:
    """Cases ``(u, u_M, S(u))``, with exact boundary values and infinities."""
    rng = np.random.default_rng(seed)
    u = np.r_[rng.normal(0, 15, 200), 10.0, -10.0, np.nextafter(10.0, 11), np.inf, -np.inf, 0.0]
    rows = [(x, 10.0, _saturate_reference(x, 10.0)) for x in u]
    return np.r_[len(rows), np.array(rows).ravel()]


def propagate_vectors(seed: int = 2, cases: int = 50) -> np.ndarray:
    """ZOH steps of the HIWIN 3-mode model at 5 kHz from random states and inputs."""
    from .config import parse_config
    from .model import state_space

    cfg = parse_config(REFERENCE_RIG, source="testvectors.REFERENCE_RIG")
    model = state_space(cfg, modes=3)
    Ad, Bd = model.discretize(2e-4)
    n = model.n_states
    rng = np.random.default_rng(seed)
    out = [float(n), float(cases)]
    for _ in range(cases):
        x0 = rng.normal(0, 1e-2, n)
        u = float(rng.uniform(-10, 10))
        x1 = Ad @ x0 + Bd[:, 0] * u
        out += list(Ad.ravel()) + list(Bd[:, 0]) + [u] + list(x0) + list(x1)
    return np.array(out)


def write_all(folder: str | Path) -> list[Path]:
    """Write every vector file into ``folder``; return the paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for name, data in VECTOR_FILES.items():
        data = data()
        p = folder / name
        np.asarray(data, dtype="<f8").tofile(p)
        written.append(p)
    return written


PWA_INT_KEYS = ("row_start", "horizon", "node_dim", "node_left", "node_right", "leaf_items")
PWA_DBL_KEYS = ("A_rows", "b", "gain", "offset", "lower", "upper", "node_split", "base_lo",
                "base_hi", "travel_lo", "travel_hi", "base_limits", "budget", "node_normal")


def pwa_vectors(seed: int = 4) -> np.ndarray:
    """A small explicit law of :data:`REFERENCE_RIG` (T = 20 ms) and queries with the Python
    locator's answers ``(u, region, status)``. Layout: ``[p, tolerance, queries]``, then for each
    array of :data:`PWA_INT_KEYS` + :data:`PWA_DBL_KEYS` its length and values, then per query
    ``x_r (p), target, u, region, status``."""
    from dataclasses import replace

    from .config import parse_config
    from .outer.law import _TOL
    from .outer.sampled import build_explicit_law
    from .outer.setup import planner_for

    cfg = parse_config(REFERENCE_RIG, source="REFERENCE_RIG")
    planner, _ = planner_for(cfg, sample_period=0.02)
    law = build_explicit_law(planner, samples=40, trajectory_moves=4, seed=seed, progress=False)
    # the vectors hold the arrays of PWA_INT_KEYS + PWA_DBL_KEYS only: the base limits are
    # checked with the region-wide ranges (the exact base rows are tested through ctypes)
    law.regions = [replace(r, base_rows=None) for r in law.regions]
    flat = law.flat()
    rng = np.random.default_rng(seed)
    g = planner.grid
    queries = []
    for _ in range(3):
        a, b = rng.uniform(g.lower[2], g.upper[2], 2)
        plan = planner.solve(g.rest_state(a), b)
        queries += [np.r_[x, b] for x in plan.x[:-1]]
    for _ in range(100):
        q = rng.uniform(law.lower, law.upper)
        b = rng.uniform(g.lower[2], g.upper[2])
        q[2] += b
        queries.append(np.r_[q, b])
    queries.append(np.r_[law.upper + 1.0, 0.2])
    out = [float(law.parameters), _TOL, float(len(queries))]
    for k in PWA_INT_KEYS + PWA_DBL_KEYS:
        v = np.asarray(flat[k], dtype=float).ravel()
        out += [float(v.size)] + list(v)
    for q in queries:
        u, region = law.evaluate(q[:-1], q[-1])
        out += list(q) + [u, float(region), 0.0 if region >= 0 else 8.0]
    return np.array(out)


SIM_STEPS = 1500


def sim_vectors(seed: int = 5) -> np.ndarray:
    """The simulator's fast loop on the 1-mode truth of :data:`REFERENCE_RIG` (no quantisation,
    velocities by differencing): 1500 samples of a minimum-time move without disturbance, so
    that the law stays in its linear region and rounding differences stay at rounding level
    (once sigma_1 acts they grow: it divides by z'PB; see tests/test_simulation.py), computed
    by :func:`_frictionless_loop` (numpy, independent of sim.c). Layout: ``[n, nr, steps]``,
    Ad, Bd, tip_row, Ad_ref, Bd_ref, ``phi1, quantum, coulomb, stick, u_M, dt, adversarial, exact``, x0, x_ref0, u_r,
    delta, then the log (steps x 9). The law's parameters are those of ``inner.bin``."""
    import copy

    from .config import parse_config
    from .model.plant import state_space, zoh
    from .outer.setup import planner_for

    rig = copy.deepcopy(REFERENCE_RIG)
    rig["simulation"] = {"truth_modes": 1, "sensor_resolution": 0.0}
    cfg = parse_config(rig, source="REFERENCE_RIG")
    law = reference_law()
    planner, design = planner_for(cfg, sample_period=0.005)
    plan = planner.solve(planner.grid.rest_state(0.0), 0.3)
    dt = law.dt
    u_r = np.repeat(plan.u, int(round(0.005 / dt)))[:SIM_STEPS]
    u_r = np.r_[u_r, np.zeros(SIM_STEPS - len(u_r))]
    delta = np.zeros(SIM_STEPS)
    truth = state_space(cfg, 1)
    Ad, Bd = zoh(truth.A, truth.B, dt)
    Adr, Bdr = zoh(design.model.A, design.model.B, dt)
    n = truth.n_states
    x0, xr0 = np.zeros(n), np.zeros(design.model.n_states)
    consts = [float(design.model.modes.phi_tip[0]), 0.0, 0.0, 1e-4, 10.0, dt, 0.0, 0.0]
    log = _frictionless_loop(law, Ad, Bd[:, 0], truth.output("tip_position"), Adr, Bdr[:, 0],
                             consts[0], consts[4], dt, x0, xr0, u_r, delta)
    head = [float(n), float(len(xr0)), float(SIM_STEPS)]
    body = [Ad.ravel(), Bd[:, 0], truth.output("tip_position"), Adr.ravel(), Bdr[:, 0],
            consts, x0, xr0, u_r, delta, log.ravel()]
    return np.concatenate([head] + [np.asarray(b, dtype=float) for b in body])


def _frictionless_loop(law, Ad, Bd, tip_row, Ad_ref, Bd_ref, phi1, u_max, dt, x0, xr0, u_r,
                       delta) -> np.ndarray:
    """The fast loop of ``runtime/src/sim.c`` for exact sensors and no friction, in numpy (the
    inner law through ctypes): the independent reference of ``sim.bin``. Positions exact,
    velocities by backward differences (0 at the first sample), ``S(u)`` (2), ``x <- Ad x +
    Bd (S(u) + Delta')`` and ``x_r <- Ad_ref x_r + Bd_ref u_r``; the log as
    :data:`flexbeam.runtime.SIM_LOG_FIELDS`."""
    from .runtime import InnerLaw, SIM_LOG_FIELDS

    c_law = InnerLaw(law)
    x, x_ref = np.array(x0, dtype=float), np.array(xr0, dtype=float)
    ib = len(x) - 2
    log = np.empty((len(u_r), len(SIM_LOG_FIELDS)))
    last = None
    for k in range(len(u_r)):
        pe, base = tip_row @ x, x[ib]
        w = pe - base
        w_rate, v_base = ((0.0, 0.0) if last is None
                          else ((w - (last[0] - last[1])) / dt, (base - last[1]) / dt))
        last = (pe, base)
        u, status = c_law.step(np.array([w / phi1, w_rate / phi1, base, v_base]), x_ref, u_r[k])
        s_u = min(max(u, -u_max), u_max)
        log[k] = (u, s_u, pe, w, tip_row[0:ib:2] @ x[1:ib:2], base, x[ib + 1],
                  c_law.output.V, status)
        x = Ad @ x + Bd * (s_u + delta[k])
        x_ref = Ad_ref @ x_ref + Bd_ref * u_r[k]
    return log


#: File name -> generator, for ``write_all`` and the freshness test.
VECTOR_FILES = {"saturate.bin": saturate_vectors, "propagate.bin": propagate_vectors,
                "inner.bin": inner_vectors, "pwa.bin": pwa_vectors, "sim.bin": sim_vectors}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="write the C runtime's reference vectors")
    ap.add_argument("folder", nargs="?", default="runtime/tests/vectors")
    args = ap.parse_args(argv)
    for p in write_all(args.folder):
        print(p)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
