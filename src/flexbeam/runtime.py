"""The one binding to the C99 runtime library (ctypes); the shared layouts are checked at load."""

from __future__ import annotations

import ctypes
import os
import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from .status import Status

__all__ = ["RuntimeError_", "load_library", "LAYOUT_VERSION", "MAX_STATES", "saturate",
           "propagate", "as_c_double_array", "InnerParams", "InnerState", "InnerOutput",
           "inner_params", "InnerLaw", "PwaStruct", "PwaLaw", "SimParams", "SimState",
           "FastLoop", "PidLoop", "LinearLoop", "Plant", "SIM_LOG_FIELDS", "EstimatorParams",
           "EstimatorState", "estimator_params", "youla_blocks", "youla_bands",
           "EstimatedInnerLaw", "c_array", "status_message",
           "PWA_TOLERANCE", "MAX_CONSTRAINTS", "MAX_PLAN", "ControllerStruct", "ControllerState",
           "OuterOutput", "OuterStep", "Controller", "OUTER_ACTIONS"]

#: Must equal ``FLEXBEAM_LAYOUT_VERSION`` in ``runtime/include/flexbeam.h``.
LAYOUT_VERSION = 14
#: Must equal ``FLEXBEAM_MAX_STATES``.
MAX_STATES = 42
#: Must equal ``FLEXBEAM_MAX_YOULA_STATES`` (the estimator state's size checks it).
MAX_YOULA_STATES = 120
#: Inputs of the Youla filter: the two innovations, then u_r (``FLEXBEAM_YOULA_INPUTS``).
YOULA_INPUTS = 3
#: Must equal ``FLEXBEAM_MAX_CONSTRAINTS``.
MAX_CONSTRAINTS = 8
#: Must equal ``FLEXBEAM_MAX_PLAN``.
MAX_PLAN = 512

#: Containment tolerance of the explicit law's point location (rows have unit norm).
PWA_TOLERANCE = 1e-9

_STATUS_BAD_SIZE = Status.BAD_SIZE
_STATUS_NONFINITE = Status.NONFINITE_INPUT
_STATUS_BAD_LAW = Status.BAD_LAW


class InnerParams(ctypes.Structure):
    """Mirror of ``flexbeam_inner_params`` (checked against the C compiler at load).

    The matrices are pointers: :func:`inner_params` keeps the arrays they point into alive
    as the instance's ``_arrays``."""

    _fields_ = [
        ("n", ctypes.c_int),
        ("integrator", ctypes.c_int),
        ("K", ctypes.POINTER(ctypes.c_double)),
        ("P", ctypes.POINTER(ctypes.c_double)),
        ("Q", ctypes.POINTER(ctypes.c_double)),
        ("PB", ctypes.POINTER(ctypes.c_double)),
        ("c1", ctypes.c_double),
        ("c2", ctypes.c_double),
        ("c_relax", ctypes.c_double),
        ("epsilon", ctypes.c_double),
        ("sigma_disturbance", ctypes.c_double),
        ("integrator_bound", ctypes.c_double),
        ("integrator_gain", ctypes.c_double),
        ("dt", ctypes.c_double),
        ("input_limit", ctypes.c_double),
        ("step_row", ctypes.POINTER(ctypes.c_double)),
        ("switching", ctypes.c_int),
    ]

#: ``flexbeam_switching`` values by the name of ``[inner] switching``.
SWITCHING = {"paper": 0, "one_step": 1}


class InnerState(ctypes.Structure):
    """Mirror of ``flexbeam_inner_state``."""

    _fields_ = [("delta_hat", ctypes.c_double)]


class InnerOutput(ctypes.Structure):
    """Mirror of ``flexbeam_inner_output``."""

    _fields_ = [("u", ctypes.c_double), ("V", ctypes.c_double), ("sigma", ctypes.c_double),
                ("zPB", ctypes.c_double), ("Kz", ctypes.c_double)]


#: Must equal ``FLEXBEAM_ESTIMATOR_OUTPUTS``.
ESTIMATOR_OUTPUTS = 2


class EstimatorParams(ctypes.Structure):
    """Mirror of ``flexbeam_estimator_params`` (pointers into the arrays that
    :func:`estimator_params` keeps alive as ``_arrays``)."""

    _fields_ = [
        ("n", ctypes.c_int),
        ("n_ref", ctypes.c_int),
        ("ref_index", ctypes.POINTER(ctypes.c_int)),
        ("disturbance_index", ctypes.c_int),
        ("A", ctypes.POINTER(ctypes.c_double)),
        ("B", ctypes.POINTER(ctypes.c_double)),
        ("C", ctypes.POINTER(ctypes.c_double)),
        ("L", ctypes.POINTER(ctypes.c_double)),
        ("K_modes", ctypes.POINTER(ctypes.c_double)),
        ("modes_limit", ctypes.c_double),
        ("input_limit", ctypes.c_double),
        ("delay", ctypes.c_int),
        ("nq", ctypes.c_int),
        ("QA", ctypes.POINTER(ctypes.c_double)),
        ("QB", ctypes.POINTER(ctypes.c_double)),
        ("QC", ctypes.POINTER(ctypes.c_double)),
        ("QD", ctypes.POINTER(ctypes.c_double)),
        ("nq_blocks", ctypes.c_int),
        ("QA_blocks", ctypes.POINTER(ctypes.c_int)),
        ("QA_bands", ctypes.POINTER(ctypes.c_double)),
    ]


class EstimatorState(ctypes.Structure):
    """Mirror of ``flexbeam_estimator_state``."""

    _fields_ = [("x", ctypes.c_double * MAX_STATES), ("u_held", ctypes.c_double),
                ("xq", ctypes.c_double * MAX_YOULA_STATES)]


class RuntimeError_(RuntimeError):
    """The C runtime is missing, mismatched, or reported a failure."""


_ip = ctypes.POINTER(ctypes.c_int)
_M2 = ctypes.c_double * (MAX_STATES * MAX_STATES)
_M1 = ctypes.c_double * MAX_STATES

#: Values logged per fast-loop step (``FLEXBEAM_SIM_LOG``), in order.
SIM_LOG_FIELDS = ("u", "u_applied", "tip_position", "tip_deflection", "tip_deflection_rate",
                  "base_position", "base_velocity", "V", "status")


class SimParams(ctypes.Structure):
    """Mirror of ``flexbeam_sim_params``."""

    _fields_ = [("n_truth", ctypes.c_int), ("n_ref", ctypes.c_int), ("Ad", _M2), ("Bd", _M1),
                ("tip_row", _M1), ("Ad_ref", _M2), ("Bd_ref", _M1), ("phi1_tip", ctypes.c_double),
                ("quantum", ctypes.c_double), ("coulomb", ctypes.c_double),
                ("stick_velocity", ctypes.c_double), ("input_limit", ctypes.c_double),
                ("dt", ctypes.c_double), ("adversarial", ctypes.c_double),
                ("exact_velocity", ctypes.c_int), ("delay", ctypes.c_int),
                ("strain_row", _M1)]


class SimState(ctypes.Structure):
    """Mirror of ``flexbeam_sim_state``."""

    _fields_ = [("x", _M1), ("x_ref", _M1), ("last_tip", ctypes.c_double),
                ("last_base", ctypes.c_double), ("primed", ctypes.c_int), ("stuck", ctypes.c_int),
                ("u_held", ctypes.c_double)]


