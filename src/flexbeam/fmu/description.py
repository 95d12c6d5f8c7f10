"""The model description of an FMU: its variables, written once as modelDescription.xml and as the C header of their value references."""

from __future__ import annotations

import uuid
from dataclasses import dataclass
from xml.sax.saxutils import quoteattr

from .. import __version__

__all__ = ["Variable", "ModelDescription", "UNITS", "FMI_VERSIONS"]

#: The FMI versions written: 2 (FMI 2.0) and 3 (FMI 3.0, co-simulation).
FMI_VERSIONS = (2, 3)

#: FMI 3.0's type element of each variable type.
_FMI3_TYPES = {"Real": "Float64", "Integer": "Int32"}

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
    r"""An FMI 2.0 or 3.0 co-simulation model description.

    Value references are given per type in the order of ``variables`` (Real 0, 1, ...;
    Integer 0, 1, ...); the Real inputs come first, so that the C wrapper keeps them in
    ``FLEXBEAM_FMU_REAL_INPUTS`` slots. FMI 3.0 wants them unique over all types: there the
    Float64 keep the Real references, an Int32 is the number of Reals plus its Integer
    reference, and the independent variable ``time`` comes last (``runtime/fmu/fmu_fmi3.c``
    maps them back).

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
    fmi_version : {2, 3}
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
    fmi_version: int = 2

    def __post_init__(self):
        if self.fmi_version not in FMI_VERSIONS:
            raise ValueError(f"--fmi-version = {self.fmi_version!r}: must be 2 or 3")

    @property
    def guid(self) -> str:
        """``{uuid}``, a UUID-5 of the digest and the variables (FMI 3.0's
        ``instantiationToken``)."""
        key = self.digest + ";" + ";".join(f"{v.name}:{v.type}:{v.causality}"
                                           for v in self.variables)
        if self.fmi_version == 3:
            key += ";fmi3"
        return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, "flexbeam-fmu:" + key)) + "}"

    def value_references(self) -> dict:
        """name -> value reference (per type, in order)."""
        counts, out = {"Real": 0, "Integer": 0}, {}
        for v in self.variables:
            out[v.name] = counts[v.type]
            counts[v.type] += 1
        return out

    def value_references3(self) -> dict:
        """name -> FMI 3.0 value reference (unique over all types; ``time`` last)."""
        vr = self.value_references()
        reals = sum(v.type == "Real" for v in self.variables)
        out = {v.name: vr[v.name] + (reals if v.type == "Integer" else 0) for v in self.variables}
        out["time"] = len(self.variables)
        return out

    def _units(self) -> str:
        rows = []
        for u in sorted({v.unit for v in self.variables if v.unit}):
            text, exps = UNITS[u]
            attrs = "".join(f' {k}="{e}"' for k, e in exps.items())
            rows.append(f'    <Unit name={quoteattr(u)}><BaseUnit{attrs}/></Unit>  <!-- {text} -->')
        return "\n".join(rows)

    def _shared_elements(self) -> str:
        """The elements FMI 2.0 and 3.0 write alike: units, log categories, the experiment."""
        return f"""  <UnitDefinitions>
{self._units()}
  </UnitDefinitions>
  <LogCategories>
    <Category name="logStatusWarning" description="a warning: a non-finite input"/>
    <Category name="logStatusError" description="an error: a refused call, its reason"/>
    <Category name="logAll" description="everything"/>
  </LogCategories>
  <DefaultExperiment startTime="0.0" stopTime="{self.stop_time!r}" stepSize="{self.step_size!r}"/>
