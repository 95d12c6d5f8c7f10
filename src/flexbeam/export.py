"""Export a designed controller as a self-contained C99 folder: static const data, the sources, an example."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import __version__, runtime
from .config import Config
from .files import check_writable_folder

__all__ = ["ExportError", "ExportResult", "GeneratedSources", "export_controller",
           "generate_sources", "runtime_source_root",
           "CONTROLLER_SOURCES", "PLANT_SOURCES", "MAX_CONSTRAINTS", "MAX_PLAN"]

#: The controller's files (flexbeam.h): what runs on a target.
CONTROLLER_SOURCES = ("include/flexbeam.h", "src/propagate.c", "src/inner.c", "src/locate.c",
                      "src/controller.c", "src/status.c")
#: The simulator's files (flexbeam_sim.h) that the example needs for its plant.
PLANT_SOURCES = ("include/flexbeam_sim.h", "src/sim.c")
#: The example and the build files, copied as they are.
_TEMPLATES = ("export/example.c", "export/flexbeam_rt.c", "export/Makefile",
              "export/CMakeLists.txt")
#: ``FLEXBEAM_MAX_CONSTRAINTS`` of flexbeam.h (the binding's copy).
MAX_CONSTRAINTS = runtime.MAX_CONSTRAINTS
#: ``FLEXBEAM_MAX_PLAN`` of flexbeam.h (the binding's copy).
MAX_PLAN = runtime.MAX_PLAN
#: Containment tolerance of the point location in float (rows have unit norm): float
#: rounding of theta and of the rows is about 1e-7 relative.
FLOAT_PWA_TOLERANCE = 1e-6
#: Largest index a C int holds in the generated arrays.
_INT_MAX = 2**31 - 1


class ExportError(ValueError):
    """The controller cannot be exported: the message names the item, its value and the
    violated condition."""


@dataclass(frozen=True)
class ExportResult:
    """What :func:`export_controller` wrote.

    Attributes
    ----------
    folder : Path
    files : tuple of str
        Names of the files in ``folder``.
    config_sha256 : str
        Digest of the configuration file's bytes.
    commit : str
        Git commit of the flexbeam sources that wrote it (or ``"unknown"``).
    regions : int
        Regions of the explicit law (0 without a law).
    data_bytes : int
        Bytes of the controller's ``static const`` arrays (8 per double, 4 per int).
    estimated : bool
        Whether the inner law runs on the Kalman filter's estimate.
    precision : str
        ``"double"`` or ``"float"``.
    """

    folder: Path
    files: tuple
    config_sha256: str
    commit: str
    regions: int
    data_bytes: int
    estimated: bool
    precision: str = "double"


def runtime_source_root() -> Path:
    """The C runtime's sources: installed with the package (``flexbeam/csrc``) or, in a
    source checkout, ``runtime/``.

    Raises
    ------
    ExportError
        If neither holds the controller's sources.
    """
    here = Path(__file__).resolve().parent
    for root in (here / "csrc", here.parents[1] / "runtime"):
        if all((root / f).is_file() for f in CONTROLLER_SOURCES + PLANT_SOURCES + _TEMPLATES):
            return root
    raise ExportError(f"the C runtime's sources are not installed (looked in {here / 'csrc'} "
                      "and the source checkout); reinstall the package: pip install .")


def _commit() -> str:
    here = Path(__file__).resolve().parent
    try:
        r = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True,
                           text=True, timeout=10)
        if r.returncode != 0:
            return "unknown (not run from a git checkout)"
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--", "."],
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return r.stdout.strip() + (" (with uncommitted changes)" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown (git not available)"


def _config_digest(cfg: Config) -> str:
    try:
        return hashlib.sha256(Path(cfg.source).read_bytes()).hexdigest()
    except OSError:
        return "n/a (the configuration was not read from a file)"


# ------------------------------------------------------------------------------ C text
def _c_double(v: float, name: str) -> str:
    v = float(v)
    if np.isnan(v):
        raise ExportError(f"{name}: holds NaN: the design cannot be exported")
    if np.isinf(v):
        return "INFINITY" if v > 0 else "-INFINITY"
    return repr(v)          # the shortest decimal that reads back as the same double


def _c_int(v, name: str) -> str:
    v = int(v)
    if not -_INT_MAX - 1 <= v <= _INT_MAX:
        raise ExportError(f"{name}: value {v} does not fit a C int")
    return str(v)


class _Data:
    """The ``static const`` arrays of one generated file, with their byte count; ``real``
    arrays are ``flexbeam_real`` (double, or float values rounded to nearest for
    ``precision="float"``)."""

    def __init__(self, prefix: str, precision: str = "double"):
        self.prefix = prefix
        self.precision = precision
        self.lines: list[str] = []
        self.bytes = 0

    def real(self, v, name: str) -> str:
        """A ``flexbeam_real`` literal: the double, or the float nearest to it."""
        if self.precision == "float" and np.isfinite(v):
            with np.errstate(over="raise"):
                try:
                    v = float(np.float32(v))
                except FloatingPointError:
                    raise ExportError(f"{name}: {v!r} exceeds the float range") from None
        return _c_double(v, name)

    def array(self, name: str, values, kind: str = "real") -> str:
        """Emit ``static const kind prefix_name[len]`` (a length-0 array gets one unused 0,
        C has no empty arrays) and return its name."""
        vals = np.asarray(values).ravel()
        cname = f"{self.prefix}_{name}"
        fmt = self.real if kind == "real" else _c_int
        items = [fmt(v, name) for v in vals] or ["0"]
        size = 4 if kind == "int" or self.precision == "float" else 8
        self.bytes += size * len(vals)
        rows = [", ".join(items[i:i + 4]) for i in range(0, len(items), 4)]
        body = ",\n    ".join(rows)
        ctype = "flexbeam_real" if kind == "real" else kind
        self.lines.append(f"static const {ctype} {cname}[{len(items)}] = {{\n    {body}\n}};")
        return cname


def _youla_fields(d, est) -> list:
    """The Youla filter's fields of ``flexbeam_estimator_params`` (none: ``QD = 0``)."""
    q = getattr(est, "youla", None)
    if q is None:
        return [("nq", "0"), ("QA", "0"), ("QB", "0"), ("QC", "0"), ("QD", "0"),
                ("nq_blocks", "0"), ("QA_blocks", "0"), ("QA_bands", "0")]
    blocks = runtime.youla_blocks(q.A)
    bands = runtime.youla_bands(q.A, q.B, blocks)
    return [("nq", str(q.n)), ("QA", d.array("youla_A", q.A)), ("QB", d.array("youla_B", q.B)),
            ("QC", d.array("youla_C", q.C)), ("QD", d.array("youla_D", q.D)),
            ("nq_blocks", str(len(blocks) - 1)),
            ("QA_blocks", d.array("youla_blocks", blocks, kind="int")),
            ("QA_bands", "0" if bands is None else d.array("youla_bands", bands))]


