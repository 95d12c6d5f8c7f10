"""Building an FMU: the sources compiled into the linux x86-64 shared library and zipped with modelDescription.xml, atomically."""

from __future__ import annotations

import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

from ..export import ExportError, runtime_source_root
from ..files import atomic_write
from .description import ModelDescription

__all__ = ["FMUError", "FMUResult", "WRAPPER_SOURCES", "FMI_HEADERS", "FMI3_SOURCES",
           "FMI3_WRAPPER", "check_output_file", "write_fmu", "compiler_command", "digest",
           "wrapper_c_files"]

#: The FMI wrapper's files (runtime/fmu/), common to both FMUs.
WRAPPER_SOURCES = ("fmu/fmu_common.h", "fmu/fmu_common.c")
#: The FMI 2.0 headers (Modelica Association, 2-clause BSD licence, in their text).
FMI_HEADERS = ("fmu/fmi2Functions.h", "fmu/fmi2FunctionTypes.h", "fmu/fmi2TypesPlatform.h")
#: The FMI 3.0 adapter (onto the FMI 2.0 functions of the same wrapper).
FMI3_WRAPPER = "fmu/fmu_fmi3.c"
#: What an FMI 3.0 FMU adds: the adapter and the FMI 3.0 headers (Modelica Association,
#: 2-clause BSD licence, in their text; copied from FMPy's c-code/).
FMI3_SOURCES = (FMI3_WRAPPER, "fmu/fmi3Functions.h", "fmu/fmi3FunctionTypes.h",
                "fmu/fmi3PlatformTypes.h")
#: The binaries' folder of each FMI version (linux, x86-64).
_BINARIES = {2: "binaries/linux64", 3: "binaries/x86_64-linux"}
#: The compiler's flags: C99, position-independent, the FMI functions visible.
_CFLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-Wall", "-Wextra", "-pedantic",
           "-Wl,--no-undefined")


class FMUError(ValueError):
    """An FMU cannot be built: the message names the item, its value and the violated
    condition."""


@dataclass(frozen=True)
class FMUResult:
    """What :func:`write_fmu` wrote.

    Attributes
    ----------
    path : Path
        The ``.fmu`` file.
    guid : str
    identifier : str
        The model identifier (the shared library's name).
    files : tuple of str
        The members of the archive.
    step_size : float
        The communication step (s).
    config_sha256 : str
    regions : int
        Regions of the explicit law baked in (0 for the plant).
    """

    path: Path
    guid: str
    identifier: str
    files: tuple
    step_size: float
    config_sha256: str
    regions: int = 0


def digest(generated: dict) -> str:
    """sha256 of generated files (name -> text), in name order: what an FMU's GUID is
    derived from."""
    h = hashlib.sha256()
    for name in sorted(generated):
        h.update(name.encode() + b"\0" + generated[name].encode("utf-8") + b"\0")
    return h.hexdigest()