"""

    def _attributes(self, v: Variable, vr: int) -> list:
        """A variable's attributes common to FMI 2.0 and 3.0."""
        attrs = [f"name={quoteattr(v.name)}", f'valueReference="{vr}"',
                 f"description={quoteattr(v.description)}", f'causality="{v.causality}"',
                 f'variability="{self._variability(v)}"']
        if v.causality == "parameter":
            attrs.append('initial="exact"')
        elif v.causality == "output":
            attrs.append('initial="calculated"')
        return attrs

    def _start(self, v: Variable) -> list:
        if v.start is None:
            return []
        return [f'start="{v.start!r}"' if v.type == "Real" else f'start="{int(v.start)}"']

    def _variability(self, v: Variable) -> str:
        return ("continuous" if v.type == "Real" and v.causality != "parameter"
                and not self.feedthrough else
                "fixed" if v.causality == "parameter" else "discrete")

    def xml(self) -> str:
        """The text of modelDescription.xml (FMI 2.0 or 3.0 by :attr:`fmi_version`)."""
        if self.fmi_version == 3:
            return self._xml3()
        vr = self.value_references()
        rows = []
        for v in self.variables:
            attrs = self._attributes(v, vr[v.name])
            inner = ([f"unit={quoteattr(v.unit)}"] if v.unit else []) + self._start(v)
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
{self._shared_elements()}  <ModelVariables>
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

    def _xml3(self) -> str:
        vr = self.value_references3()
        rows = [f'    <Float64 name="time" valueReference="{vr["time"]}" causality="independent" '
                'variability="continuous" description="simulation time"/>']
        for v in self.variables:
            attrs = (self._attributes(v, vr[v.name])
                     + ([f"unit={quoteattr(v.unit)}"] if v.unit else []) + self._start(v))
            rows.append(f"    <{_FMI3_TYPES[v.type]} {' '.join(attrs)}/>")
        inputs = " ".join(str(vr[v.name]) for v in self.variables if v.causality == "input")
        outs = [v for v in self.variables if v.causality == "output"]
        deps = f' dependencies="{inputs}"' if self.feedthrough else ' dependencies=""'
        structure = "\n".join(f'    <Output valueReference="{vr[v.name]}"{deps}/>' for v in outs)
        initial = "\n".join(f'    <InitialUnknown valueReference="{vr[v.name]}"/>' for v in outs)
        fixed = "" if self.multiple_steps else f'\n    fixedInternalStepSize="{self.step_size!r}"'
        return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="3.0"
  modelName={quoteattr(self.model_name)}
  instantiationToken="{self.guid}"
  description={quoteattr(self.description)}
  generationTool="flexbeam {__version__}"
  variableNamingConvention="flat">
  <CoSimulation
    modelIdentifier={quoteattr(self.identifier)}
    needsExecutionTool="false"
    canBeInstantiatedOnlyOncePerProcess="false"
    canGetAndSetFMUState="false"
    canSerializeFMUState="false"
    providesDirectionalDerivatives="false"
    providesAdjointDerivatives="false"
    providesPerElementDependencies="false"
    maxOutputDerivativeOrder="0"
    providesIntermediateUpdate="false"
    mightReturnEarlyFromDoStep="false"
    canReturnEarlyAfterIntermediateUpdate="false"
    canHandleVariableCommunicationStepSize="{str(self.multiple_steps).lower()}"{fixed}
    hasEventMode="false"
    providesEvaluateDiscreteStates="false"/>
{self._shared_elements()}  <ModelVariables>
{chr(10).join(rows)}
  </ModelVariables>
  <ModelStructure>
{structure}
{initial}
  </ModelStructure>
</fmiModelDescription>
"""

    def build_description(self) -> str:
        """FMI 3.0's ``sources/buildDescription.xml``: the C99 files that build the binary."""
        files = "\n".join(f"        <SourceFile name={quoteattr(f)}/>" for f in self.sources)
        return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiBuildDescription fmiVersion="3.0">
  <BuildConfiguration modelIdentifier={quoteattr(self.identifier)}>
    <SourceFileSet language="C99">
{files}
    </SourceFileSet>
    <Library name="m"/>
  </BuildConfiguration>
</fmiBuildDescription>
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