def _struct(ctype: str, name: str, fields: list[tuple[str, str]], static: bool = True) -> str:
    body = ",\n".join(f"    .{k} = {v}" for k, v in fields)
    return f"{'static ' if static else ''}const {ctype} {name} = {{\n{body}\n}};"


def _banner(filename: str, what: str, provenance: list[str]) -> str:
    lines = [f"/* {filename} - {what}; generated by `flexbeam export`, do not edit.", " *"]
    lines += [f" * {p}" for p in provenance]
    return "\n".join(lines) + "\n */\n"


# ------------------------------------------------------------------------------ export
def _check_size(name: str, value: int, limit: int, what: str) -> None:
    if not 1 <= value <= limit:
        raise ExportError(f"{name} = {value}: must be in 1..{limit} ({what}, a compile-time "
                          "limit of the C runtime)")


def export_controller(cfg: Config, out: str | Path, *, law=None, law_source: str | None = None,
                      precision: str = "double", force: bool = False) -> ExportResult:
    r"""Write the controller of ``cfg`` as a folder that builds on its own.

    The folder holds ``flexbeam_controller_data.{h,c}`` (the design as exact-size
    ``static const`` arrays: the inner law :math:`K, P, Q, PB`, :math:`c_1, c_2, \varepsilon`,
    :math:`\gamma, \bar d`, the Kalman filter when the design uses it, the reference model's
    ZOH pairs at :math:`1/f_s` and at :math:`T`, the set X' with its rows :math:`H`, the
    budget, and the explicit law's regions, gains and search tree), the controller's sources
    (``flexbeam.h``), ``flexbeam_plant_data.{h,c}`` with the simulator's truth plant and
    sensors and its sources (``flexbeam_sim.h``, for the example only), ``example.c`` (the
    two-rate loop against the plant, a CSV log), ``CMakeLists.txt``, a plain ``Makefile``
    and a ``README.md`` with the call sequence.

    The folder is built beside ``out`` and renamed into place at the end: an error leaves
    nothing half-written.

    Parameters
    ----------
    cfg : Config
    out : path
        The folder to create (absent or empty; with ``force``, replaced).
    law : ExplicitLaw, optional
        The explicit law of the outer loop; it must have been built for ``cfg``
        (:func:`~flexbeam.outer.explicit.check_law_matches`) on the grid :math:`T_s = T`.
        Without a law the outer step is left to the caller (``flexbeam_controller_hold``;
        the example then holds the reference at rest at the target).
    law_source : str, optional
        Where the law came from (its file), for the provenance comment.
    precision : {"double", "float"}
        The controller's real type: ``float`` rounds the design to single precision and
        builds the controller with ``-DFLEXBEAM_FLOAT`` (for a single-precision FPU); the
        plant of the example stays double.
    force : bool
        Replace a non-empty ``out``.

    Raises
    ------
    ExportError
        A bad ``out``, a design beyond the C runtime's compile-time limits, or a law on
        another grid.
    LawFileError
        A law built for another design.
    DesignError
        A configuration whose controller cannot be designed.
    """
    if precision not in ("double", "float"):
        raise ExportError(f"--float = {precision!r}: must be 'double' or 'float'")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ExportError(f"--out = {str(out)!r}: is a file, not a folder")
    try:
        full = out.is_dir() and any(out.iterdir())
    except OSError as exc:
        raise ExportError(f"--out = {str(out)!r}: cannot be read ({exc.strerror})") from None
    if full and not force:
        raise ExportError(f"--out = {str(out)!r}: exists and is not empty (use --force to "
                          "replace it)")
    try:
        check_writable_folder(out.parent if str(out.parent) else Path("."), "--out")
    except ValueError as exc:
        raise ExportError(str(exc)) from None
    root = runtime_source_root()
    gen = generate_sources(cfg, law=law, law_source=law_source, precision=precision)
    files = dict(gen.files)
    files["README.md"] = _readme(gen.provenance, gen.estimated, law is not None,
                                 gen.steps_per_period, gen.dt, gen.data_bytes)

    # -------------------------------------------------------------------- write
    parent = out.parent if str(out.parent) else Path(".")
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=parent))
    try:
        for name, text in files.items():
            (tmp / name).write_text(text, encoding="utf-8")
        for rel in CONTROLLER_SOURCES + PLANT_SOURCES + _TEMPLATES:
            shutil.copyfile(root / rel, tmp / Path(rel).name)
        if precision == "float":
            _set_line(tmp / "Makefile", "FLEXBEAM_DEFINES =", "FLEXBEAM_DEFINES = -DFLEXBEAM_FLOAT")
            _set_line(tmp / "CMakeLists.txt", "set(FLEXBEAM_FLOAT OFF)", "set(FLEXBEAM_FLOAT ON)")
        os.chmod(tmp, 0o755)
        names = tuple(sorted(p.name for p in tmp.iterdir()))
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=parent))
            os.rmdir(old)
            os.rename(out, old)
            os.rename(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return ExportResult(folder=out, files=names, config_sha256=gen.config_sha256,
                        commit=gen.commit, regions=gen.regions, data_bytes=gen.data_bytes,
                        estimated=gen.estimated, precision=precision)


@dataclass(frozen=True)
class GeneratedSources:
    """The generated C files of a design (:func:`generate_sources`).

    Attributes
    ----------
    files : dict of str to str
        ``flexbeam_controller_data.{h,c}`` and ``flexbeam_plant_data.{h,c}``: name -> text.
    provenance : tuple of str
        The lines of the files' provenance comment.
    config_sha256, commit : str
    regions : int
        Regions of the explicit law (0 without a law).
    data_bytes : int
        Bytes of the controller's ``static const`` arrays.
    estimated : bool
        Whether the inner law runs on the Kalman filter's estimate.
    dt : float
        Inner sample period (s).
    steps_per_period : int
        Inner samples per outer period :math:`T`.
    """

    files: dict
    provenance: tuple
    config_sha256: str
    commit: str
    regions: int
    data_bytes: int
    estimated: bool
    dt: float
    steps_per_period: int


def generate_sources(cfg: Config, *, law=None, law_source: str | None = None,
                     precision: str = "double") -> GeneratedSources:
    """The generated data files of :func:`export_controller` (the controller's
    ``static const`` design, the simulator's truth plant), as texts: the one generator of
    the C data, for the exported folder and the FMUs (:mod:`flexbeam.fmu`).

    Raises
    ------
    ExportError, LawFileError, DesignError
        As :func:`export_controller`.
    """
    if precision not in ("double", "float"):
        raise ExportError(f"--float = {precision!r}: must be 'double' or 'float'")
    from .controller_data import controller_data, tail_arrays
    from .inner.design import design_inner
    from .outer.explicit import BASE_INDEX, check_law_matches
    from .outer.setup import planner_for
    from .simulation.closed_loop import fast_loop_setup
    from .simulation.disturbance import Disturbance

    design = design_inner(cfg)
    T = cfg.outer.period
    planner, _ = planner_for(cfg, design=design, sample_period=T)
    grid = planner.grid
    if law is not None:
        check_law_matches(law, planner, source=law_source or "law")
        if abs(law.sample_period - T) > 1e-12:
            raise ExportError(f"the law's grid {law.sample_period!r} s must equal the outer "
                              f"period [outer] period = {T!r} s")
    _, kw = fast_loop_setup(cfg, design, Disturbance("none"))
    data = controller_data(design, planner, Ad_ref=kw["Ad_ref"], Bd_ref=kw["Bd_ref"],
                           dt=kw["dt"], law=law)
    ip = data.inner
    est = data.estimator
    n = ip.n
    dt = kw["dt"]
    steps = int(round(T / dt))
    _check_size("controller states", n, runtime.MAX_STATES, "FLEXBEAM_MAX_STATES")
    _check_size("truth states", len(kw["x0"]), runtime.MAX_STATES, "FLEXBEAM_MAX_STATES")
    if est is not None:
        _check_size("estimator states", est.n, runtime.MAX_STATES, "FLEXBEAM_MAX_STATES")
    _check_size("constrained outputs", grid.H.shape[0], MAX_CONSTRAINTS,
                "FLEXBEAM_MAX_CONSTRAINTS")
    tails = data.tails
    if law is not None:
        longest = max((len(t) for t in tails), default=0)
        if longest > MAX_PLAN:
            raise ExportError(f"the law's longest plan tail has {longest} inputs: must be at "
                              f"most {MAX_PLAN} (FLEXBEAM_MAX_PLAN, a compile-time limit)")
    if law is not None and law.parameters != n:
        raise ExportError(f"the law has {law.parameters} parameters: must equal the "
                          f"controller's {n} states")
    if abs(steps * dt - T) > 1e-9 * T:
        raise ExportError(f"[outer] period = {T!r}: must be a whole number of inner samples "
                          f"(1/{1 / dt:g} s)")

    digest = _config_digest(cfg)
    commit = _commit()
    regions = 0 if law is None else len(law.regions)
    provenance = [
        f"config: {cfg.source} (sha256 {digest})",
        f"design: {n} controller states, inner rate {1 / dt:g} Hz, "
        + (f"Kalman filter ({est.n} states)" if est is not None else "measured state")
        + f", switching {ip.switching}, integrator {'on' if ip.integrator else 'off'}, "
        f"c1 = {ip.c1:.6g}, c2 = {ip.c2:.6g}",
        f"precision: {precision} (flexbeam_real)",
        f"outer loop: T = {T:g} s ({steps} inner samples), budget |u_r| <= {grid.budget:.6g} V",
        ("explicit law: none (the caller sets each period)" if law is None else
         f"explicit law: {law_source or 'in memory'} (content sha256 "
         f"{law.meta.get('content_sha256', 'not saved')}), {regions} regions"),
        f"written by flexbeam {__version__}, commit {commit}",
    ]

    # ------------------------------------------------------------ controller data
    d = _Data("fbd", precision)
    rf = d.real
    inner_fields = [
        ("n", str(n)), ("integrator", "1" if ip.integrator else "0"),
        ("K", d.array("K", ip.K)), ("P", d.array("P", ip.P)), ("Q", d.array("Q", ip.Q)),
        ("PB", d.array("PB", ip.PB))]
    inner_fields += [(k, rf(getattr(ip, k), k)) for k in (
        "c1", "c2", "c_relax", "epsilon", "sigma_disturbance", "integrator_bound",
        "integrator_gain", "dt", "input_limit")]
    inner_fields += [("step_row", d.array("step_row", np.zeros(n) if ip.step_row is None
                                          else ip.step_row)),
                     ("switching", str(runtime.SWITCHING[ip.switching]))]
    structs = [_struct("flexbeam_inner_params", "fbd_inner", inner_fields)]
    if est is not None:
        structs.append(_struct("flexbeam_estimator_params", "fbd_estimator", [
            ("n", str(est.n)), ("n_ref", str(len(est.ref_index))),
            ("ref_index", d.array("ref_index", est.ref_index, "int")),
            ("disturbance_index", str(int(est.disturbance_index))),
            ("A", d.array("est_A", est.A)), ("B", d.array("est_B", est.B)),
            ("C", d.array("est_C", est.C)), ("L", d.array("est_L", est.L)),
            ("K_modes", d.array("est_K_modes", est.K_modes)),
            ("modes_limit", rf(est.modes_limit, "modes_limit")),
            ("input_limit", rf(est.input_limit, "input_limit")),
            ("delay", str(int(est.delay)))] + _youla_fields(d, est)))
    if law is not None:
        f = law.flat()
        ints = ("row_start", "horizon", "node_dim", "node_left", "node_right", "leaf_items")
        dbls = ("A_rows", "b", "gain", "offset", "lower", "upper", "node_split", "base_lo",
                "base_hi", "travel_lo", "travel_hi", "node_normal")
        names = {k: d.array("law_" + k, f[k], "int" if k in ints else "real")
                 for k in ints + dbls}
        structs.append(_struct("flexbeam_pwa", "fbd_law", [
            ("n_params", str(law.parameters)), ("n_regions", _c_int(regions, "regions"))]
            + [(k, names[k]) for k in ints + dbls]
            + [("base_lower", rf(f["base_limits"][0], "base_lower")),
               ("base_upper", rf(f["base_limits"][1], "base_upper")),
               ("base_index", str(int(f.get("base_index", BASE_INDEX)))),
               ("tolerance", rf(runtime.PWA_TOLERANCE if precision == "double"
                                  else FLOAT_PWA_TOLERANCE, "tolerance")),
               ("n_rows", _c_int(len(f["b"]), "rows")),
               ("n_nodes", _c_int(len(f["node_dim"]), "nodes")),
               ("n_leaf_items", _c_int(len(f["leaf_items"]), "leaf items")),
               ("input_bound", rf(f["budget"][0], "budget")),
               ("base_start", d.array("law_base_start", f["base_start"], "int")),
               ("base_rows", d.array("law_base_rows", f["base_rows"])),
               ("n_base_rows", _c_int(len(f["base_rows"]), "base rows"))]))
    structs.append(_struct("flexbeam_controller", "flexbeam_data_controller", [
        ("inner", "&fbd_inner"), ("estimator", "&fbd_estimator" if est is not None else "0"),
        ("law", "&fbd_law" if law is not None else "0"), ("n_ref", str(n)),
        ("Ad_ref", d.array("Ad_ref", data.Ad_ref)), ("Bd_ref", d.array("Bd_ref", data.Bd_ref)),
        ("Ad_period", d.array("Ad_period", data.Ad_period)),
        ("Bd_period", d.array("Bd_period", data.Bd_period)),
        ("steps_per_period", str(steps)), ("base_index", str(data.base_index)),
        ("velocity_index", str(data.velocity_index)), ("n_constraints", str(data.H.shape[0])),
        ("H", d.array("H", data.H)), ("ref_lower", d.array("ref_lower", data.ref_lower)),
        ("ref_upper", d.array("ref_upper", data.ref_upper)),
        ("budget", rf(data.budget, "budget"))] + _tail_fields(d, tail_arrays(tails, n)),
        static=False))
    data_h = _banner("flexbeam_controller_data.h", "the designed controller", provenance) + f"""\
#ifndef FLEXBEAM_CONTROLLER_DATA_H
#define FLEXBEAM_CONTROLLER_DATA_H

#include "flexbeam.h"

{"#ifndef" if precision == "float" else "#ifdef"} FLEXBEAM_FLOAT
#error "flexbeam_controller_data: generated for {precision}: compile {"with" if precision == "float" else "without"} -DFLEXBEAM_FLOAT"
#endif
#if FLEXBEAM_LAYOUT_VERSION != {runtime.LAYOUT_VERSION}
#error "flexbeam_controller_data: generated for layout {runtime.LAYOUT_VERSION}; use the flexbeam.h exported with it"
#endif

/** Controller (reference-model) states. */
#define FLEXBEAM_DATA_N_REF {n}
/** Inner sample period (s) and inner samples per outer period T. */
#define FLEXBEAM_DATA_DT {d.real(dt, 'dt')}
#define FLEXBEAM_DATA_STEPS_PER_PERIOD {steps}
/** 1: the inner step reads y = (w, p_b) (Kalman filter); 0: the controller state. */
#define FLEXBEAM_DATA_ESTIMATED {1 if est is not None else 0}
/** 1: the outer step takes u_r from the explicit law ({regions} regions). */
#define FLEXBEAM_DATA_HAS_LAW {1 if law is not None else 0}

/** The controller; check it once with flexbeam_controller_check(). */
extern const flexbeam_controller flexbeam_data_controller;

#endif
"""
    data_c = (_banner("flexbeam_controller_data.c", "the designed controller", provenance)
              + '#include <math.h>\n\n#include "flexbeam_controller_data.h"\n\n'
              + "\n\n".join(d.lines + structs) + "\n")

    # ------------------------------------------------------------------- plant data
    plant_fields = [("n_truth", str(len(kw["x0"]))), ("n_ref", str(n))]
    for k in ("Ad", "Bd", "tip_row", "Ad_ref", "Bd_ref"):
        vals = [_c_double(v, k) for v in np.ravel(kw[k])]
        plant_fields.append((k, "{" + ", ".join(vals) + "}"))
    plant_fields += [(k, _c_double(kw[k], k)) for k in (
        "phi1_tip", "quantum", "coulomb", "stick_velocity", "input_limit", "dt", "adversarial")]
    plant_fields.append(("exact_velocity", "1" if kw["exact_velocity"] else "0"))
    plant_fields.append(("delay", str(int(kw.get("delay", 0)))))
    plant_prov = [f"config: {cfg.source} (sha256 {digest})",
                  f"truth plant: {len(kw['x0'])} states ([simulation] truth_modes), sensor "
                  f"quantum {kw['quantum']:g} m, Coulomb friction {kw['coulomb']:.6g} V",
                  f"written by flexbeam {__version__}, commit {commit}"]
    plant_h = _banner("flexbeam_plant_data.h", "the simulator's truth plant (example only)",
                      plant_prov) + """\
#ifndef FLEXBEAM_PLANT_DATA_H
#define FLEXBEAM_PLANT_DATA_H

#include "flexbeam_sim.h"

/** The truth plant, its sensors and friction (flexbeam_sim.h). */
extern const flexbeam_sim_params flexbeam_data_plant;

#endif
"""
    plant_c = (_banner("flexbeam_plant_data.c", "the simulator's truth plant (example only)",
                       plant_prov) + '#include "flexbeam_plant_data.h"\n\n'
               + _struct("flexbeam_sim_params", "flexbeam_data_plant", plant_fields,
                         static=False) + "\n")
    files = {"flexbeam_controller_data.h": data_h, "flexbeam_controller_data.c": data_c,
             "flexbeam_plant_data.h": plant_h, "flexbeam_plant_data.c": plant_c}
    return GeneratedSources(files=files, provenance=tuple(provenance), config_sha256=digest,
                            commit=commit, regions=regions, data_bytes=d.bytes,
                            estimated=est is not None, dt=dt, steps_per_period=steps)


def _set_line(path: Path, old: str, new: str) -> None:
    """Replace the template line ``old`` (which must be there) by ``new``."""
    text = path.read_text()
    if old + "\n" not in text:
        raise ExportError(f"{path.name}: the template lacks the line {old!r}")
    path.write_text(text.replace(old + "\n", new + "\n", 1))


def _tail_fields(d: _Data, arrays) -> list[tuple[str, str]]:
    """The plan tails (:func:`~flexbeam.controller_data.tail_arrays`) as the controller's
    ``tail_start``, ``tail_gain``, ``tail_offset`` (none without a law)."""
    start, gain, offset = arrays
    if start is None:
        return [("tail_start", "0"), ("tail_gain", "0"), ("tail_offset", "0")]
    return [("tail_start", d.array("tail_start", start, "int")),
            ("tail_gain", d.array("tail_gain", gain)),
            ("tail_offset", d.array("tail_offset", offset))]


def _readme(provenance, estimated: bool, has_law: bool, steps: int, dt: float,
            data_bytes: int) -> str:
    meas = ("y = (w, p_b): the tip deflection and the base position (FLEXBEAM_ESTIMATOR_OUTPUTS "
            "values; the Kalman filter estimates the rest)" if estimated else
            "the measured controller state (q1 = w/phi1(L), its rate, p_b, p_b')")
    outer = ("flexbeam_controller_outer_step(c, &s, target, &oo);  /* explicit law; fallback "
             "flagged */" if has_law else
             "flexbeam_controller_hold(c, &s, x_period, u_r);      /* no law exported: your "
             "planner */")
    prov = "\n".join(f"- {p}" for p in provenance)
    return f"""# Exported flexbeam controller

{prov}

Controller data: {data_bytes} bytes of `static const` arrays. The controller (`flexbeam.h`,
`propagate.c inner.c locate.c controller.c status.c`, `flexbeam_controller_data.c`) allocates
nothing, does no I/O, has no global mutable state and uses `fabs` only from libm. The plant
(`flexbeam_sim.h`, `sim.c`, `flexbeam_plant_data.c`) is the simulator's truth model, for the
example only.

## Build and run

    make && ./example --duration 1 --target 0.4 > log.csv
    # or: cmake -S . -B build && cmake --build build && build/example --out log.csv

`example` options: `--duration S`, `--target P` (m), `--start P` (m), `--disturbance V`
(a constant matched disturbance), `--out FILE` (default stdout). One CSV row per inner sample.

## Call sequence

```c
#include "flexbeam_controller_data.h"

const flexbeam_controller *c = &flexbeam_data_controller;
flexbeam_controller_state s;                 /* caller-owned, e.g. static */
flexbeam_inner_output io;
flexbeam_outer_output oo;

if (flexbeam_controller_check(c) != FLEXBEAM_OK) {{ /* refuse to start */ }}
flexbeam_controller_init(c, &s, x_ref0, target);   /* x_r(0) = x_ref0, u_r = 0 on [0, T] */
for (;;) {{                                          /* every T = {steps} x {dt:g} s */
    for (k = 0; k < FLEXBEAM_DATA_STEPS_PER_PERIOD; ++k) {{   /* every {dt:g} s */
        status = flexbeam_controller_inner_step(c, &s, measurement, &io);
        apply(flexbeam_saturate(io.u, u_M));      /* status: flexbeam_status_message() */
    }}
    {outer}
}}
```

`measurement`: {meas}. The status of the outer step says what it did: `FLEXBEAM_OK` (the law's
region or at rest at the target), `FLEXBEAM_FALLBACK_BRAKE` (outside the law's partition: the
reference stage brakes, the next grid point inside X') or `FLEXBEAM_FALLBACK_HOLD` (u_r = 0),
each with the law's reason (`FLEXBEAM_OUTSIDE_PARTITION`, ...). The fallback is not certified
between grid points: see docs/paper-notes.md of flexbeam.
"""
