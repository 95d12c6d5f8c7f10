"""The model description of an FMU: its variables, written once as modelDescription.xml and as the C header of their value references."""

from __future__ import annotations

import uuid
from dataclasses import dataclass
from xml.sax.saxutils import quoteattr

from .. import __version__

__all__ = ["Variable", "ModelDescription", "UNITS"]

#: The units the FMUs use (SI), as FMI 2.0 <Unit> elements: name -> (description, SI
#: exponents kg, m, s, A).
UNITS = {
    "m": ("metre", {"m": 1}),
    "m/s": ("metre per second", {"m": 1, "s": -1}),
    "V": ("volt", {"kg": 1, "m": 2, "s": -3, "A": -1}),
    "1": ("dimensionless", {}),
}


@dataclass(frozen=True)
class Variable:
    """One scalar variable of an FMU.

    Attributes
    ----------
    name : str
        Its name, also the C identifier ``FLEXBEAM_FMU_VR_<NAME>`` of its value reference.
    type : {"Real", "Integer"}
    causality : {"input", "output", "parameter"}
    description : str
    unit : str or None
        A key of :data:`UNITS` (Real only).
    start : float or None
        Start value: required of inputs and parameters, none for outputs (computed).
    """

    name: str
    type: str
    causality: str
    description: str
    unit: str | None = None
    start: float | None = None

    def __post_init__(self):
        if self.type not in ("Real", "Integer"):
            raise ValueError(f"{self.name}: type = {self.type!r}: must be Real or Integer")
        if self.causality not in ("input", "output", "parameter"):
            raise ValueError(f"{self.name}: causality = {self.causality!r}")
        if (self.start is None) != (self.causality == "output"):
            raise ValueError(f"{self.name}: inputs and parameters have a start value, outputs "
                             "none")
        if self.unit is not None and self.unit not in UNITS:
            raise ValueError(f"{self.name}: unit = {self.unit!r}: must be one of {list(UNITS)}")


