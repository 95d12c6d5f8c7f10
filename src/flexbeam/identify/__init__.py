"""System identification of the rig: excitation, log format, stage least squares, FRF, modal fit."""

# The excitation is imported here (the command line's parser reads `SIGNALS` on every command,
# and the function `excitation` must shadow its module's name); the estimators load on first
# use (PEP 562): importing them all cost 44-94 ms of each command's start (N45).
from .excitation import SIGNALS, Excitation, ExcitationError, excitation

_WHERE = {
    "SIGNALS": "excitation", "Excitation": "excitation", "ExcitationError": "excitation",
    "excitation": "excitation", "run_excitation": "experiment",
    "identified_config": "export", "write_identified": "export",
    "FrequencyResponse": "frf", "periodic_frf": "frf",
    "LOG_COLUMNS": "log", "LOG_UNITS": "log", "LogError": "log", "RigLog": "log",
    "read_log": "log", "write_log": "log",
    "ModalFit": "modal", "fit_modes": "modal",
    "Estimate": "result", "Identification": "result", "identify": "result",
    "StageFit": "stage", "fit_stage": "stage",
}

__all__ = list(_WHERE)


def __getattr__(name: str):
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from importlib import import_module

    value = getattr(import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
