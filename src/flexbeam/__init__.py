"""flexbeam: fast, vibration-free, constraint-safe point-to-point motion of flexible beams."""

import os as _os
import sys as _sys

_script = _os.path.basename(_sys.argv[0]) if _sys.argv else ""
if "numpy" not in _sys.modules and _script == "flexbeam":
    # the `flexbeam` command: BLAS on one thread unless the user says otherwise. The matrices
    # are tiny; OpenBLAS's second thread, spinning between calls, cost 0.15-0.2 s of a 0.5 s
    # `flexbeam simulate` on a busy 2-core machine (docs/paper-notes.md N39). It must be set
    # before numpy loads OpenBLAS; the results are the same (the CLI outputs compared).
    _os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from .config import Config, ConfigError, load_config, parse_config
from .model import BeamModes, StateSpaceModel, beam_modes, frequency_roots, state_space
from .status import Status

__version__ = "0.1.0"

#: Names imported on first use (PEP 562): ``import flexbeam`` stays light for the CLI.
_LAZY = {
    "TwoLoop": ("twoloop", "TwoLoop"),
    "design_inner": ("inner.design", "design_inner"),
    "DesignError": ("inner.design", "DesignError"),
    "l1_certificate": ("inner.peak", "l1_certificate"),
    "performance_limit": ("inner.limits", "performance_limit"),
    "planner_for": ("outer.setup", "planner_for"),
    "load_law": ("outer.setup", "load_law"),
    "HorizonTable": ("outer.horizon_table", "HorizonTable"),
    "horizon_table": ("outer.horizon_table", "horizon_table"),
    "InfeasibilityCertificate": ("outer.certificate", "InfeasibilityCertificate"),
    "infeasibility_certificate": ("outer.certificate", "infeasibility_certificate"),
    "ExplicitLaw": ("outer.explicit", "ExplicitLaw"),
    "LawFileError": ("outer.explicit", "LawFileError"),
    "simulate_c1": ("simulation.closed_loop", "simulate_c1"),
    "parse_disturbance": ("simulation.disturbance", "parse_disturbance"),
    "parse_target": ("simulation.targets", "parse_target"),
    "load_spec": ("campaign", "load_spec"),
    "run_campaign": ("campaign", "run_campaign"),
    "summarise": ("campaign", "summarise"),
    "replay_case": ("campaign", "replay_case"),
    "compare": ("analysis.compare", "compare"),
    "fastest_tuning": ("baselines.fastest", "fastest_tuning"),
}

__all__ = [
    "Config", "ConfigError", "load_config", "parse_config",
    "BeamModes", "StateSpaceModel", "beam_modes", "frequency_roots", "state_space", "Status",
    *_LAZY, "__version__",
]


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        value = getattr(importlib.import_module(f".{module}", __name__), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'flexbeam' has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