class PwaStruct(ctypes.Structure):
    """Mirror of ``flexbeam_pwa`` (pointers into arrays that :class:`PwaLaw` keeps alive)."""

    _fields_ = [("n_params", ctypes.c_int), ("n_regions", ctypes.c_int),
                ("row_start", ctypes.POINTER(ctypes.c_int)),
                ("A_rows", ctypes.POINTER(ctypes.c_double)), ("b", ctypes.POINTER(ctypes.c_double)),
                ("gain", ctypes.POINTER(ctypes.c_double)),
                ("offset", ctypes.POINTER(ctypes.c_double)),
                ("horizon", ctypes.POINTER(ctypes.c_int)),
                ("lower", ctypes.POINTER(ctypes.c_double)),
                ("upper", ctypes.POINTER(ctypes.c_double)),
                ("node_dim", ctypes.POINTER(ctypes.c_int)),
                ("node_split", ctypes.POINTER(ctypes.c_double)),
                ("node_left", ctypes.POINTER(ctypes.c_int)),
                ("node_right", ctypes.POINTER(ctypes.c_int)),
                ("leaf_items", ctypes.POINTER(ctypes.c_int)),
                ("base_lo", ctypes.POINTER(ctypes.c_double)),
                ("base_hi", ctypes.POINTER(ctypes.c_double)),
                ("travel_lo", ctypes.POINTER(ctypes.c_double)),
                ("travel_hi", ctypes.POINTER(ctypes.c_double)),
                ("base_lower", ctypes.c_double), ("base_upper", ctypes.c_double),
                ("base_index", ctypes.c_int),
                ("tolerance", ctypes.c_double),
                ("n_rows", ctypes.c_int), ("n_nodes", ctypes.c_int),
                ("n_leaf_items", ctypes.c_int), ("input_bound", ctypes.c_double),
                ("node_normal", ctypes.POINTER(ctypes.c_double)),
                ("base_start", ctypes.POINTER(ctypes.c_int)),
                ("base_rows", ctypes.POINTER(ctypes.c_double)),
                ("n_base_rows", ctypes.c_int)]


class ControllerStruct(ctypes.Structure):
    """Mirror of ``flexbeam_controller`` (pointers into the arrays that :class:`Controller`
    keeps alive)."""

    _fields_ = [("inner", ctypes.POINTER(InnerParams)),
                ("estimator", ctypes.POINTER(EstimatorParams)),
                ("law", ctypes.POINTER(PwaStruct)), ("n_ref", ctypes.c_int),
                ("Ad_ref", ctypes.POINTER(ctypes.c_double)),
                ("Bd_ref", ctypes.POINTER(ctypes.c_double)),
                ("Ad_period", ctypes.POINTER(ctypes.c_double)),
                ("Bd_period", ctypes.POINTER(ctypes.c_double)),
                ("steps_per_period", ctypes.c_int), ("base_index", ctypes.c_int),
                ("velocity_index", ctypes.c_int), ("n_constraints", ctypes.c_int),
                ("H", ctypes.POINTER(ctypes.c_double)),
                ("ref_lower", ctypes.POINTER(ctypes.c_double)),
                ("ref_upper", ctypes.POINTER(ctypes.c_double)), ("budget", ctypes.c_double),
                ("tail_start", ctypes.POINTER(ctypes.c_int)),
                ("tail_gain", ctypes.POINTER(ctypes.c_double)),
                ("tail_offset", ctypes.POINTER(ctypes.c_double))]


class ControllerState(ctypes.Structure):
    """Mirror of ``flexbeam_controller_state``."""

    _fields_ = [("inner", InnerState), ("estimator", EstimatorState),
                ("x_ref", ctypes.c_double * MAX_STATES),
                ("x_period", ctypes.c_double * MAX_STATES), ("u_r", ctypes.c_double),
                ("target", ctypes.c_double), ("sample", ctypes.c_int), ("region", ctypes.c_int),
                ("plan", ctypes.c_double * MAX_PLAN), ("plan_length", ctypes.c_int),
                ("plan_next", ctypes.c_int), ("plan_target", ctypes.c_double)]


class OuterOutput(ctypes.Structure):
    """Mirror of ``flexbeam_outer_output``."""

    _fields_ = [("u_r", ctypes.c_double), ("region", ctypes.c_int), ("action", ctypes.c_int),
                ("law_status", ctypes.c_int)]


#: ``flexbeam_outer_action`` values, by index: what the outer step did.
OUTER_ACTIONS = ("law", "at_rest", "brake", "hold", "tail")


def _library_name() -> str:
    if sys.platform == "darwin":
        return "libflexbeam_runtime.dylib"
    if sys.platform == "win32":
        return "flexbeam_runtime.dll"
    return "libflexbeam_runtime.so"


def _candidates():
    env = os.environ.get("FLEXBEAM_RUNTIME")
    if env:
        yield Path(env)
    here = Path(__file__).resolve().parent
    yield here / _library_name()
    yield here.parents[1] / "build" / "runtime" / _library_name()


@lru_cache(maxsize=1)
def load_library() -> ctypes.CDLL:
    """Load the runtime library and check its layout version and sizes.

    Search order: ``$FLEXBEAM_RUNTIME``, the installed package folder, ``build/runtime``.

    Raises
    ------
    RuntimeError_
        If no library is found or its layout differs from this binding's.
    """
    tried = []
    for path in _candidates():
        tried.append(str(path))
        if path.is_file():
            lib = ctypes.CDLL(str(path))
            break
    else:
        raise RuntimeError_("flexbeam C runtime not found (tried: " + ", ".join(tried)
                            + "); reinstall the package: pip install .")
    _declare(lib)
    version = lib.flexbeam_layout_info(0)
    if version != LAYOUT_VERSION:
        raise RuntimeError_(f"runtime layout version {version} != binding's {LAYOUT_VERSION}")
    if lib.flexbeam_layout_info(1) != MAX_STATES:
        raise RuntimeError_("runtime FLEXBEAM_MAX_STATES differs from the binding's")
    _check_structs(lib)
    return lib


_dp = ctypes.POINTER(ctypes.c_double)


