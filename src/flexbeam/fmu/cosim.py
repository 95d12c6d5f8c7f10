"""A small co-simulation master (FMPy): the controller FMU and the plant FMU in one loop at the inner rate (FMI 2.0 or 3.0)."""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

__all__ = ["CoSimulation", "cosimulate", "open_fmu"]


@dataclass
class CoSimulation:
    """The samples of :func:`cosimulate`, one row per communication point :math:`t_k`.

    Attributes
    ----------
    t : ndarray
        Sample times (s).
    log : dict of ndarray
        The controller's outputs (``u``, ``u_r``, ``V_over_c2``, ``reference_base_position``,
        ``status``, ``outer_status``, ``outer_action``), the plant's (``tip_deflection``,
        ``base_position`` measured; ``true_tip_position``, ``true_tip_deflection``,
        ``true_tip_deflection_rate``, ``true_base_position``, ``true_base_velocity``), the
        ``target`` and the ``disturbance`` given.
    """

    t: np.ndarray
    log: dict


def _fmpy():
    try:
        import fmpy
        from fmpy.fmi2 import FMU2Slave
        from fmpy.fmi3 import FMU3Slave
    except ImportError:
        raise ImportError("the FMU master needs FMPy: pip install 'flexbeam[fmu]'") from None
    return fmpy, {"2.0": FMU2Slave, "3.0": FMU3Slave}


def open_fmu(path: str | Path, name: str):
    """Extract and instantiate a co-simulation FMU (FMI 2.0 or 3.0) with FMPy.

    Returns
    -------
    slave : fmpy.fmi2.FMU2Slave or fmpy.fmi3.FMU3Slave
        Instantiated.
    refs : dict
        Variable name -> value reference.
    folder : str
        The extraction folder (remove it after ``slave.freeInstance()``).
    step : float
        The model description's default step size (s).
    """
    fmpy, slaves = _fmpy()
    md = fmpy.read_model_description(str(path))
    if md.fmiVersion not in slaves:
        raise ValueError(f"{path}: fmiVersion {md.fmiVersion!r}: must be 2.0 or 3.0")
    folder = fmpy.extract(str(path))
    try:
        slave = slaves[md.fmiVersion](guid=md.guid, unzipDirectory=folder,
                                      modelIdentifier=md.coSimulation.modelIdentifier,
                                      instanceName=name)
        slave.instantiate()
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    refs = {v.name: v.valueReference for v in md.modelVariables}
    return slave, refs, folder, float(md.defaultExperiment.stepSize)


class _Calls:
    """The calls of :func:`cosimulate` on one slave, whatever its FMI version."""

    def __init__(self, slave):
        from fmpy.fmi3 import FMU3Slave

        self.slave = slave
        self.fmi3 = isinstance(slave, FMU3Slave)
        self.set_real = slave.setFloat64 if self.fmi3 else slave.setReal
        self.get_real = slave.getFloat64 if self.fmi3 else slave.getReal
        self.get_integer = slave.getInt32 if self.fmi3 else slave.getInteger

    def enter_initialization(self) -> None:
        if self.fmi3:
            self.slave.enterInitializationMode(startTime=0.0)
        else:
            self.slave.setupExperiment(startTime=0.0)
            self.slave.enterInitializationMode()


_CONTROLLER_REALS = ("u", "u_r", "V_over_c2", "reference_base_position")
_CONTROLLER_INTEGERS = ("status", "outer_status", "outer_action")
_PLANT_OUTPUTS = ("tip_deflection", "base_position", "true_tip_position", "true_tip_deflection",
                  "true_tip_deflection_rate", "true_base_position", "true_base_velocity")


def cosimulate(controller: str | Path, plant: str | Path, *, duration: float,
               target: Callable[[float], float], disturbance=0.0,
               start_position: float = 0.0) -> CoSimulation:
    r"""Couple the controller FMU and the plant FMU at the inner rate with FMPy.

    At each communication point :math:`t_k = k\,\Delta t`: the plant's measured outputs
    :math:`(w, p_b)` and the target :math:`p_{ed}(t_k)` go to the controller, its output
    :math:`u_k` (a direct feedthrough) and the disturbance :math:`\Delta'_k` to the plant, then
    both step :math:`\Delta t` (the plant holds :math:`S(u_k) + \Delta'_k` over the step).

    Parameters
    ----------
    controller, plant : path
        ``flexbeam fmu controller`` and ``flexbeam fmu plant`` outputs.
    duration : float
        Seconds (rounded to whole samples).
    target : callable
        :math:`p_{ed}(t)` (m).
    disturbance : float or array
        :math:`\Delta'` (V): a constant, or one value per sample.
    start_position : float
        The plant's ``start_position`` (m); the controller's reference starts at rest at the
        measured base position.
    """
    if not duration > 0:
        raise ValueError(f"duration = {duration!r}: must be > 0")
    c, cr, cdir, dt = open_fmu(controller, "controller")
    try:
        p, pr, pdir, dt_plant = open_fmu(plant, "plant")
    except BaseException:
        c.freeInstance()
        shutil.rmtree(cdir, ignore_errors=True)
        raise
    try:
        if abs(dt - dt_plant) > 1e-12 * dt:
            raise ValueError(f"the controller's step {dt!r} s and the plant's {dt_plant!r} s "
                             "differ: the FMUs were built from different configs")
        n = int(round(duration / dt))
        d = np.broadcast_to(np.asarray(disturbance, dtype=float), (n,)) \
            if np.ndim(disturbance) == 0 else np.asarray(disturbance, dtype=float)[:n]
        if len(d) != n:
            raise ValueError(f"disturbance: {len(d)} values, must be one per sample ({n})")
        log = {k: np.empty(n) for k in _CONTROLLER_REALS + _PLANT_OUTPUTS
               + ("target", "disturbance")}
        log.update({k: np.empty(n, dtype=int) for k in _CONTROLLER_INTEGERS})
        meas_refs = [pr[k] for k in _PLANT_OUTPUTS]
        c_in = [cr["tip_deflection"], cr["base_position"], cr["target"]]
        c_out = [cr[k] for k in _CONTROLLER_REALS]
        c_int = [cr[k] for k in _CONTROLLER_INTEGERS]
        p_in = [pr["u"], pr["disturbance"]]
        cc, pc = _Calls(c), _Calls(p)
        for s in (cc, pc):
            s.enter_initialization()
        pc.set_real([pr["start_position"]], [float(start_position)])
        p.exitInitializationMode()
        y = pc.get_real(meas_refs)
        cc.set_real(c_in, [y[0], y[1], float(target(0.0))])
        c.exitInitializationMode()
        for k in range(n):
            t = k * dt
            y = pc.get_real(meas_refs)
            p_ed = float(target(t))
            cc.set_real(c_in, [y[0], y[1], p_ed])
            out = cc.get_real(c_out)
            ints = cc.get_integer(c_int)
            pc.set_real(p_in, [out[0], float(d[k])])
            for name, v in zip(_PLANT_OUTPUTS, y):
                log[name][k] = v
            for name, v in zip(_CONTROLLER_REALS, out):
                log[name][k] = v
            for name, v in zip(_CONTROLLER_INTEGERS, ints):
                log[name][k] = v
            log["target"][k] = p_ed
            log["disturbance"][k] = d[k]
            c.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
            p.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
        for s in (c, p):
            s.terminate()
    finally:
        for s, folder in ((c, cdir), (p, pdir)):
            try:
                s.freeInstance()
            finally:
                shutil.rmtree(folder, ignore_errors=True)
    return CoSimulation(t=dt * np.arange(n), log=log)
