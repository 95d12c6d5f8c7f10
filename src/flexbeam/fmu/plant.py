"""The plant FMU: the simulator's truth plant of the rig (modes, Coulomb friction, quantised sensors) as an FMI 2.0 (or 3.0) co-simulation unit."""

from __future__ import annotations

from pathlib import Path

from ..config import Config
from ..export import PLANT_SOURCES, generate_sources
from .description import ModelDescription, Variable
from .package import FMUError, FMUResult, check_output_file, digest, wrapper_c_files, write_fmu

__all__ = ["PLANT_VARIABLES", "PLANT_IDENTIFIER", "build_plant_fmu"]

#: The model identifier (and shared library name) of the plant FMU.
PLANT_IDENTIFIER = "flexbeam_rig"

#: The controller's files that sim.c links (saturation, the fast loops' inner law, ZOH).
_SIM_NEEDS = ("include/flexbeam.h", "src/propagate.c", "src/inner.c", "src/status.c")

#: The plant FMU's variables (the Real inputs first; value references in this order).
PLANT_VARIABLES = (
    Variable("u", "Real", "input", "drive command; the amplifier applies S(u) = clip(u, +-u_M) "
             "held over the step", "V", 0.0),
    Variable("disturbance", "Real", "input", "matched input disturbance Delta' added to S(u), "
             "held over the step (force / k)", "V", 0.0),
    Variable("start_position", "Real", "parameter", "base position at the start time: the "
             "stage at rest, the beam undeflected", "m", 0.0),
    Variable("tip_deflection", "Real", "output", "measured tip deflection w(L): the quantised "
             "tip position minus the quantised base position", "m"),
    Variable("base_position", "Real", "output", "measured base position p_b (quantised "
             "encoder)", "m"),
    Variable("true_tip_position", "Real", "output", "true tip position p_e of the truth plant",
             "m"),
    Variable("true_tip_deflection", "Real", "output", "true tip deflection w(L)", "m"),
    Variable("true_tip_deflection_rate", "Real", "output", "true tip deflection rate w'(L)",
             "m/s"),
    Variable("true_base_position", "Real", "output", "true base position p_b", "m"),
    Variable("true_base_velocity", "Real", "output", "true base velocity p_b'", "m/s"),
)


def build_plant_fmu(cfg: Config, out: str | Path, *, fmi_version: int = 2) -> FMUResult:
    r"""Write the truth plant of ``cfg`` as an FMI 2.0 (or 3.0) co-simulation FMU.

    The plant is the simulator's (``flexbeam_sim.h``: ``[simulation] truth_modes`` modes,
    Coulomb friction with stiction, the position sensors' quantum), with the data that
    :func:`flexbeam.export.generate_sources` writes for the exported example, stepped by
    ``sim.c`` behind a thin FMI wrapper (``runtime/fmu/fmu_plant.c``). Inputs: :math:`u`
    (the amplifier applies :math:`S(u)`) and a matched disturbance :math:`\Delta'`, both
    held over a step; outputs at a communication point: the sensors' readings (quantised
    :math:`w` and :math:`p_b`) and the true state; no direct feedthrough. A communication
    step is a whole multiple :math:`m \ge 1` of the sample period :math:`1/f_s` (the exact
    ZOH step :math:`m` times); another step size is refused.

    Parameters
    ----------
    cfg : Config
    out : path
        The ``.fmu`` file to write (atomically).
    fmi_version : {2, 3}
        FMI 3.0 adds the thin adapter ``runtime/fmu/fmu_fmi3.c`` onto the same wrapper.

    Raises
    ------
    FMUError
        A bad ``out``, ``[simulation] position_noise > 0`` (the FMU has no noise source), no C
        compiler.
    ExportError, DesignError
        As :func:`flexbeam.export.export_controller`.
    """
    out = check_output_file(out)
    if fmi_version not in (2, 3):
        raise FMUError(f"--fmi-version = {fmi_version!r}: must be 2 or 3")
    if cfg.simulation.position_noise > 0:
        raise FMUError(f"[simulation] position_noise = {cfg.simulation.position_noise!r}: the "
                       "plant FMU's sensors are deterministic (the quantum only); set it to 0 "
                       "and add noise in the master")
    gen = generate_sources(cfg)
    generated = {k: v for k, v in gen.files.items() if k.startswith("flexbeam_plant_data")}
    runtime_files = tuple(PLANT_SOURCES) + _SIM_NEEDS
    c_files = tuple(sorted([Path(f).name for f in runtime_files if f.endswith(".c")]
                           + ["flexbeam_plant_data.c"]
                           + list(wrapper_c_files("fmu_plant.c", fmi_version))))
    runtime_files += ("fmu/fmu_plant.c",)
    md = ModelDescription(
        model_name="flexbeam_rig",
        identifier=PLANT_IDENTIFIER,
        description=(f"flexbeam truth plant of {cfg.source} (config sha256 {gen.config_sha256}):"
                     f" the stage and the beam's [simulation] truth_modes = "
                     f"{cfg.simulation.truth_modes} modes, Coulomb friction "
                     f"{cfg.simulation.coulomb_friction:g} N, position sensors quantised to "
                     f"{cfg.simulation.sensor_resolution:g} m. Input u (V, saturated at "
                     f"{cfg.stage.input_limit:g} V) and a matched disturbance (V); outputs the "
                     "measured and the true signals. A communication step is a whole multiple of"
                     f" {gen.dt!r} s. Built from flexbeam's C simulator, commit {gen.commit}."),
        variables=PLANT_VARIABLES,
        step_size=gen.dt, stop_time=1.0, multiple_steps=True, feedthrough=False,
        sources=c_files, digest=digest(generated), fmi_version=fmi_version)
    return write_fmu(out, md, generated, runtime_files, config_sha256=gen.config_sha256)
