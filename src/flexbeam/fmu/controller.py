"""The controller FMU: the exported C controller (`flexbeam export`'s data and sources) as an FMI 2.0 (or 3.0) co-simulation unit at the inner rate."""

from __future__ import annotations

from pathlib import Path

from ..config import Config
from ..export import CONTROLLER_SOURCES, generate_sources
from .description import ModelDescription, Variable
from .package import (FMUError, FMUResult, check_output_file, digest,
                      wrapper_c_files, write_fmu)

__all__ = ["CONTROLLER_VARIABLES", "CONTROLLER_IDENTIFIER", "build_controller_fmu"]

#: The model identifier (and shared library name) of the controller FMU.
CONTROLLER_IDENTIFIER = "flexbeam_controller"

#: The controller FMU's variables (the Real inputs first; value references in this order).
CONTROLLER_VARIABLES = (
    Variable("base_position", "Real", "input", "measured base (stage) position p_b at this "
             "sample (the encoder); at initialization also the reference's start, at rest",
             "m", 0.0),
    Variable("tip_deflection", "Real", "input", "measured tip deflection w(L) = p_e - p_b at "
             "this sample (the tip sensor)", "m", 0.0),
    Variable("target", "Real", "input", "target tip position p_ed, read by the outer step at "
             "each period boundary kT (and at initialization)", "m", 0.0),
    Variable("u", "Real", "output", "command u of (24) at this sample, from this sample's "
             "measurements (direct feedthrough); the actuator applies S(u) = clip(u, +-u_M) "
             "until the next sample", "V"),
    Variable("u_r", "Real", "output", "reference input u_r of the current outer period "
             "(explicit law (31) or its fallback)", "V"),
    Variable("V_over_c2", "Real", "output", "V/c2 = z'Pz/c2 at this sample: <= 1 inside the "
             "invariant set Omega", "1"),
    Variable("reference_base_position", "Real", "output", "base position of the reference "
             "state x_r at this sample", "m"),
    Variable("status", "Integer", "output", "status flags of the inner step "
             "(flexbeam_status: 4 outside Omega, 16 saturated, 2 non-finite input)"),
    Variable("outer_status", "Integer", "output", "status flags of the last outer step (0: the "
             "law served; 128/256/512: a fallback, with the law's reason, 8 outside the "
             "partition)"),
    Variable("outer_action", "Integer", "output", "what the last outer step did "
             "(flexbeam_outer_action: 0 law, 1 at rest, 2 brake, 3 hold, 4 plan tail; -1 none "
             "yet)"),
)


def _require_certified(cfg: Config) -> None:
    """The design's certificate (``flexbeam design``'s exit status), else :class:`FMUError`."""
    from ..inner.report import design_report

    rep = design_report(cfg, moves=cfg.inner.switching == "none")   # a linear law: N36
    if not rep.certified:
        checks = (rep.moves.checks if rep.linear_law and rep.moves is not None else rep.checks)
        failed = "; ".join(f"{c.name}: {c.value:.6g} {c.relation} {c.limit:.6g} fails "
                           f"({c.description})" for c in checks if not c.ok)
        if not failed:
            failed = "the move certificate needs [inner] estimator = \"kalman\""
        raise FMUError(f"CONFIG = {str(cfg.source)!r}: the inner-loop design is not certified "
                       f"({failed}; see `flexbeam design {cfg.source}`): the controller FMU "
                       "bakes in certified designs only")


