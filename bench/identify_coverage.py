"""Coverage of identify's intervals and its errors over seeded repetitions (issue 18).

    python bench/identify_coverage.py [REPS] [SIGNALS] [SEED]
                                  (default 50, chirp,multisine,prbs, noise seeds from 1000)

The truth is configs/identify-truth.toml; the excitation is designed on configs/hiwin-switching.toml
with 1 % damping (as tests/test_identify.py). Prints, per signal and parameter, the fraction
of repetitions whose reported interval holds the true value (each family -- the three
omega, the three zeta, the stage's ratios -- holds together at 95 %, so each interval alone
at 98.3 %: docs/paper-notes.md N34), the same for the marginal 95 % interval
(+-1.96 sigma of the modal covariance), the largest relative error, and per family the
fraction of repetitions whose intervals all hold at once.
"""

import sys
import time
import tomllib
from pathlib import Path

import numpy as np
from scipy.stats import norm

from flexbeam import load_config, parse_config
from flexbeam.identify import excitation, identify, run_excitation
from flexbeam.model.beam import beam_modes

ROOT = Path(__file__).resolve().parents[1]


def main(reps: int, signals: list[str], first_seed: int = 1000) -> None:
    raw = tomllib.loads((ROOT / "configs/hiwin-switching.toml").read_text())
    raw["beam"]["damping_ratios"] = [0.01]
    prior = parse_config(raw, "hiwin 1 %")
    truth = load_config(ROOT / "configs/identify-truth.toml")
    bm = beam_modes(truth.beam, truth.stage, 3)
    tv = {**{f"omega_{i + 1}": bm.omega[i] for i in range(3)},
          **{f"zeta_{i + 1}": bm.damping[i] for i in range(3)},
          "k_over_mass": truth.stage.force_constant / bm.Mb,
          "b_over_mass": truth.stage.viscous_friction / bm.Mb,
          "coulomb_over_mass": truth.simulation.coulomb_friction / bm.Mb}
    for sig in signals:
        exc = excitation(prior, sig)
        hit = {k: 0 for k in tv}
        marginal = {k: 0 for k in tv if k.startswith(("omega", "zeta"))}
        joint = {"omega": 0, "zeta": 0, "stage": 0}
        err = {k: 0.0 for k in tv}
        width = {k: 0.0 for k in tv}
        t0 = time.perf_counter()
        for seed in range(reps):
            ident = identify(run_excitation(truth, exc, seed=first_seed + seed), 3, prior)
            est = {**{f"omega_{i + 1}": ident.omega[i] for i in range(3)},
                   **{f"zeta_{i + 1}": ident.zeta[i] for i in range(3)},
                   "k_over_mass": ident.k_over_mass, "b_over_mass": ident.b_over_mass,
                   "coulomb_over_mass": ident.coulomb_over_mass}
            inside = {k: e.contains(tv[k]) for k, e in est.items()}
            sd = np.sqrt(np.diag(ident.modal.covariance))
            for k in marginal:
                j = int(k[-1]) - 1 + (3 if k.startswith("zeta") else 0)
                x = (ident.omega if k.startswith("omega") else ident.zeta)[j % 3].value
                marginal[k] += abs(x - tv[k]) <= norm.ppf(0.975) * sd[j]
            for fam in joint:
                joint[fam] += all(v for k, v in inside.items()
                                  if k.startswith(fam) or (fam == "stage" and "mass" in k))
            for k, e in est.items():
                hit[k] += inside[k]
                err[k] = max(err[k], abs(e.value / tv[k] - 1))
                width[k] += e.relative_half_width / reps
        print(f"{sig}: {reps} repetitions (seeds {first_seed}-{first_seed + reps - 1}), "
              f"{exc.duration:g} s logs, "
              f"{time.perf_counter() - t0:.0f} s")
        for k in tv:
            m = f"  (marginal 95 %: {marginal[k] / reps:6.1%})" if k in marginal else ""
            print(f"  {k:18s} coverage {hit[k] / reps:6.1%}  max error {err[k]:.2e}  "
                  f"mean half-width {width[k]:.2e}{m}")
        print("  joint: " + ", ".join(f"{fam} {v / reps:.1%}" for fam, v in joint.items()))
        sys.stdout.flush()


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 50,
         sys.argv[2].split(",") if len(sys.argv) > 2 else ["chirp", "multisine", "prbs"],
         int(sys.argv[3]) if len(sys.argv) > 3 else 1000)
