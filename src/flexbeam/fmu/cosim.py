"""A small co-simulation master (FMPy): the controller FMU and the plant FMU in one loop at the inner rate."""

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
    except ImportError:
        raise ImportError("the FMU master needs FMPy: pip install 'flexbeam[fmu]'") from None
    return fmpy, FMU2Slave


def open_fmu(path: str | Path, name: str):
    """Extract and instantiate a co-simulation FMU with FMPy.

    Returns
    -------
    slave : fmpy.fmi2.FMU2Slave
        Instantiated.
    refs : dict
        Variable name -> value reference.
    folder : str
        The extraction folder (remove it after ``slave.freeInstance()``).
    step : float
        The model description's default step size (s).
    """
    fmpy, FMU2Slave = _fmpy()
    md = fmpy.read_model_description(str(path))
    folder = fmpy.extract(str(path))
    try:
        slave = FMU2Slave(guid=md.guid, unzipDirectory=folder,
                          modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        slave.instantiate()
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    refs = {v.name: v.valueReference for v in md.modelVariables}
    return slave, refs, folder, float(md.defaultExperiment.stepSize)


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
        for s in (c, p):
            s.setupExperiment(startTime=0.0)
            s.enterInitializationMode()
        p.setReal([pr["start_position"]], [float(start_position)])
        p.exitInitializationMode()
        y = p.getReal(meas_refs)
        c.setReal(c_in, [y[0], y[1], float(target(0.0))])
        c.exitInitializationMode()
        for k in range(n):
            t = k * dt
            y = p.getReal(meas_refs)
            p_ed = float(target(t))
            c.setReal(c_in, [y[0], y[1], p_ed])
            out = c.getReal(c_out)
            ints = c.getInteger(c_int)
            p.setReal(p_in, [out[0], float(d[k])])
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
