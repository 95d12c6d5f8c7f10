"""Reference data for the C tests: Python computes, writes raw little-endian float64, C replays."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

__all__ = ["REFERENCE_RIG", "saturate_vectors", "propagate_vectors", "write_all"]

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
}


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
    for name, data in (("saturate.bin", saturate_vectors()), ("propagate.bin", propagate_vectors())):
        p = folder / name
        np.asarray(data, dtype="<f8").tofile(p)
        written.append(p)
    return written


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="write the C runtime's reference vectors")
    ap.add_argument("folder", nargs="?", default="runtime/tests/vectors")
    args = ap.parse_args(argv)
    for p in write_all(args.folder):
        print(p)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