@dataclass(frozen=True)
class ModelDescription:
    r"""An FMI 2.0 co-simulation model description.

    Value references are given per type in the order of ``variables`` (Real 0, 1, ...;
    Integer 0, 1, ...); the Real inputs come first, so that the C wrapper keeps them in
    ``FLEXBEAM_FMU_REAL_INPUTS`` slots.

    Attributes
    ----------
    model_name, identifier : str
        ``modelName`` and the ``modelIdentifier`` (the shared library's name).
    description : str
    variables : tuple of Variable
    step_size : float
        The default communication step (the sample period, s).
    stop_time : float
        The default experiment's stop time (s).
    multiple_steps : bool
        Whether a communication step may be a whole multiple of ``step_size``.
    feedthrough : bool
        Whether the outputs depend directly on the inputs (the controller's u on its
        measurements) or only on the state (the plant).
    sources : tuple of str
        The C files of ``sources/`` that build the shared library.
    digest : str
        What the GUID is derived from (the generated data's sha256): the same design gives the
        same GUID.
    """

    model_name: str
    identifier: str
    description: str
    variables: tuple
    step_size: float
    stop_time: float
    multiple_steps: bool
    feedthrough: bool
    sources: tuple
    digest: str

    @property
    def guid(self) -> str:
        """``{uuid}``, a UUID-5 of the digest and the variables."""
        key = self.digest + ";" + ";".join(f"{v.name}:{v.type}:{v.causality}"
                                           for v in self.variables)
        return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, "flexbeam-fmu:" + key)) + "}"

    def value_references(self) -> dict:
        """name -> value reference (per type, in order)."""
        counts, out = {"Real": 0, "Integer": 0}, {}
        for v in self.variables:
            out[v.name] = counts[v.type]
            counts[v.type] += 1
        return out

    def xml(self) -> str:
        """The text of modelDescription.xml."""
        vr = self.value_references()
        used = sorted({v.unit for v in self.variables if v.unit})
        units = []
        for u in used:
            text, exps = UNITS[u]
            attrs = "".join(f' {k}="{e}"' for k, e in exps.items())
            units.append(f'    <Unit name={quoteattr(u)}><BaseUnit{attrs}/></Unit>  <!-- {text} -->')
        rows = []
        for v in self.variables:
            var = ("continuous" if v.type == "Real" and v.causality != "parameter"
                   and not self.feedthrough else
                   "fixed" if v.causality == "parameter" else "discrete")
            attrs = [f"name={quoteattr(v.name)}", f'valueReference="{vr[v.name]}"',
                     f"description={quoteattr(v.description)}",
                     f'causality="{v.causality}"', f'variability="{var}"']
            if v.causality == "parameter":
                attrs.append('initial="exact"')
            elif v.causality == "output":
                attrs.append('initial="calculated"')
            inner = []
            if v.unit:
                inner.append(f"unit={quoteattr(v.unit)}")
            if v.start is not None:
                inner.append(f'start="{v.start!r}"' if v.type == "Real" else
                             f'start="{int(v.start)}"')
            rows.append(f"    <ScalarVariable {' '.join(attrs)}>\n"
                        f"      <{v.type} {' '.join(inner)}/>\n    </ScalarVariable>")
        index = {v.name: i + 1 for i, v in enumerate(self.variables)}
        inputs = " ".join(str(index[v.name]) for v in self.variables if v.causality == "input")
        outs = [v for v in self.variables if v.causality == "output"]
        deps = f' dependencies="{inputs}"' if self.feedthrough else ' dependencies=""'
        structure = "\n".join(f'      <Unknown index="{index[v.name]}"{deps}/>' for v in outs)
        # at initialization every output may depend on every known (no dependencies list)
        initial = "\n".join(f'      <Unknown index="{index[v.name]}"/>' for v in outs)
        files = "\n".join(f"        <File name={quoteattr(f)}/>" for f in self.sources)
        return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName={quoteattr(self.model_name)}
  guid="{self.guid}"
  description={quoteattr(self.description)}
  generationTool="flexbeam {__version__}"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">
  <CoSimulation
    modelIdentifier={quoteattr(self.identifier)}
    needsExecutionTool="false"
    canHandleVariableCommunicationStepSize="{str(self.multiple_steps).lower()}"
    canInterpolateInputs="false"
    maxOutputDerivativeOrder="0"
    canRunAsynchronuously="false"
    canBeInstantiatedOnlyOncePerProcess="false"
    canNotUseMemoryManagementFunctions="false"
    canGetAndSetFMUstate="false"
    canSerializeFMUstate="false"
    providesDirectionalDerivative="false">
    <SourceFiles>
{files}
    </SourceFiles>
  </CoSimulation>
  <UnitDefinitions>
{chr(10).join(units)}
  </UnitDefinitions>
  <LogCategories>
    <Category name="logStatusWarning" description="a warning: a non-finite input"/>
    <Category name="logStatusError" description="an error: a refused call, its reason"/>
    <Category name="logAll" description="everything"/>
  </LogCategories>
  <DefaultExperiment startTime="0.0" stopTime="{self.stop_time!r}" stepSize="{self.step_size!r}"/>
  <ModelVariables>
{chr(10).join(rows)}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
{structure}
    </Outputs>
    <InitialUnknowns>
{initial}
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""

    def header(self) -> str:
        """The C header ``flexbeam_fmu_model.h``: the GUID and the value references."""
        vr = self.value_references()
        reals = [v for v in self.variables if v.type == "Real"]
        n_in = 0
        for v in reals:                     # the leading Real inputs
            if v.causality != "input":
                break
            n_in += 1
        lines = [f"/* flexbeam_fmu_model.h - {self.model_name}: the GUID and value references "
                 "of modelDescription.xml; generated by `flexbeam fmu`, do not edit. */",
                 "#ifndef FLEXBEAM_FMU_MODEL_H", "#define FLEXBEAM_FMU_MODEL_H", "",
                 f'#define FLEXBEAM_FMU_GUID "{self.guid}"',
                 f"#define FLEXBEAM_FMU_REALS {len(reals)}",
                 f"#define FLEXBEAM_FMU_REAL_INPUTS {n_in}",
                 f"#define FLEXBEAM_FMU_INTEGERS "
                 f"{sum(v.type == 'Integer' for v in self.variables)}", ""]
        for v in self.variables:
            lines.append(f"/** {v.type} {v.causality}: {v.description} */")
            lines.append(f"#define FLEXBEAM_FMU_VR_{v.name.upper()} {vr[v.name]}")
            if v.causality == "parameter":
                lines.append(f"#define FLEXBEAM_FMU_{v.name.upper()}_DEFAULT {v.start!r}")
        return "\n".join(lines + ["", "#endif", ""])
