"""An independent estimate of the modal frequencies: N4SID (the ``nfoursid`` package)."""

from __future__ import annotations

import numpy as np

from .log import RigLog

__all__ = ["n4sid_modes"]


def n4sid_modes(log: RigLog, modes: int, rate: float = 600.0, block_rows: int = 16
                ) -> tuple[np.ndarray, np.ndarray]:
    r"""Frequencies and damping ratios of the ``modes`` lightest-damped pole pairs of an
    N4SID model (``nfoursid``) from the base position to the tip deflection.

    The averaged periods of the log are averaged sample by sample (synchronous averaging:
    one period with the noise down by the square root of their number; the excitation is
    periodic and the response in steady state), decimated to about ``rate`` Hz (zero-phase
    FIR), and a model of order :math:`2N+2` is identified with
    ``block_rows`` block rows, and its discrete poles :math:`z` are mapped to
    :math:`s = \ln z \cdot \text{rate}`; :math:`\omega = |s|`, :math:`\zeta = -\Re s/|s|`.
    A method that shares nothing with the frequency-domain fit (time domain, no FRF, no
    starting values).

    ``nfoursid`` forms full SVD factors of size samples x samples: one period at 600 Hz
    (10^4 samples, 0.8 GB) is about its limit.

    Requires the ``identify`` extra (``pip install 'flexbeam[identify]'``).
    """
    try:
        import pandas as pd
        from nfoursid.nfoursid import NFourSID
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("n4sid_modes needs nfoursid: pip install 'flexbeam[identify]'") \
            from exc
    from scipy.signal import decimate

    q = max(1, int(log.sample_rate // rate))
    P, m, a0 = log.period_samples, log.periods, log.analysis_start
    base = log.base_position - log.p_ref         # without the carrier (as the FRF)
    p = base[a0:a0 + m * P].reshape(m, P).mean(axis=0)
    w = log.tip_deflection[a0:a0 + m * P].reshape(m, P).mean(axis=0)
    p, w = p - p.mean(), w - w.mean()
    if q > 1:
        p = decimate(p, q, ftype="fir", zero_phase=True)
        w = decimate(w, q, ftype="fir", zero_phase=True)
    fs = log.sample_rate / q
    sp, sw = np.std(p), np.std(w)
    df = pd.DataFrame({"p": p / sp, "w": w / sw})
    model = NFourSID(df, output_columns=["w"], input_columns=["p"], num_block_rows=block_rows)
    model.subspace_identification()
    ss, _ = model.system_identification(rank=2 * modes + 2)
    z = np.linalg.eigvals(ss.a)
    z = z[np.imag(z) > 0]
    s = np.log(z) * fs
    om, ze = np.abs(s), -np.real(s) / np.abs(s)
    keep = np.argsort(ze)[:modes]
    order = np.argsort(om[keep])
    return om[keep][order], ze[keep][order]
