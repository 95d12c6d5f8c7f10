"""System identification of the rig: excitation, log format, stage least squares, FRF, modal fit."""

from .excitation import SIGNALS, Excitation, ExcitationError, excitation
from .experiment import run_excitation
from .export import identified_config, write_identified
from .frf import FrequencyResponse, periodic_frf
from .log import LOG_COLUMNS, LOG_UNITS, LogError, RigLog, read_log, write_log
from .modal import ModalFit, fit_modes
from .result import Estimate, Identification, identify
from .stage import StageFit, fit_stage

__all__ = ["SIGNALS", "Excitation", "ExcitationError", "excitation", "run_excitation",
           "identified_config", "write_identified", "FrequencyResponse", "periodic_frf",
           "LOG_COLUMNS", "LOG_UNITS", "LogError", "RigLog", "read_log", "write_log",
           "ModalFit", "fit_modes", "Estimate", "Identification", "identify", "StageFit",
           "fit_stage"]