def _declare(lib: ctypes.CDLL) -> None:
    lib.flexbeam_layout_info.argtypes = [ctypes.c_int]
    lib.flexbeam_layout_info.restype = ctypes.c_long
    lib.flexbeam_layout_field.argtypes = [ctypes.c_int, ctypes.POINTER(ctypes.c_long)]
    lib.flexbeam_layout_field.restype = ctypes.c_char_p
    lib.flexbeam_saturate.argtypes = [ctypes.c_double, ctypes.c_double]
    lib.flexbeam_saturate.restype = ctypes.c_double
    lib.flexbeam_propagate.argtypes = [ctypes.c_int, _dp, _dp, ctypes.c_double, _dp]
    lib.flexbeam_propagate.restype = ctypes.c_int
    lib.flexbeam_inner_step.argtypes = [ctypes.POINTER(InnerParams), ctypes.POINTER(InnerState),
                                        _dp, _dp, ctypes.c_double, ctypes.POINTER(InnerOutput)]
    lib.flexbeam_inner_step.restype = ctypes.c_int
    lib.flexbeam_status_message.argtypes = [ctypes.c_int]
    lib.flexbeam_status_message.restype = ctypes.c_char_p
    lib.flexbeam_pwa_check.argtypes = [ctypes.POINTER(PwaStruct)]
    lib.flexbeam_pwa_check.restype = ctypes.c_int
    lib.flexbeam_pwa_evaluate.argtypes = [ctypes.POINTER(PwaStruct), _dp, _dp, _ip]
    lib.flexbeam_pwa_evaluate.restype = ctypes.c_int
    lib.flexbeam_pwa_reference_input.argtypes = [ctypes.POINTER(PwaStruct), _dp, ctypes.c_double,
                                                 _dp, _ip]
    lib.flexbeam_pwa_reference_input.restype = ctypes.c_int
    # the three arrays go as raw addresses (c_void_p): cheaper per call than pointer casts
    lib.flexbeam_sim_run.argtypes = [ctypes.POINTER(SimParams), ctypes.POINTER(InnerParams),
                                     ctypes.POINTER(InnerState), ctypes.POINTER(SimState),
                                     ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p,
                                     ctypes.c_void_p, ctypes.c_void_p]
    lib.flexbeam_sim_run.restype = ctypes.c_int
    lib.flexbeam_pid_run.argtypes = [ctypes.POINTER(SimParams), _dp, _dp,
                                     ctypes.POINTER(SimState), ctypes.c_int, ctypes.c_void_p,
                                     ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
    lib.flexbeam_pid_run.restype = ctypes.c_int
    lib.flexbeam_linear_run.argtypes = [ctypes.POINTER(SimParams), _dp, _dp, ctypes.c_double,
                                        _dp, ctypes.POINTER(SimState), ctypes.c_int,
                                        ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p,
                                        ctypes.c_void_p]
    lib.flexbeam_linear_run.restype = ctypes.c_int
    lib.flexbeam_sim_run_periods.argtypes = [
        ctypes.POINTER(SimParams), ctypes.POINTER(InnerParams), ctypes.c_void_p,
        ctypes.c_void_p, ctypes.POINTER(InnerState), ctypes.POINTER(SimState), ctypes.c_int,
        ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p,
        ctypes.c_void_p]
    lib.flexbeam_sim_run_periods.restype = ctypes.c_int
    lib.flexbeam_plant_measure.argtypes = [ctypes.POINTER(SimParams), ctypes.POINTER(SimState),
                                           ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
    lib.flexbeam_plant_measure.restype = None
    lib.flexbeam_plant_advance.argtypes = [ctypes.POINTER(SimParams), ctypes.POINTER(SimState),
                                           ctypes.c_double]
    lib.flexbeam_plant_advance.restype = None
    lib.flexbeam_plant_strain.argtypes = [ctypes.POINTER(SimParams), ctypes.POINTER(SimState)]
    lib.flexbeam_plant_strain.restype = ctypes.c_double
    lib.flexbeam_plant_log_row.argtypes = [ctypes.POINTER(SimParams), ctypes.POINTER(SimState),
                                           ctypes.c_double, ctypes.c_double, ctypes.c_double,
                                           ctypes.c_int, ctypes.c_void_p]
    lib.flexbeam_plant_log_row.restype = None
    lib.flexbeam_estimated_inner_step.argtypes = [
        ctypes.POINTER(InnerParams), ctypes.POINTER(EstimatorParams),
        ctypes.POINTER(EstimatorState), ctypes.POINTER(InnerState), _dp, _dp, ctypes.c_double,
        ctypes.POINTER(InnerOutput)]
    lib.flexbeam_estimated_inner_step.restype = ctypes.c_int
    lib.flexbeam_sim_run_estimated.argtypes = [
        ctypes.POINTER(SimParams), ctypes.POINTER(InnerParams), ctypes.POINTER(EstimatorParams),
        ctypes.POINTER(EstimatorState), ctypes.POINTER(InnerState), ctypes.POINTER(SimState),
        ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
    lib.flexbeam_sim_run_estimated.restype = ctypes.c_int
    lib.flexbeam_youla_blocks_check.argtypes = [ctypes.POINTER(EstimatorParams)]
    lib.flexbeam_youla_blocks_check.restype = ctypes.c_int
    lib.flexbeam_controller_check.argtypes = [ctypes.POINTER(ControllerStruct)]
    lib.flexbeam_controller_check.restype = ctypes.c_int
    lib.flexbeam_controller_init.argtypes = [ctypes.POINTER(ControllerStruct),
                                             ctypes.POINTER(ControllerState), _dp,
                                             ctypes.c_double]
    lib.flexbeam_controller_init.restype = ctypes.c_int
    lib.flexbeam_controller_outer_step.argtypes = [ctypes.POINTER(ControllerStruct),
                                                   ctypes.POINTER(ControllerState),
                                                   ctypes.c_double, ctypes.POINTER(OuterOutput)]
    lib.flexbeam_controller_outer_step.restype = ctypes.c_int


def _check_structs(lib: ctypes.CDLL) -> None:
    """Compare ctypes struct sizes/offsets with the C compiler's (``flexbeam_layout_item``)."""
    expected = {
        2: ctypes.sizeof(InnerParams),
        3: InnerParams.c1.offset,
        4: InnerParams.input_limit.offset,
        5: ctypes.sizeof(InnerState),
        6: ctypes.sizeof(InnerOutput),
        7: ctypes.sizeof(PwaStruct),
        8: PwaStruct.tolerance.offset,
        9: ctypes.sizeof(SimParams),
        10: ctypes.sizeof(SimState),
        11: ctypes.sizeof(EstimatorParams),
        12: EstimatorParams.input_limit.offset,
        13: ctypes.sizeof(EstimatorState),
        14: PwaStruct.input_bound.offset,
        15: PwaStruct.node_normal.offset,
    }
    for item, value in expected.items():
        got = lib.flexbeam_layout_info(item)
        if got != value:
            raise RuntimeError_(f"layout item {item}: C says {got}, the binding {value}; "
                                "rebuild the runtime")
    check_fields(lib)


#: The C struct of each ctypes mirror (``flexbeam_layout_field`` names them so).
MIRRORS = {"flexbeam_inner_params": InnerParams, "flexbeam_inner_state": InnerState,
           "flexbeam_inner_output": InnerOutput, "flexbeam_estimator_params": EstimatorParams,
           "flexbeam_estimator_state": EstimatorState, "flexbeam_sim_params": SimParams,
           "flexbeam_sim_state": SimState, "flexbeam_pwa": PwaStruct,
           "flexbeam_controller": ControllerStruct,
           "flexbeam_controller_state": ControllerState, "flexbeam_outer_output": OuterOutput}


def check_fields(lib: ctypes.CDLL, mirrors: dict | None = None) -> None:
    """Compare every field of every mirrored struct, by name, with the C compiler's
    ``offsetof`` (``flexbeam_layout_field``), and check that each side lists the same fields.

    Raises
    ------
    RuntimeError_
        Naming the field whose offset differs, or the field one side lacks.
    """
    mirrors = MIRRORS if mirrors is None else mirrors
    seen = set()
    off = ctypes.c_long()
    for i in range(10_000):
        name = lib.flexbeam_layout_field(i, ctypes.byref(off))
        if not name:
            break
        struct, _, member = name.decode().partition(".")
        cls = mirrors.get(struct)
        if cls is None or not hasattr(cls, member):
            raise RuntimeError_(f"layout: C has {struct}.{member}, the binding does not; "
                                "rebuild the runtime")
        if getattr(cls, member).offset != off.value:
            raise RuntimeError_(f"layout: {struct}.{member} is at offset {off.value} in C and "
                                f"{getattr(cls, member).offset} in the binding; rebuild the "
                                "runtime")
        seen.add((struct, member))
    for struct, cls in mirrors.items():
        for f in cls._fields_:
            if (struct, f[0]) not in seen:
                raise RuntimeError_(f"layout: the binding has {struct}.{f[0]}, C does not")


def c_array(value, name: str, shape: tuple, *, dtype=np.float64, out: bool = False
            ) -> np.ndarray:
    """The one gate of arrays on their way to C: an array of exactly ``shape`` and ``dtype``,
    C-contiguous (``-1`` in ``shape`` matches any length).

    An input (``out=False``) is converted (a copy where needed: lists, other dtypes, strides);
    an output buffer (``out=True``) is written in place, so it must already be a writable,
    aligned, C-contiguous ndarray of the dtype: it is never copied.

    Raises
    ------
    ValueError
        Naming ``name``, what it is and what it must be.
    """
    dtype = np.dtype(dtype)
    if out:
        if not isinstance(value, np.ndarray):
            raise ValueError(f"{name}: must be a numpy array, not {type(value).__name__}")
        if value.dtype != dtype:
            raise ValueError(f"{name}: dtype {value.dtype} must be {dtype}")
        if not (value.flags.c_contiguous and value.flags.aligned):
            raise ValueError(f"{name}: must be C-contiguous and aligned")
        if not value.flags.writeable:
            raise ValueError(f"{name}: must be writable (it is read-only)")
        arr = value
    else:
        try:
            arr = np.asarray(value, dtype=dtype)      # ascontiguousarray would make 0-d 1-d
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name}: cannot be read as {dtype} ({exc})") from None
        if dtype.kind == "i" and isinstance(value, np.ndarray) and value.dtype.kind not in "iu":
            raise ValueError(f"{name}: must hold integers, not {value.dtype}")
    if arr.ndim != len(shape) or any(want not in (-1, got) for want, got in
                                     zip(shape, arr.shape)):
        want = "(" + ", ".join("any" if v == -1 else str(v) for v in shape) + \
            ("," if len(shape) == 1 else "") + ")"
        raise ValueError(f"{name}: shape {arr.shape} must be {want}")
    return arr if out else np.ascontiguousarray(arr)


def as_c_double_array(a) -> tuple[np.ndarray, ctypes.POINTER]:
    """Contiguous float64 copy of ``a`` and a ``double*`` to it (keep the array alive)."""
    arr = np.ascontiguousarray(a, dtype=np.float64)
    return arr, arr.ctypes.data_as(_dp)


def status_message(status: int) -> str:
    """The C runtime's message for a status (``flexbeam_status_message``)."""
    return load_library().flexbeam_status_message(int(status)).decode()


def saturate(u: float, u_max: float) -> float:
    """S(u) of (2), computed by the C runtime."""
    return float(load_library().flexbeam_saturate(float(u), float(u_max)))


def propagate(Ad, Bd, u: float, x) -> np.ndarray:
    """One ZOH step ``Ad x + Bd u`` computed by the C runtime; returns the new state.

    Raises
    ------
    RuntimeError_
        If the state dimension is outside ``1..MAX_STATES``.
    """
    x_arr = np.array(c_array(x, "x", (-1,)))          # a fresh array: C writes into it
    n = x_arr.size
    Ad_arr = c_array(Ad, "Ad", (n, n))
    Bd_arr = c_array(np.asarray(Bd, dtype=float).reshape(-1), "Bd", (n,))   # a column too
    status = load_library().flexbeam_propagate(n, Ad_arr.ctypes.data_as(_dp),
                                               Bd_arr.ctypes.data_as(_dp), float(u),
                                               x_arr.ctypes.data_as(_dp))
    if status == _STATUS_BAD_SIZE:
        raise RuntimeError_(f"state dimension n = {n}: must be in 1..{MAX_STATES}")
    return x_arr


def inner_params(p) -> InnerParams:
    """Fill a ``flexbeam_inner_params`` from :class:`~flexbeam.inner.law.InnerLawParameters`.

    Raises
    ------
    RuntimeError_
        If the state dimension exceeds ``MAX_STATES``.
    """
    n = p.n
    if not 1 <= n <= MAX_STATES:
        raise RuntimeError_(f"state dimension n = {n}: must be in 1..{MAX_STATES}")
    c = InnerParams()
    c.n = n
    c.integrator = 1 if p.integrator else 0
    step_row = np.zeros(n) if p.step_row is None else p.step_row
    arrays = {"K": c_array(np.ravel(p.K), "K", (n,)), "P": c_array(p.P, "P", (n, n)),
              "Q": c_array(p.Q, "Q", (n, n)), "PB": c_array(np.ravel(p.PB), "PB", (n,)),
              "step_row": c_array(np.ravel(step_row), "step_row", (n,))}
    for name, a in arrays.items():
        setattr(c, name, a.ctypes.data_as(_dp))
    c._arrays = arrays                   # the struct points into them
    for name in ("c1", "c2", "c_relax", "epsilon", "sigma_disturbance", "integrator_bound",
                 "integrator_gain", "dt", "input_limit"):
        setattr(c, name, float(getattr(p, name)))
    if p.switching not in SWITCHING:
        raise ValueError(f"switching = {p.switching!r}: the C law takes one of "
                         f"{', '.join(SWITCHING)} (build its parameters with law_parameters)")
    c.switching = SWITCHING[p.switching]
    return c


class InnerLaw:
    """The C inner-loop law with its state: ``u, status = law.step(x, x_r, u_r)``.

    Parameters
    ----------
    params : InnerLawParameters
    delta_hat : float
        Initial disturbance estimate.
    """

    def __init__(self, params, delta_hat: float = 0.0):
        self._lib = load_library()
        self.params = params
        self._c = inner_params(params)
        self._state = InnerState(float(delta_hat))
        self.output = InnerOutput()
        n = params.n
        self._x = np.zeros(n)
        self._xr = np.zeros(n)
        self._xp = self._x.ctypes.data_as(_dp)
        self._xrp = self._xr.ctypes.data_as(_dp)

    @property
    def delta_hat(self) -> float:
        return self._state.delta_hat

    @delta_hat.setter
    def delta_hat(self, value: float) -> None:
        self._state.delta_hat = float(value)

    def step(self, x, x_r, u_r: float) -> tuple[float, int]:
        """One inner sample; returns ``(u, status)`` and updates :attr:`delta_hat`.

        ``x`` and ``x_r`` must each have the law's ``n`` entries (no broadcasting)."""
        n = self.params.n
        self._x[:] = c_array(x, "x", (n,))
        self._xr[:] = c_array(x_r, "x_r", (n,))
        status = self._lib.flexbeam_inner_step(ctypes.byref(self._c), ctypes.byref(self._state),
                                               self._xp, self._xrp, float(u_r),
                                               ctypes.byref(self.output))
        return self.output.u, status


def youla_blocks(A) -> np.ndarray:
    r"""The finest diagonal blocks of the Youla filter's state matrix ``A`` (nq x nq), as
    ``flexbeam_estimator_params.QA_blocks``: ``nb + 1`` offsets rising from 0 to nq such
    that every entry of ``A`` outside the square blocks ``offsets[b] .. offsets[b+1] - 1`` is
    exactly zero (``A`` dense: one block). The C step sums each row over its block only;
    ``flexbeam_youla_blocks_check`` verifies the zeros at load.

    A split after state ``k - 1`` is possible when no row above it has a nonzero to the right
    of ``k - 1`` and no column left of ``k`` has a nonzero below ``k - 1``."""
    A = np.asarray(A)
    nq = A.shape[0]
    if nq == 0:
        return np.zeros(1, dtype=np.intc)
    nz = A != 0.0
    idx = np.arange(nq)
    last_col = np.where(nz.any(axis=1), nq - 1 - np.argmax(nz[:, ::-1], axis=1), 0)
    last_row = np.where(nz.any(axis=0), nq - 1 - np.argmax(nz[::-1, :], axis=0), 0)
    reach = np.maximum.accumulate(np.maximum(np.maximum(last_col, last_row), idx))
    splits = idx[:-1][reach[:-1] < idx[:-1] + 1] + 1
    return np.r_[0, splits, nq].astype(np.intc)


def youla_bands(A, B, blocks) -> np.ndarray | None:
    r"""``flexbeam_estimator_params.QA_bands`` of the Youla filter ``(A, B)`` with the
    diagonal blocks ``blocks`` (:func:`youla_blocks`): when every block has 1 or 2 states, a
    ``(6, nq)`` array of :math:`A_{i,i-1}`, :math:`A_{ii}`, :math:`A_{i,i+1}` (each 0 outside
    row ``i``'s block) and the three columns of ``B``, which the C step reads as contiguous
    rows; ``None`` when a block is larger (the step then sums by blocks)."""
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    blocks = np.asarray(blocks)
    nq = A.shape[0]
    sizes = np.diff(blocks)
    if nq == 0 or len(sizes) == 0 or sizes.max() > 2:
        return None
    first = np.zeros(nq, bool)
    first[blocks[:-1]] = True                   # the first row of each block
    last = np.zeros(nq, bool)
    last[blocks[1:] - 1] = True                 # the last row of each block
    i = np.arange(nq)
    sub = np.where(first, 0.0, A[i, np.maximum(i - 1, 0)])
    sup = np.where(last, 0.0, A[i, np.minimum(i + 1, nq - 1)])
    return np.ascontiguousarray(np.vstack([sub, np.diag(A).copy(), sup, B.T]))


def estimator_params(est) -> EstimatorParams:
    """Fill a ``flexbeam_estimator_params`` from
    :class:`~flexbeam.inner.estimator.ModalEstimator`.

    Raises
    ------
    RuntimeError_
        If the estimator has more than ``MAX_STATES`` states.
    """
    n = est.n
    if not 1 <= n <= MAX_STATES:
        raise RuntimeError_(f"estimator states n = {n}: must be in 1..{MAX_STATES}")
    c = EstimatorParams()
    n_ref = len(est.ref_index)
    c.n, c.n_ref = n, n_ref
    c.disturbance_index = int(est.disturbance_index)
    arrays = {"ref_index": c_array(est.ref_index, "ref_index", (n_ref,), dtype=np.intc),
              "A": c_array(est.A, "A", (n, n)), "B": c_array(np.ravel(est.B), "B", (n,)),
              "C": c_array(est.C, "C", (ESTIMATOR_OUTPUTS, n)),
              "L": c_array(est.L, "L", (n, ESTIMATOR_OUTPUTS)),
              "K_modes": c_array(np.ravel(est.K_modes), "K_modes", (n,))}
    q = getattr(est, "youla", None)
    c.nq = 0 if q is None else q.n
    if q is not None:
        if q.n > MAX_YOULA_STATES:
            raise RuntimeError_(f"Youla filter states nq = {q.n}: must be <= "
                                f"{MAX_YOULA_STATES}")
        arrays.update({"QA": c_array(q.A, "QA", (q.n, q.n)),
                       "QB": c_array(q.B, "QB", (q.n, YOULA_INPUTS)),
                       "QC": c_array(q.C, "QC", (q.n,)),
                       "QD": c_array(q.D, "QD", (YOULA_INPUTS,)),
                       "QA_blocks": youla_blocks(q.A)})
        c.nq_blocks = len(arrays["QA_blocks"]) - 1
        bands = youla_bands(q.A, q.B, arrays["QA_blocks"])
        if bands is not None:
            arrays["QA_bands"] = c_array(bands, "QA_bands", (6, q.n))
    for name, a in arrays.items():
        setattr(c, name, a.ctypes.data_as(_ip if a.dtype == np.intc else _dp))
    c._arrays = arrays                   # the struct points into them
    c.modes_limit = float(est.modes_limit)
    c.input_limit = float(est.input_limit)
    c.delay = int(est.delay)
    if q is not None:
        status = load_library().flexbeam_youla_blocks_check(ctypes.byref(c))
        if status:
            raise RuntimeError_(f"flexbeam_youla_blocks_check refused the Youla filter's "
                                f"blocks (status {status})")
    return c


class EstimatedInnerLaw:
    """The C inner law on the estimated state, with its state:
    ``u, status = law.step(y, x_r, u_r)`` for ``y = (w, p_b)`` measured.

    Parameters
    ----------
    params : InnerLawParameters
    estimator : ModalEstimator
    x_pred : initial prediction of the estimator state.
    youla_state : optional
        The Youla filter's initial state (``estimator.youla.n`` values; zeros
        by default), as :func:`flexbeam.inner.estimator.estimated_inner_step` takes it.
    """

    def __init__(self, params, estimator, x_pred, youla_state=None):
        self._lib = load_library()
        self._c = inner_params(params)
        self._e = estimator_params(estimator)
        self._es = EstimatorState()
        _fill(self._es.x, x_pred)
        if youla_state is not None:
            _fill(self._es.xq, c_array(youla_state, "youla_state", (self._e.nq,)))
        self._state = InnerState(0.0)
        self.output = InnerOutput()
        self._n = estimator.n
        self._y = np.zeros(ESTIMATOR_OUTPUTS)
        self._xr = np.zeros(params.n)

    @property
    def x_pred(self) -> np.ndarray:
        return np.array(self._es.x[:self._n])

    @property
    def youla_state(self) -> np.ndarray:
        """The Youla filter's state (empty without one)."""
        return np.array(self._es.xq[:self._e.nq])

    @property
    def delta_hat(self) -> float:
        return self._state.delta_hat

    def step(self, y, x_r, u_r: float) -> tuple[float, int]:
        """One inner sample from the measurement ``y = (w, p_b)``; ``(u, status)``."""
        self._y[:] = c_array(y, "y", (ESTIMATOR_OUTPUTS,))
        self._xr[:] = c_array(x_r, "x_r", (len(self._xr),))
        status = self._lib.flexbeam_estimated_inner_step(
            ctypes.byref(self._c), ctypes.byref(self._e), ctypes.byref(self._es),
            ctypes.byref(self._state), self._y.ctypes.data_as(_dp),
            self._xr.ctypes.data_as(_dp), float(u_r), ctypes.byref(self.output))
        if status == _STATUS_BAD_SIZE:
            raise RuntimeError_("flexbeam_estimated_inner_step refused the sizes")
        return self.output.u, status


class PwaLaw:
    """The C point location of an explicit law: ``u, region, status = law.evaluate(theta)``.

    Parameters
    ----------
    flat : dict
        :meth:`flexbeam.outer.law.ExplicitLaw.flat` (indices are converted to C ints). Without
        ``base_start``/``base_rows`` (or with no rows) the C point location checks the base
        limits with the region-wide ranges.
    tolerance : float
        Containment tolerance (rows have unit norm).
    """

    _INT = ("row_start", "horizon", "node_dim", "node_left", "node_right", "leaf_items")
    _DBL = ("A_rows", "b", "gain", "offset", "lower", "upper", "node_split", "base_lo",
            "base_hi", "travel_lo", "travel_hi", "node_normal")

    def __init__(self, flat: dict, tolerance: float = PWA_TOLERANCE):
        self._lib = load_library()
        self._arrays = {}
        c = PwaStruct()
        lower = c_array(flat["lower"], "lower", (-1,))
        p = lower.size
        if not 1 <= p <= MAX_STATES:
            raise ValueError(f"lower: {p} parameters, must be in 1..{MAX_STATES}")
        row_start = c_array(flat["row_start"], "row_start", (-1,), dtype=np.intc)
        regions = row_start.size - 1
        b = c_array(flat["b"], "b", (-1,))
        shapes = {"row_start": (regions + 1,), "horizon": (regions,), "node_dim": (-1,),
                  "node_left": (-1,), "node_right": (-1,), "leaf_items": (-1,),
                  "A_rows": (b.size, p), "b": (b.size,), "gain": (regions, p),
                  "offset": (regions,), "lower": (p,), "upper": (p,), "node_split": (-1,),
                  "base_lo": (regions,), "base_hi": (regions,), "travel_lo": (regions,),
                  "travel_hi": (regions,), "node_normal": (-1, p)}
        for k in self._INT + self._DBL:
            if k not in flat:
                raise ValueError(f"explicit law: array {k!r} is missing")
            a = c_array(flat[k], k, shapes[k], dtype=np.intc if k in self._INT else np.float64)
            self._arrays[k] = a
            setattr(c, k, a.ctypes.data_as(_ip if k in self._INT else _dp))
        if "base_start" in flat and np.asarray(flat["base_rows"]).size:
            bs = c_array(flat["base_start"], "base_start", (regions + 1,), dtype=np.intc)
            br = c_array(flat["base_rows"], "base_rows", (-1, p + 1))
            self._arrays["base_start"], self._arrays["base_rows"] = bs, br
            c.base_start, c.base_rows = bs.ctypes.data_as(_ip), br.ctypes.data_as(_dp)
            c.n_base_rows = len(br)
        nodes = self._arrays["node_dim"].size
        for k in ("node_split", "node_left", "node_right", "node_normal"):
            if len(self._arrays[k]) != nodes:
                raise ValueError(f"{k}: {len(self._arrays[k])} rows, node_dim has {nodes}")
        c.n_params, c.n_regions = p, regions
        c.n_rows, c.n_nodes = b.size, nodes
        c.n_leaf_items = self._arrays["leaf_items"].size
        c.tolerance = float(tolerance)
        limits = c_array(flat["base_limits"], "base_limits", (2,))
        c.base_lower, c.base_upper = float(limits[0]), float(limits[1])
        c.base_index = int(flat.get("base_index", 2))
        c.input_bound = float(c_array(flat["budget"], "budget", (1,))[0]) if "budget" in flat \
            else float("inf")
        status = self._lib.flexbeam_pwa_check(ctypes.byref(c))
        if status:
            raise ValueError(f"explicit law refused by flexbeam_pwa_check: "
                             f"{status_message(status)}")
        self._c = c
        self._theta = np.zeros(c.n_params)
        self._u = ctypes.c_double()
        self._region = ctypes.c_int()

    def evaluate(self, x_r, target: float) -> tuple[float, int, int]:
        """(31): ``(u_r, region, status)`` for the reference state and the target; region -1
        and status 8 outside the partition."""
        self._theta[:] = c_array(x_r, "x_r", (self._c.n_params,))
        status = self._lib.flexbeam_pwa_reference_input(
            ctypes.byref(self._c), self._theta.ctypes.data_as(_dp), float(target),
            ctypes.byref(self._u), ctypes.byref(self._region))
        return self._u.value, self._region.value, status


@dataclass(frozen=True)
class OuterStep:
    """What one outer step of the C controller did (``flexbeam_controller_outer_step``).

    Attributes
    ----------
    u_r : float
        :math:`u_r` of the new period (V).
    x_period : ndarray
        :math:`x_r(kT)` of the new period, propagated by the controller.
    region : int
        Region of the explicit law, or -1.
    action : str
        One of :data:`OUTER_ACTIONS`: the law's region, at rest at the target, or the
        fallback (tail, brake, hold).
    law_status : int
        Status of the law's evaluation (0 at rest or in a region).
    status : int
        Status of the step: 0, or the fallback flag OR ``law_status``.
    """

    u_r: float
    x_period: np.ndarray
    region: int
    action: str
    law_status: int
    status: int


class Controller:
    r"""The C two-rate controller (``flexbeam_controller``) with its state, for its outer
    step from Python: the one arithmetic of :math:`x_r((k+1)T) = A_T x_r(kT) + B_T u_r` and
    of the explicit law's step and fallbacks (law region, rest, plan tail, brake, hold),
    shared with ``flexbeam export`` and the FMUs.

    Parameters
    ----------
    inner : InnerLawParameters
        The inner law (:func:`~flexbeam.inner.law.law_parameters`).
    estimator : ModalEstimator or None
    law : dict
        :meth:`~flexbeam.outer.explicit.ExplicitLaw.flat`.
    Ad_ref, Bd_ref, Ad_period, Bd_period : array_like
        The reference model's ZOH pairs at :math:`1/f_s` and at :math:`T`.
    steps_per_period, base_index, velocity_index : int
    H, ref_lower, ref_upper : array_like
        X' on the grid: :math:`\text{ref\_lower} \le H x_r \le \text{ref\_upper}`.
    budget : float
        :math:`|u_r|` limit (V).
    tail_start, tail_gain, tail_offset : array_like, optional
        The plan tails (``flexbeam_controller``'s fields of the same names).

    Raises
    ------
    ValueError
        If ``flexbeam_controller_check`` refuses the data (its message).
    """

    def __init__(self, *, inner, estimator, law: dict, Ad_ref, Bd_ref, Ad_period, Bd_period,
                 steps_per_period: int, base_index: int, velocity_index: int, H, ref_lower,
                 ref_upper, budget: float, tail_start=None, tail_gain=None, tail_offset=None):
        self._lib = load_library()
        n = inner.n
        c = ControllerStruct()
        self._inner = inner_params(inner)
        c.inner = ctypes.pointer(self._inner)
        self._est = None if estimator is None else estimator_params(estimator)
        if self._est is not None:
            c.estimator = ctypes.pointer(self._est)
        self._law = PwaLaw(law)
        c.law = ctypes.pointer(self._law._c)
        H = c_array(H, "H", (-1, n))
        m = H.shape[0]
        arrays = {"Ad_ref": c_array(Ad_ref, "Ad_ref", (n, n)),
                  "Bd_ref": c_array(np.ravel(Bd_ref), "Bd_ref", (n,)),
                  "Ad_period": c_array(Ad_period, "Ad_period", (n, n)),
                  "Bd_period": c_array(np.ravel(Bd_period), "Bd_period", (n,)),
                  "H": H, "ref_lower": c_array(ref_lower, "ref_lower", (m,)),
                  "ref_upper": c_array(ref_upper, "ref_upper", (m,))}
        if tail_start is not None:
            start = c_array(tail_start, "tail_start", (-1,), dtype=np.intc)
            rows = int(start[-1]) if start.size else 0
            arrays["tail_start"] = start
            arrays["tail_gain"] = c_array(np.reshape(tail_gain, (rows, n)), "tail_gain",
                                          (rows, n))
            arrays["tail_offset"] = c_array(np.ravel(tail_offset), "tail_offset", (rows,))
        for name, a in arrays.items():
            setattr(c, name, a.ctypes.data_as(_ip if name == "tail_start" else _dp))
        self._arrays = arrays            # the struct points into them
        c.n_ref, c.steps_per_period = n, int(steps_per_period)
        c.base_index, c.velocity_index = int(base_index), int(velocity_index)
        c.n_constraints, c.budget = m, float(budget)
        status = self._lib.flexbeam_controller_check(ctypes.byref(c))
        if status:
            raise ValueError(f"controller refused by flexbeam_controller_check: "
                             f"{status_message(status)}")
        self._c = c
        self._state = ControllerState()
        self._out = OuterOutput()
        self.n = n

    def init(self, x_ref0, target: float) -> None:
        """``flexbeam_controller_init``: :math:`x_r(0)`, :math:`u_r = 0` on the first period.

        Raises
        ------
        ValueError
            For a non-finite ``x_ref0`` or ``target``.
        """
        x = c_array(x_ref0, "x_ref0", (self.n,))
        status = self._lib.flexbeam_controller_init(ctypes.byref(self._c),
                                                    ctypes.byref(self._state),
                                                    x.ctypes.data_as(_dp), float(target))
        if status:
            raise ValueError(f"flexbeam_controller_init: {status_message(status)}")

    def outer_step(self, target: float) -> OuterStep:
        """``flexbeam_controller_outer_step``: the end of the current period (its inner
        samples are not run here: the outer step reads only :math:`x_r(kT)` and
        :math:`u_r`), then the new period's :math:`u_r` for ``target``."""
        status = self._lib.flexbeam_controller_outer_step(
            ctypes.byref(self._c), ctypes.byref(self._state), float(target),
            ctypes.byref(self._out))
        o = self._out
        return OuterStep(u_r=o.u_r, x_period=np.array(self._state.x_period[:self.n]),
                         region=o.region, action=OUTER_ACTIONS[o.action],
                         law_status=o.law_status, status=status)


def _fill(dst, values) -> None:
    vals = [float(v) for v in np.asarray(values, dtype=float).ravel()]
    if len(vals) > len(dst):
        raise ValueError(f"{len(vals)} values do not fit a C array of {len(dst)}")
    dst[:len(vals)] = vals


def _sim_params(*, n_ref, Ad, Bd, tip_row, phi1_tip, quantum, coulomb, stick_velocity,
                input_limit, dt, Ad_ref=None, Bd_ref=None, adversarial=0.0,
                exact_velocity=False, delay=0, strain_row=None) -> SimParams:
    """``flexbeam_sim_params`` of a truth plant and its sensors (and the reference model)."""
    sp = SimParams()
    sp.n_truth, sp.n_ref = len(Bd), n_ref
    _fill(sp.Ad, Ad)
    _fill(sp.Bd, Bd)
    _fill(sp.tip_row, tip_row)
    if strain_row is not None:
        _fill(sp.strain_row, strain_row)
    if Ad_ref is not None:
        _fill(sp.Ad_ref, Ad_ref)
        _fill(sp.Bd_ref, Bd_ref)
    for k, v in (("phi1_tip", phi1_tip), ("quantum", quantum), ("coulomb", coulomb),
                 ("stick_velocity", stick_velocity), ("input_limit", input_limit),
                 ("dt", dt), ("adversarial", adversarial)):
        setattr(sp, k, float(v))
    sp.exact_velocity = 1 if exact_velocity else 0
    if delay not in (0, 1):
        raise RuntimeError_(f"computation delay = {delay!r}: must be 0 or 1 samples")
    sp.delay = int(delay)
    return sp


def _noise(noise, steps: int):
    """The position noise as a C-contiguous (steps, 2) array, or None."""
    if noise is None:
        return None
    return c_array(noise, "noise", (steps, 2))


def _run_buffers(delta, log, noise, steps: int):
    """A fast loop's disturbance (steps,), its log (steps x 9, given or new) and noise."""
    delta = c_array(delta, "delta", (steps,))
    if log is None:
        log = np.empty((steps, len(SIM_LOG_FIELDS)))
    else:
        log = c_array(log, "log", (steps, len(SIM_LOG_FIELDS)), out=True)
    return delta, log, _noise(noise, steps)


#: The C structs of the estimators the fast loops ran last, by object (kept alive with
#: them, so an id is never reused): a campaign runs every case on the same estimator, whose
#: struct (a read-only parameter set in C) is built once instead of per case.
_ESTIMATOR_STRUCTS: dict[int, tuple[object, EstimatorParams]] = {}


def _estimator_struct(est) -> EstimatorParams:
    """:func:`estimator_params` of ``est``, built once per estimator object (the designs are
    frozen; the struct is never written by C)."""
    hit = _ESTIMATOR_STRUCTS.get(id(est))
    if hit is not None and hit[0] is est:
        return hit[1]
    c = estimator_params(est)
    if len(_ESTIMATOR_STRUCTS) >= 8:
        _ESTIMATOR_STRUCTS.clear()
    _ESTIMATOR_STRUCTS[id(est)] = (est, c)
    return c


class FastLoop:
    """The C fast loop (``flexbeam_sim_run``) with its state.

    Parameters
    ----------
    Ad, Bd : truth ZOH pair at the inner rate; tip_row : p_e row of the truth.
    Ad_ref, Bd_ref : reference-model ZOH pair at the inner rate.
    inner : InnerLawParameters
    x0 : initial truth state; x_ref0 : initial reference state.
    phi1_tip, quantum, coulomb, stick_velocity, input_limit, dt, adversarial : floats
        As in ``flexbeam_sim_params``.
    estimator : ModalEstimator, optional
        Run the law on its estimated state (``flexbeam_sim_run_estimated``), starting from
        ``estimator.initial_state(x_ref0)``.
    delay : {0, 1}
        Samples between computing the input and applying it (``[inner] computation_delay``;
        the estimator's own ``delay`` must agree).
    """

    def __init__(self, *, Ad, Bd, tip_row, Ad_ref, Bd_ref, inner, x0, x_ref0, phi1_tip,
                 quantum, coulomb, stick_velocity, input_limit, dt, adversarial=0.0,
                 exact_velocity=False, estimator=None, delay=0):
        self._lib = load_library()
        n, nr = len(x0), len(x_ref0)
        if not (4 <= n <= MAX_STATES and nr == inner.n):
            raise RuntimeError_(f"fast loop sizes: truth {n}, reference {nr}, law {inner.n}")
        self.params = _sim_params(
            n_ref=nr, Ad=Ad, Bd=Bd, tip_row=tip_row, Ad_ref=Ad_ref, Bd_ref=Bd_ref,
            phi1_tip=phi1_tip, quantum=quantum, coulomb=coulomb, stick_velocity=stick_velocity,
            input_limit=input_limit, dt=dt, adversarial=adversarial,
            exact_velocity=exact_velocity, delay=delay)
        self.inner = inner_params(inner)
        self.inner_state = InnerState(0.0)
        st = SimState()
        _fill(st.x, x0)
        _fill(st.x_ref, x_ref0)
        self.state = st
        self.n, self.n_ref = n, nr
        self._refs = (ctypes.byref(self.params), ctypes.byref(self.inner),
                      ctypes.byref(self.inner_state), ctypes.byref(self.state))
        self.estimator = None
        if estimator is not None:
            self.estimator = _estimator_struct(estimator)
            self.estimator_state = EstimatorState()
            _fill(self.estimator_state.x, estimator.initial_state(x_ref0))
            self._est_refs = (ctypes.byref(self.estimator), ctypes.byref(self.estimator_state))

    @property
    def x(self) -> np.ndarray:
        return np.array(self.state.x[:self.n])

    @property
    def x_ref(self) -> np.ndarray:
        return np.array(self.state.x_ref[:self.n_ref])

    def set_reference(self, x_ref) -> None:
        """Overwrite x_r (the outer loop's exact propagation is the authority each period)."""
        _fill(self.state.x_ref, x_ref)

    def run(self, u_r, delta, log: np.ndarray | None = None, noise=None
            ) -> tuple[np.ndarray, int]:
        """Run ``len(u_r)`` inner samples; returns the log (steps x 9) and the OR of statuses.

        ``log`` may be a C-contiguous float64 view of shape (steps, 9) to write into;
        ``noise`` (steps x 2: tip and base position, m) is added before quantisation.
        """
        u_r = c_array(u_r, "u_r", (-1,))
        steps = len(u_r)
        delta, log, noise = _run_buffers(delta, log, noise, steps)
        if self.estimator is not None:
            status = self._lib.flexbeam_sim_run_estimated(
                self._refs[0], self._refs[1], self._est_refs[0], self._est_refs[1],
                self._refs[2], self._refs[3], steps, u_r.ctypes.data, delta.ctypes.data,
                None if noise is None else noise.ctypes.data, log.ctypes.data)
        else:
            status = self._lib.flexbeam_sim_run(
                self._refs[0], self._refs[1], self._refs[2], self._refs[3], steps,
                u_r.ctypes.data, delta.ctypes.data, None if noise is None else noise.ctypes.data,
                log.ctypes.data)
        if status == _STATUS_BAD_SIZE:
            raise RuntimeError_("flexbeam_sim_run refused the sizes")
        return log, status

    def run_periods(self, x_ref_start, u_r, delta, log: np.ndarray | None = None, noise=None
                    ) -> tuple[np.ndarray, int]:
        """A whole run in one C call (``flexbeam_sim_run_periods``): period ``p`` starts with
        ``x_r = x_ref_start[p]`` and runs ``len(u_r) // len(x_ref_start)`` samples; the same
        arithmetic as :meth:`set_reference` and :meth:`run` once per period."""
        starts = c_array(x_ref_start, "x_ref_start", (-1, self.n_ref))
        periods = len(starts)
        u_r = c_array(u_r, "u_r", (-1,))
        steps = len(u_r)
        if periods == 0 or steps % periods:
            raise ValueError(f"u_r: {steps} samples are not a whole number of {periods} periods")
        delta, log, noise = _run_buffers(delta, log, noise, steps)
        ep, es = (self._est_refs if self.estimator is not None else (None, None))
        status = self._lib.flexbeam_sim_run_periods(
            self._refs[0], self._refs[1], ep, es, self._refs[2], self._refs[3], periods,
            steps // periods, starts.ctypes.data, u_r.ctypes.data, delta.ctypes.data,
            None if noise is None else noise.ctypes.data, log.ctypes.data)
        if status == _STATUS_BAD_SIZE:
            raise RuntimeError_("flexbeam_sim_run_periods refused the sizes")
        return log, status


class Plant:
    r"""The truth plant of the C runtime, its sensors and friction, step by step:
    :meth:`sense` (``flexbeam_plant_measure``), :meth:`advance` (``flexbeam_plant_advance``),
    :meth:`strain` and :meth:`true_outputs` (``flexbeam_plant_log_row``). The one plant: the
    fast loops of :class:`FastLoop`, :class:`PidLoop` and :class:`LinearLoop` call the same
    functions every sample.

    Parameters
    ----------
    Ad, Bd, tip_row, x0 : the truth's ZOH pair at the inner rate, p_e row and start state.
    strain_row : optional
        :math:`\varepsilon = ` ``strain_row @ x`` at the base of the beam.
    quantum, coulomb, stick_velocity, input_limit, dt, exact_velocity : as in
        ``flexbeam_sim_params``; ``phi1_tip`` scales the first two entries of :meth:`sense`
        (1: the tip deflection and its rate in metres).
    """

    def __init__(self, *, Ad, Bd, tip_row, x0, quantum, coulomb, stick_velocity, input_limit,
                 dt, strain_row=None, exact_velocity=False, phi1_tip=1.0):
        self._lib = load_library()
        n = len(x0)
        if not 4 <= n <= MAX_STATES:
            raise RuntimeError_(f"plant sizes: truth {n}")
        self.params = _sim_params(
            n_ref=4, Ad=Ad, Bd=Bd, tip_row=tip_row, phi1_tip=phi1_tip, quantum=quantum,
            coulomb=coulomb, stick_velocity=stick_velocity, input_limit=input_limit, dt=dt,
            exact_velocity=exact_velocity, strain_row=strain_row)
        self.state = SimState()
        _fill(self.state.x, x0)
        self.n = n
        self._meas, self._y = np.zeros(4), np.zeros(ESTIMATOR_OUTPUTS)
        self._noise = np.zeros(2)
        self._row = np.zeros(len(SIM_LOG_FIELDS))
        self._p, self._s = ctypes.byref(self.params), ctypes.byref(self.state)

    @property
    def x(self) -> np.ndarray:
        return np.array(self.state.x[:self.n])

    @property
    def stuck(self) -> bool:
        return bool(self.state.stuck)

    def sense(self, noise=None) -> tuple[np.ndarray, np.ndarray]:
        """The sensors now (``noise``: 2 values added to the tip and base positions before
        quantisation): ``(m, y)`` with ``m = [w / phi1, w' / phi1, p_b, p_b']`` (differenced,
        or exact) and ``y = [w, p_b]``; copies."""
        addr = None
        if noise is not None:
            self._noise[:] = noise
            addr = self._noise.ctypes.data
        self._lib.flexbeam_plant_measure(self._p, self._s, addr, self._meas.ctypes.data,
                                         self._y.ctypes.data)
        return self._meas.copy(), self._y.copy()

    def advance(self, drive: float) -> None:
        """One sample with ``drive = S(u) + Delta'`` (V) held, plus the Coulomb friction."""
        self._lib.flexbeam_plant_advance(self._p, self._s, float(drive))

    def strain(self) -> float:
        """The exact bending strain at the base of the beam now."""
        return self._lib.flexbeam_plant_strain(self._p, self._s)

    def true_outputs(self) -> tuple[float, float, float, float, float]:
        """(tip position, tip deflection, its rate, base position, base velocity) now."""
        self._lib.flexbeam_plant_log_row(self._p, self._s, 0.0, 0.0, 0.0, 0,
                                         self._row.ctypes.data)
        return tuple(float(v) for v in self._row[2:7])


class LinearLoop:
    r"""C2's linear state feedback with an integrator on the C fast loop
    (``flexbeam_linear_run``), with its state:

    .. math:: e = m - r_k, \qquad I \mathrel{+}= e\,\Delta t, \qquad
              u = -K e - \gamma\, PB^T I

    with :math:`m` the measured one-mode state of the same sensors, friction and plant as
    :class:`FastLoop` and :math:`r_k` the reference state of each sample.

    Parameters
    ----------
    Ad, Bd, tip_row, x0 : the truth's ZOH pair at the inner rate, p_e row and start state.
    K, PB : the gains (n_ref values each); gamma : the integrator gain.
    phi1_tip, quantum, coulomb, stick_velocity, input_limit, dt : as in ``flexbeam_sim_params``.
    """

    def __init__(self, *, Ad, Bd, tip_row, x0, K, PB, gamma, phi1_tip, quantum, coulomb,
                 stick_velocity, input_limit, dt):
        self._lib = load_library()
        n = len(x0)
        self.K = c_array(np.ravel(K), "K", (-1,))
        nr = len(self.K)
        if not (4 <= n <= MAX_STATES and 4 <= nr <= MAX_STATES):
            raise RuntimeError_(f"linear loop sizes: truth {n}, gains {nr}")
        self.PB = c_array(np.ravel(PB), "PB", (nr,))
        self.gamma = float(gamma)
        self.params = _sim_params(
            n_ref=nr, Ad=Ad, Bd=Bd, tip_row=tip_row, phi1_tip=phi1_tip, quantum=quantum,
            coulomb=coulomb, stick_velocity=stick_velocity, input_limit=input_limit, dt=dt)
        self.integral = np.zeros(nr)
        st = SimState()
        _fill(st.x, x0)
        self.state = st
        self.n, self.n_ref = n, nr

    def run(self, reference, delta, noise=None) -> tuple[np.ndarray, int]:
        """Run ``len(reference)`` samples (``reference``: steps x n_ref); returns the log
        (steps x 9, as :class:`FastLoop`) and the OR of the statuses.

        Raises
        ------
        FloatingPointError
            If a command is not finite.
        """
        ref = c_array(reference, "reference", (-1, self.n_ref))
        steps = len(ref)
        delta = c_array(delta, "delta", (steps,))
        noise = _noise(noise, steps)
        log = np.zeros((steps, len(SIM_LOG_FIELDS)))
        status = self._lib.flexbeam_linear_run(
            ctypes.byref(self.params), self.K.ctypes.data_as(_dp), self.PB.ctypes.data_as(_dp),
            self.gamma, self.integral.ctypes.data_as(_dp), ctypes.byref(self.state), steps,
            ref.ctypes.data, delta.ctypes.data, None if noise is None else noise.ctypes.data,
            log.ctypes.data)
        if status == _STATUS_BAD_SIZE:
            raise RuntimeError_("flexbeam_linear_run refused the sizes")
        if status & _STATUS_NONFINITE:
            raise FloatingPointError("flexbeam_linear_run: a command is not finite")
        return log, status


class PidLoop:
    r"""The baselines' motor PID on the C fast loop (``flexbeam_pid_run``), with its state.

    .. math::

        u = \frac{M}{k} a_r - k_p e - k_i \textstyle\int e - k_d(\dot p_b - v_r),
        \qquad e = p_b - p_r

    with the measured :math:`p_b, \dot p_b` of the same sensors, friction and plant as
    :class:`FastLoop`; the reference :math:`(p_r, v_r, a_r)` is given per sample.

    Parameters
    ----------
    Ad, Bd, tip_row, x0 : the truth's ZOH pair at the inner rate, p_e row and start state.
    kp, ki, kd, feedforward : float
        Gains (V/m, V/(m s), V s/m) and :math:`M/k`.
    phi1_tip, quantum, coulomb, stick_velocity, input_limit, dt : floats
        As in ``flexbeam_sim_params``.
    strain_gain, strain_unit, strain_row : optional
        C4's strain term :math:`-k_g g\,\mathrm{sgn}(\dot p_b) \int |\dot p_b| g`, with
        :math:`g = \varepsilon / ` ``strain_unit`` and :math:`\varepsilon = ` ``strain_row @ x``
        (``strain_gain = 0``: none).
    """

    def __init__(self, *, Ad, Bd, tip_row, x0, kp, ki, kd, feedforward, phi1_tip, quantum,
                 coulomb, stick_velocity, input_limit, dt, strain_gain=0.0, strain_unit=1.0,
                 strain_row=None):
        self._lib = load_library()
        n = len(x0)
        if not 4 <= n <= MAX_STATES:
            raise RuntimeError_(f"PID loop sizes: truth {n}")
        if strain_gain != 0 and (strain_row is None or not strain_unit > 0):
            raise ValueError(f"strain_gain = {strain_gain!r}: needs a strain_row and a "
                             f"strain_unit > 0 (got {strain_unit!r})")
        self.params = _sim_params(
            n_ref=4, Ad=Ad, Bd=Bd, tip_row=tip_row, phi1_tip=phi1_tip, quantum=quantum,
            coulomb=coulomb, stick_velocity=stick_velocity, input_limit=input_limit, dt=dt,
            strain_row=strain_row)
        self.gains = (ctypes.c_double * 6)(float(kp), float(ki), float(kd), float(feedforward),
                                           float(strain_gain), float(strain_unit))
        self.integral = (ctypes.c_double * 2)(0.0, 0.0)
        st = SimState()
        _fill(st.x, x0)
        self.state = st
        self.n = n

    @property
    def x(self) -> np.ndarray:
        return np.array(self.state.x[:self.n])

    def run(self, reference, delta, noise=None) -> tuple[np.ndarray, int]:
        """Run ``len(reference)`` samples (``reference``: steps x 3, p_r, v_r, a_r); returns
        the log (steps x 9, as :class:`FastLoop`) and the OR of the statuses.

        Raises
        ------
        FloatingPointError
            If a command is not finite.
        """
        ref = c_array(reference, "reference", (-1, 3))
        steps = len(ref)
        delta = c_array(delta, "delta", (steps,))
        noise = _noise(noise, steps)
        log = np.zeros((steps, len(SIM_LOG_FIELDS)))
        status = self._lib.flexbeam_pid_run(
            ctypes.byref(self.params), self.gains, self.integral,
            ctypes.byref(self.state), steps, ref.ctypes.data, delta.ctypes.data,
            None if noise is None else noise.ctypes.data, log.ctypes.data)
        if status == _STATUS_BAD_SIZE:
            raise RuntimeError_("flexbeam_pid_run refused the sizes")
        if status & _STATUS_NONFINITE:
            raise FloatingPointError("flexbeam_pid_run: a command is not finite")
        return log, status