def check_output_file(out: str | Path) -> Path:
    """Check, before any computation, that ``out`` can be written: its folder exists and is
    writable and ``out`` is not a folder.

    Raises
    ------
    FMUError
    """
    out = Path(out)
    if out.suffix != ".fmu":
        raise FMUError(f"--out = {str(out)!r}: must end in .fmu")
    if out.is_dir():
        raise FMUError(f"--out = {str(out)!r}: is a folder, not a file")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise FMUError(f"--out = {str(out)!r}: its folder {str(parent)!r} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise FMUError(f"--out = {str(out)!r}: its folder {str(parent)!r} is not writable")
    return out


def compiler_command() -> list[str]:
    """The C compiler: ``$CC``, else ``cc``.

    Raises
    ------
    FMUError
        If none is found, or the platform is not linux64.
    """
    if not (sys.platform.startswith("linux") and platform.machine() in ("x86_64", "AMD64")):
        raise FMUError(f"platform {sys.platform}/{platform.machine()}: the FMU's binary is built "
                       "for linux64 only (its sources/ rebuild elsewhere)")
    cc = os.environ.get("CC", "cc").split()
    if not cc or shutil.which(cc[0]) is None:
        raise FMUError(f"CC = {' '.join(cc)!r}: no C compiler found (the FMU's shared "
                       "library is compiled from its sources)")
    return cc


def wrapper_c_files(model_c: str, fmi_version: int) -> tuple:
    """The wrapper's C files of an FMU: ``fmu_common.c``, the model's (``model_c``) and, for
    FMI 3.0, the adapter ``fmu_fmi3.c``."""
    return ("fmu_common.c", model_c) + ((Path(FMI3_WRAPPER).name,) if fmi_version == 3 else ())


def write_fmu(out: Path, md: ModelDescription, generated: dict, runtime_files: tuple,
              *, config_sha256: str, regions: int = 0) -> FMUResult:
    r"""Compile ``md``'s shared library and write the ``.fmu`` (a zip) atomically.

    The archive holds ``modelDescription.xml``, the binary (``binaries/linux64/<identifier>.so``
    for FMI 2.0, ``binaries/x86_64-linux/`` for FMI 3.0) and ``sources/`` (every C file and
    header, flat, with a ``build.sh``; FMI 3.0 adds ``buildDescription.xml``), so that a user
    can rebuild the binary for another platform.

    Parameters
    ----------
    out : Path
        The ``.fmu`` to write (checked by :func:`check_output_file`).
    md : ModelDescription
    generated : dict of str to str
        Generated C files: name -> text (the design's data; ``flexbeam_fmu_model.h`` is added).
    runtime_files : tuple of str
        Files of the runtime's source root to add (``runtime/`` relative paths).

    Raises
    ------
    FMUError
        No compiler, or a compilation that fails (its output in the message).
    """
    root = runtime_source_root()
    cc = compiler_command()
    files = dict(generated)
    files["flexbeam_fmu_model.h"] = md.header()
    extra = FMI3_SOURCES if md.fmi_version == 3 else ()
    for rel in runtime_files + WRAPPER_SOURCES + FMI_HEADERS + extra:
        path = root / rel
        if not path.is_file():
            raise ExportError(f"{path}: a source of the FMU is missing; reinstall the package")
        files[Path(rel).name] = path.read_text(encoding="utf-8")
    c_files = tuple(sorted(n for n in files if n.endswith(".c")))
    if set(c_files) != set(md.sources):
        raise FMUError(f"the model description lists {sorted(md.sources)}, the sources are "
                       f"{list(c_files)}")
    build = (f"#!/bin/sh\n# rebuild {md.identifier}'s shared library on this platform\n"
             f"${{CC:-cc}} {' '.join(_CFLAGS)} -o {md.identifier}.so {' '.join(c_files)} -lm\n")
    files["build.sh"] = build
    with tempfile.TemporaryDirectory(prefix="flexbeam-fmu-") as tmp:
        src = Path(tmp) / "sources"
        src.mkdir()
        for name, text in files.items():
            (src / name).write_text(text, encoding="utf-8")
        lib = Path(tmp) / f"{md.identifier}.so"
        cmd = cc + list(_CFLAGS) + ["-o", str(lib)] + [str(src / f) for f in c_files] + ["-lm"]
        try:
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        except (OSError, subprocess.SubprocessError) as exc:
            raise FMUError(f"CC = {cc[0]!r}: cannot run ({exc})") from None
        if r.returncode != 0:
            raise FMUError(f"the FMU's sources do not compile ({' '.join(cc)}):\n"
                           + (r.stderr or r.stdout)[-4000:])
        members = {"modelDescription.xml": md.xml().encode("utf-8"),
                   f"{_BINARIES[md.fmi_version]}/{md.identifier}.so": lib.read_bytes()}
        members.update({f"sources/{name}": text.encode("utf-8")
                        for name, text in sorted(files.items())})
        if md.fmi_version == 3:
            members["sources/buildDescription.xml"] = md.build_description().encode("utf-8")
    with atomic_write(out, "wb") as fh:
        with zipfile.ZipFile(fh, "w", zipfile.ZIP_DEFLATED) as z:
            for name, data in members.items():
                info = zipfile.ZipInfo(name, date_time=(2020, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = (0o755 if name.endswith((".so", ".sh")) else 0o644) << 16
                z.writestr(info, data)
    return FMUResult(path=out, guid=md.guid, identifier=md.identifier, files=tuple(members),
                     step_size=md.step_size, config_sha256=config_sha256, regions=regions)