def build_controller_fmu(cfg: Config, out: str | Path, *, law, law_source: str | None = None,
                         fmi_version: int = 2) -> FMUResult:
    r"""Write the controller of ``cfg`` as an FMI 2.0 (or 3.0) co-simulation FMU.

    The FMU is the exported controller (:func:`flexbeam.export.generate_sources`: the same
    generated ``static const`` design, the same ``flexbeam.h`` sources) behind a thin FMI
    wrapper (``runtime/fmu/fmu_controller.c``). One communication step is one inner sample
    :math:`\Delta t = 1/f_s`; another step size is refused with an error (the FMU does not
    sub-step). Each step: the outer step at a period boundary :math:`kT` (the explicit law,
    its plan tail, brake or hold fallbacks, flagged), then the inner law on the Kalman
    filter's estimate from the measured :math:`(w, p_b)`; the output :math:`u` is a direct
    feedthrough of this sample's measurements. The reference starts at rest at the measured
    base position. There are no parameters: the design is baked in and cannot be changed
    at run time.

    Parameters
    ----------
    cfg : Config
        A configuration whose inner-loop design certifies (``flexbeam design`` exits 0),
        with ``[inner] estimator = "kalman"`` and ``computation_delay = 0``.
    out : path
        The ``.fmu`` file to write (atomically: an error leaves nothing).
    law : ExplicitLaw
        The explicit law of the outer loop, built for ``cfg`` on the grid :math:`T_s = T`
        (``flexbeam explicit build``): a target has no online planner.
    law_source : str, optional
        Where the law came from (for the provenance comments).
    fmi_version : {2, 3}
        FMI 3.0 adds the thin adapter ``runtime/fmu/fmu_fmi3.c`` onto the same wrapper.

    Raises
    ------
    FMUError
        A bad ``out``, no law, a design that does not certify or that the wrapper does not
        support, no C compiler.
    ExportError, LawFileError, DesignError
        As :func:`flexbeam.export.export_controller`.
    """
    out = check_output_file(out)
    if fmi_version not in (2, 3):
        raise FMUError(f"--fmi-version = {fmi_version!r}: must be 2 or 3")
    if law is None:
        raise FMUError("--law: the controller FMU needs the explicit law of the outer loop "
                       "(flexbeam explicit build CONFIG --out LAW.npz): the C controller has no "
                       "online planner")
    _require_certified(cfg)
    if cfg.inner.estimator != "kalman":
        raise FMUError(f"[inner] estimator = {cfg.inner.estimator!r}: the controller FMU reads "
                       "the measured (w, p_b) and needs the Kalman filter (\"kalman\")")
    if cfg.inner.computation_delay != 0:
        raise FMUError(f"[inner] computation_delay = {cfg.inner.computation_delay}: the "
                       "controller FMU outputs u at the sample it is computed for (0 only)")
    gen = generate_sources(cfg, law=law, law_source=law_source)
    generated = {k: v for k, v in gen.files.items() if k.startswith("flexbeam_controller_data")}
    c_files = tuple(sorted([Path(f).name for f in CONTROLLER_SOURCES if f.endswith(".c")]
                           + ["flexbeam_controller_data.c"]
                           + list(wrapper_c_files("fmu_controller.c", fmi_version))))
    md = ModelDescription(
        model_name="flexbeam_controller",
        identifier=CONTROLLER_IDENTIFIER,
        description=(f"flexbeam two-loop tip-tracking controller of {cfg.source} (config sha256 "
                     f"{gen.config_sha256}): the inner law on a Kalman filter at "
                     f"{1 / gen.dt:g} Hz and the explicit outer law ({gen.regions} regions) "
                     f"every {gen.steps_per_period} samples. The certified design is baked in: "
                     "the FMU has no parameters. One communication step = one inner sample "
                     f"({gen.dt!r} s); any other step size is refused. Built from the exported "
                     f"C controller, flexbeam commit {gen.commit}."),
        variables=CONTROLLER_VARIABLES,
        step_size=gen.dt, stop_time=1.0, multiple_steps=False, feedthrough=True,
        sources=c_files, digest=digest(generated), fmi_version=fmi_version)
    return write_fmu(out, md, generated,
                     tuple(CONTROLLER_SOURCES) + ("fmu/fmu_controller.c",),
                     config_sha256=gen.config_sha256, regions=gen.regions)
