"""FMI 2.0 and 3.0 co-simulation units of the controller and of the rig's truth plant (`flexbeam fmu`)."""

from .controller import CONTROLLER_VARIABLES, build_controller_fmu
from .cosim import CoSimulation, cosimulate
from .package import FMUError, FMUResult
from .plant import PLANT_VARIABLES, build_plant_fmu

__all__ = ["build_controller_fmu", "build_plant_fmu", "cosimulate", "CoSimulation", "FMUError",
           "FMUResult", "CONTROLLER_VARIABLES", "PLANT_VARIABLES"]
