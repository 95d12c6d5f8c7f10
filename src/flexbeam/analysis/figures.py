"""Figures: mode shapes (and, with the closed loop, the paper's figures 5-7 and 10)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..config import CONSTRAINED_OUTPUTS
from ..model.beam import BeamModes

__all__ = ["plot_mode_shapes", "plot_plan", "move_starts", "tip_positions_figure",
           "plot_tip_positions",
           "comparison_figures", "FigureProcess", "figure_process", "envelope", "DPI",
           "FIGURE_WORKERS"]

#: Resolution of the comparison figures (PNG; the SVG is vector).
DPI = 110
#: zlib level of the PNGs (Pillow's default is 6): the same pixels, written about 2x faster,
#: in files about 1.3x larger (docs/paper-notes.md N39, session 10).
PNG_COMPRESS_LEVEL = 1


def _write_figure(fig, path, dpi: int) -> None:
    """Write a figure atomically (a temporary file renamed), in the format of its suffix."""
    from ..files import atomic_write

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fmt = path.suffix.lstrip(".").lower() or "png"
    extra = {"pil_kwargs": {"compress_level": PNG_COMPRESS_LEVEL}} if fmt == "png" else {}
    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format=fmt, dpi=dpi, **extra)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_mode_shapes(modes: BeamModes, path: str | Path, count: int | None = None) -> Path:
    r"""Draw the normalised mode shapes :math:`\varphi_i(x)` of (3), (5) to ``path``.

    The format follows the suffix (``.png``, ``.svg``, ``.pdf``); missing folders are created.
    """
    plt = _pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    k = modes.count if count is None else min(count, modes.count)
    x = np.linspace(0.0, modes.length, 400)
    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    for i in range(k):
        ax.plot(x, modes.shape(i, x), label=(f"mode {i + 1}: $\\beta$={modes.beta[i]:.4f}, "
                                             f"$\\omega$={modes.omega[i]:.1f} rad/s"))
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set_xlabel("position along the beam x (m)")
    ax.set_ylabel(r"$\varphi_i(x)$  (1/$\sqrt{\mathrm{kg}}$)")
    ax.set_title("Normalised mode shapes of the clamped beam with tip mass")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    _write_figure(fig, path, dpi=120)
    plt.close(fig)
    return path


def plot_plan(plan, grid, path: str | Path) -> Path:
    """Plot a time-optimal plan: u_r and the four constrained outputs against X'."""
    plt = _pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    t, y = grid.dense_outputs(plan.x[0], plan.u, per_step=20)
    fig, axes = plt.subplots(5, 1, figsize=(7, 9), sharex=True, constrained_layout=True)
    tu = np.arange(plan.steps + 1) * plan.sample_period
    axes[0].step(tu, np.r_[plan.u, plan.u[-1:] if plan.steps else [0.0]], where="post")
    axes[0].axhline(grid.budget, color="r", ls="--", lw=0.8)
    axes[0].axhline(-grid.budget, color="r", ls="--", lw=0.8)
    axes[0].set_ylabel("$u_r$ (V)")
    units = ["m", "m/s", "m", "m/s"]
    for i, name in enumerate(CONSTRAINED_OUTPUTS):
        ax = axes[i + 1]
        ax.plot(t, y[:, i])
        ax.axhline(grid.raw_upper[i], color="r", ls="--", lw=0.8)
        ax.axhline(grid.raw_lower[i], color="r", ls="--", lw=0.8)
        ax.set_ylabel(f"{name.replace('_', ' ')}\n({units[i]})", fontsize=8)
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title(f"time-optimal reference: t_f = {plan.t_f:.3f} s, status {plan.status}")
    _write_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


COLORS = {"c1": "C0", "c2": "C1", "c3": "C2", "c4": "C3", "zv": "C4", "zvd": "C5", "ruckig": "C6"}
#: Most moves figure 5 zooms on (the first ones of the run).
MAX_ZOOM_PANELS = 4
#: Half-height (m) of figure 5's tracking-error panels.
ERROR_ZOOM = 0.01


def _style(name: str) -> dict:
    """Line style of a controller: its colour; a ``<baseline>_fastest`` tuning is dashed in
    the colour of its baseline."""
    base = name[:-len("_fastest")] if name.endswith("_fastest") else name
    return {"color": COLORS.get(base), "ls": "--" if base != name else "-", "lw": 1}


def _save(fig, out: Path, stem: str) -> list[Path]:
    """Write ``fig`` as PNG, then SVG, each from one draw: the constrained layout is solved
    once, at the PNG's resolution, and kept for both (a second solve would find the same
    positions).

    ``savefig`` draws a figure that has a layout engine twice, the first time with the
    renderer's output switched off, for the layout (and for nothing else: that draw changes
    no position), and it does so for the placeholder engine that ``set_layout_engine("none")``
    leaves too. Here the engine is run by itself, as that first draw runs it (the figure at
    the PNG's dpi, the canvas's Agg renderer), then removed: the PNG and the SVG are the
    bytes they were, in about two thirds of the time (docs/paper-notes.md N39, session 13)."""
    _solve_layout(fig, DPI)
    paths = []
    for ext in ("png", "svg"):
        p = out / f"{stem}.{ext}"
        _write_figure(fig, p, dpi=DPI)
        _freeze_legends(fig)
        paths.append(p)
    return paths


def _solve_layout(fig, dpi: int) -> None:
    """Run ``fig``'s layout engine once at ``dpi`` (as ``savefig`` runs it before it prints),
    then leave the figure without one, so that ``savefig`` draws it only once."""
    engine = fig.get_layout_engine()
    if engine is None:
        return
    saved = fig.dpi
    fig.dpi = dpi
    try:
        engine.execute(fig)
    finally:
        fig.dpi = saved
    fig.set_layout_engine(None)


def _freeze_legends(fig) -> None:
    """Pin each legend placed at ``loc="best"`` where the last draw put it (its lower-left
    corner in axes coordinates): a later draw then does not search the data again."""
    for ax in fig.axes:
        leg = ax.get_legend()
        if leg is None or leg._loc not in (0, "best"):
            continue
        box = leg.get_window_extent().transformed(ax.transAxes.inverted())
        leg.set_loc((float(box.x0), float(box.y0)))


def envelope(t, y, columns: int) -> tuple[np.ndarray, np.ndarray]:
    r"""A trace thinned to ``columns`` bins of consecutive samples, each kept as its minimum
    and its maximum in their order in time (and the first and last samples). Drawn on an
    axis at most ``columns`` pixels wide, the line covers the same pixels as the whole trace:
    in every pixel column it spans the same range. Traces of at most ``4 columns`` samples are
    returned as they are.

    Returns
    -------
    (t, y) : the kept samples (indices increasing).
    """
    t = np.asarray(t)
    y = np.asarray(y)
    n = len(y)
    if n <= 4 * columns:
        return t, y
    k = -(-n // columns)
    rows = -(-n // k)
    pad = np.full(rows * k, y[-1], dtype=float)
    pad[:n] = y
    block = pad.reshape(rows, k)
    base = np.arange(rows) * k
    i_min = np.minimum(base + np.argmin(block, axis=1), n - 1)
    i_max = np.minimum(base + np.argmax(block, axis=1), n - 1)
    idx = np.empty(2 * rows + 2, dtype=np.intp)
    idx[0], idx[-1] = 0, n - 1
    idx[1:-1:2] = np.minimum(i_min, i_max)
    idx[2:-1:2] = np.maximum(i_min, i_max)
    return t[idx], y[idx]


def _columns(fig, share: float) -> int:
    """Bins of :func:`envelope` for an axis spanning ``share`` of the figure's width: two per
    pixel column of the PNG (a bin then never straddles more than two columns)."""
    return max(16, 2 * int(np.ceil(fig.get_figwidth() * DPI * share)))


def move_starts(target) -> np.ndarray:
    """Sample indices where each move begins: 0 and every change of the target (the moves of
    :func:`~flexbeam.analysis.metrics.run_metrics`)."""
    target = np.asarray(target)
    return np.r_[0, np.flatnonzero(np.diff(target) != 0) + 1]


def tip_positions_figure(results: dict, transient: float = 1.5):
    """Figure 5 as a matplotlib figure: the tip positions over the whole run (top) and, below,
    the first ``transient`` s of each move (up to :data:`MAX_ZOOM_PANELS`), the tip position
    and the tracking error :math:`p_e - p_{ed}` within :data:`ERROR_ZOOM` of 0. The zoom axes
    are ``fig.zoom_axes``, one ``(top, bottom)`` pair per move shown."""
    plt = _pyplot()
    first = next(iter(results.values()))
    starts = move_starts(first.log["target"])
    k = min(len(starts), MAX_ZOOM_PANELS)
    fig = plt.figure(figsize=(max(8, 3.2 * k), 9), constrained_layout=True)
    gs = fig.add_gridspec(3, k, height_ratios=[1.0, 1.2, 1.0])
    ax = fig.add_subplot(gs[0, :])
    cols = _columns(fig, 1.0)            # the layout only shrinks the axes
    for name, r in results.items():
        ax.plot(*envelope(r.t, r.log["tip_position"], cols), label=name.upper(),
                **_style(name))
    ax.plot(*envelope(first.t, first.log["target"], cols), "k:", lw=0.8, label="target")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("tip position $p_e$ (m)")
    more = f", the first {k} of {len(starts)} moves" if len(starts) > k else ""
    ax.set_title(f"Fig. 5: tip positions (whole run; below, the first {transient:g} s of each "
                 f"move{more})")
    ax.legend(ncol=6, fontsize=7, loc="center right")
    fig.zoom_axes = []
    for j, i0 in enumerate(starts[:k]):
        t0 = first.t[i0]
        top = fig.add_subplot(gs[1, j])
        bottom = fig.add_subplot(gs[2, j], sharex=top)
        zc = _columns(fig, 1.0 / k)
        for name, r in results.items():
            m = (r.t >= t0) & (r.t <= t0 + transient)
            top.plot(*envelope(r.t[m] - t0, r.log["tip_position"][m], zc), **_style(name))
            bottom.plot(*envelope(r.t[m] - t0, r.log["tip_position"][m] - r.log["target"][m],
                                  zc), **_style(name))
        m = (first.t >= t0) & (first.t <= t0 + transient)
        top.plot(first.t[m] - t0, first.log["target"][m], "k:", lw=0.8)
        top.set_title(f"move {j + 1}: from t = {t0:g} s", fontsize=9)
        bottom.set_ylim(-ERROR_ZOOM, ERROR_ZOOM)
        bottom.axhline(0.0, color="0.6", lw=0.6)
        bottom.set_xlabel("time in the move (s)")
        if j == 0:
            top.set_ylabel("$p_e$ (m)")
            bottom.set_ylabel("$p_e - p_{ed}$ (m)")
        fig.zoom_axes.append((top, bottom))
    return fig


def plot_tip_positions(results: dict, path_stem: Path, transient: float = 1.5) -> list[Path]:
    """Write :func:`tip_positions_figure` as ``path_stem``.png and .svg."""
    plt = _pyplot()
    fig = tip_positions_figure(results, transient)
    paths = _save(fig, Path(path_stem).parent, Path(path_stem).name)
    plt.close(fig)
    return paths


#: Most processes that draw the comparison figures: each figure is drawn, as PNG then SVG, by
#: one of them, forked after the runs so that they read the runs from the parent's memory;
#: only as many as the machine has idle cores (:func:`_idle_cores`), and 1 draws them in the
#: calling process (docs/paper-notes.md N39, session 12).
FIGURE_WORKERS = 2

_JOBS: list = []          # the figures of the pool being run (a forked worker reads its job)


def _run_job(i: int) -> None:
    _JOBS[i]()


def _idle_cores() -> int:
    """Cores not busy by the 1-minute load average, counting this process's own as idle (at
    least 1): 2 on an idle 2-core machine, 1 when other processes keep a core busy (there a
    second process only shares this one's time: measured, N39)."""
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):
        return 1
    return max(1, 1 + int((os.cpu_count() or 1) - load))


def _run_jobs(jobs: list, workers: int) -> None:
    """Call each of ``jobs`` (no arguments, no result), in up to ``workers`` forked processes
    (no more than :func:`_idle_cores`) when the platform forks and this is not a daemonic
    process (a pool's worker), else one after the other here. An exception in a job is raised
    here."""
    import multiprocessing as mp

    workers = min(int(workers), len(jobs), _idle_cores())
    if (workers <= 1 or "fork" not in mp.get_all_start_methods()
            or mp.current_process().daemon):          # a pool's worker may not fork its own
        for fn in jobs:
            fn()
        return
    global _JOBS
    _JOBS = list(jobs)
    try:
        with mp.get_context("fork").Pool(workers) as pool:
            pool.map(_run_job, range(len(jobs)), chunksize=1)
    finally:
        _JOBS = []


def comparison_figures(results: dict, cfg, out: str | Path, transient: float = 1.5, *,
                       workers: int = FIGURE_WORKERS) -> list[Path]:
    """The paper's figures 5 (tip positions, whole run and each move's first ``transient`` s),
    6 (inputs), 7 (deflections) for all controllers, and 10 (C1's constrained outputs against
    X), as PNG and SVG in ``out``. The figures are drawn in up to ``workers`` forked processes
    (:data:`FIGURE_WORKERS`; the same files as drawn here, one after the other, with 1)."""
    _pyplot()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [("fig5_tip_positions",
             lambda: plot_tip_positions(results, out / "fig5_tip_positions", transient))]
    for key, stem, title, unit in (("u", "fig6_inputs", "Fig. 6: control inputs", "u (V)"),
                                   ("tip_deflection", "fig7_deflections",
                                    "Fig. 7: beam deflections", "w(L) (m)")):
        jobs.append((stem, lambda key=key, stem=stem, title=title, unit=unit: _transients_figure(
            results, cfg, out, transient, key, stem, title, unit)))
    if "c1" in results:
        jobs.append(("fig10_c1_constraints",
                     lambda: _constraints_figure(results["c1"], cfg, out, transient)))
    _run_jobs([fn for _, fn in jobs], workers)
    return [out / f"{stem}.{ext}" for stem, _ in jobs for ext in ("png", "svg")]


def _transients_figure(results: dict, cfg, out: Path, transient: float, key: str, stem: str,
                       title: str, unit: str) -> None:
    """Figure 6 (``key = "u"``) or 7 (``"tip_deflection"``): every controller's first
    ``transient`` s, with the input limit or the deflection bounds of X."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4), constrained_layout=True)
    cols = _columns(fig, 1.0)
    for name, r in results.items():
        m = r.t <= transient
        ax.plot(*envelope(r.t[m], r.log[key][m], cols), label=name.upper(), **_style(name))
    if key == "tip_deflection":
        lo, hi = cfg.constraints.state.bounds("tip_deflection")
        ax.axhline(lo, color="r", ls="--", lw=0.8)
        ax.axhline(hi, color="r", ls="--", lw=0.8, label="X")
    else:
        ax.axhline(cfg.stage.input_limit, color="r", ls="--", lw=0.8, label="$u_M$")
        ax.axhline(-cfg.stage.input_limit, color="r", ls="--", lw=0.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(unit)
    ax.set_title(title + " (transient)")
    ax.legend(ncol=5, fontsize=7)
    _save(fig, out, stem)
    plt.close(fig)


def _constraints_figure(r, cfg, out: Path, transient: float) -> None:
    """Figure 10: C1's four constrained outputs over the first ``transient`` s, with X and X'."""
    plt = _pyplot()
    m = r.t <= transient
    fig, axes = plt.subplots(4, 1, figsize=(8, 8), sharex=True, constrained_layout=True)
    units = ["m", "m/s", "m", "m/s"]
    for ax, k, unit in zip(axes, CONSTRAINED_OUTPUTS, units):
        ax.plot(*envelope(r.t[m], r.log[k][m], _columns(fig, 1.0)), color="C0", lw=1)
        lo, hi = cfg.constraints.state.bounds(k)
        plo, phi = cfg.constraints.reference.bounds(k)
        ax.axhline(lo, color="r", ls="--", lw=0.8)
        ax.axhline(hi, color="r", ls="--", lw=0.8)
        ax.axhline(plo, color="orange", ls=":", lw=0.8)
        ax.axhline(phi, color="orange", ls=":", lw=0.8)
        ax.set_ylabel(f"{k.replace('_', ' ')}\n({unit})", fontsize=8)
    axes[0].set_title("Fig. 10: C1's constrained outputs, X (red) and X' (orange)")
    axes[-1].set_xlabel("time (s)")
    _save(fig, out, "fig10_c1_constraints")
    plt.close(fig)


#: The log columns the comparison figures read, of every run and (``_FIGURE_C1_LOG``) of C1's.
_FIGURE_LOG = ("tip_position", "target", "u", "tip_deflection")
_FIGURE_C1_LOG = _FIGURE_LOG + tuple(k for k in CONSTRAINED_OUTPUTS if k not in _FIGURE_LOG)


class _Run:
    """What :func:`comparison_figures` reads of a run (``t`` and some ``log`` columns), as a
    :class:`FigureProcess` receives it."""

    __slots__ = ("t", "log")

    def __init__(self, t, log):
        self.t, self.log = t, log


def _figure_runs(results: dict) -> tuple[dict, list]:
    """The columns of ``results`` the figures read: ``(runs, arrays)``, ``runs`` name ->
    ``(index of t, {column: index})`` into ``arrays``, in which an array with the bits of one
    already listed (the runs' common time axis, their common target) is listed once."""
    arrays: list = []
    listed: dict = {}              # dtype, shape and the first and last elements -> indices

    def bits(a):                   # the same bytes, as unsigned integers (no copy)
        return a.view(f"u{a.itemsize}") if a.itemsize in (1, 2, 4, 8) else \
            np.ascontiguousarray(a).view(np.uint8)

    def index(a):
        a = np.asarray(a)
        b = bits(a).reshape(-1)
        key = (a.dtype.str, a.shape) + ((int(b[0]), int(b[-1])) if b.size else ())
        for i in listed.get(key, ()):
            if np.array_equal(b, bits(arrays[i]).reshape(-1)):
                return i
        listed.setdefault(key, []).append(len(arrays))
        arrays.append(a)
        return len(arrays) - 1

    runs = {name: (index(r.t), {k: index(r.log[k])
                                for k in (_FIGURE_C1_LOG if name == "c1" else _FIGURE_LOG)
                                if k in r.log})
            for name, r in results.items()}
    return runs, arrays


def _send_runs(conn, pid: int, results: dict) -> None:
    """Send the runs' columns (:func:`_figure_runs`) to process ``pid``: the arrays' bytes in
    an anonymous shared file (``memfd``, its descriptor passed over ``conn``), their layout
    pickled: one copy, about 0.05 s of CPU for the 42 MB of a 30 s comparison (pickled
    through the pipe, in 64 kB pieces with a wake-up of the reader each, the hand-over was
    1.35-1.52 s of wall at load 4; docs/paper-notes.md N39, session 14)."""
    import mmap
    from multiprocessing.reduction import send_handle

    runs, arrays = _figure_runs(results)
    layout, size = [], 0
    for a in arrays:
        layout.append((size, a.dtype.str, a.shape))
        size += -(-max(a.nbytes, 1) // 64) * 64
    fd = os.memfd_create("flexbeam-figures", getattr(os, "MFD_CLOEXEC", 0))
    try:
        os.ftruncate(fd, max(size, 1))
        with mmap.mmap(fd, max(size, 1)) as mm:
            for a, (offset, dtype, shape) in zip(arrays, layout):
                np.frombuffer(mm, dtype=dtype, count=a.size, offset=offset).reshape(shape)[...] = a
        conn.send((runs, layout, size))
        send_handle(conn, fd, pid)
    finally:
        os.close(fd)


def _receive_runs(conn) -> dict:
    """The runs sent by :func:`_send_runs`, as :class:`_Run` over read-only views of the
    shared file."""
    import mmap
    from multiprocessing.reduction import recv_handle

    runs, layout, size = conn.recv()
    fd = recv_handle(conn)
    try:
        mm = mmap.mmap(fd, max(size, 1), prot=mmap.PROT_READ)
    finally:
        os.close(fd)
    arrays = [np.frombuffer(mm, dtype=dtype, count=int(np.prod(shape, dtype=np.int64)),
                            offset=offset).reshape(shape) for offset, dtype, shape in layout]
    return {name: _Run(arrays[it], {k: arrays[i] for k, i in log.items()})
            for name, (it, log) in runs.items()}


def _figure_process_main(conn, parent_end, cfg, out, transient, workers) -> None:
    """The forked figure process: import matplotlib, then draw the runs it receives."""
    import signal

    parent_end.close()           # else the parent's close would not end this one's recv
    signal.signal(signal.SIGINT, signal.SIG_IGN)       # the parent's Ctrl-C closes the pipe
    try:
        _pyplot()
        runs = _receive_runs(conn)
    except (EOFError, OSError):                        # the parent gave up (an error, Ctrl-C)
        return
    try:
        reply = ("ok", comparison_figures(runs, cfg, out, transient, workers=workers))
    except BaseException as exc:                       # raised again in the parent
        reply = ("error", exc)
    try:
        conn.send(reply)
    except (OSError, ValueError):
        pass
    except Exception:                                  # an exception that does not pickle
        conn.send(("error", RuntimeError(f"{type(reply[1]).__name__}: {reply[1]}")))


class FigureProcess:
    """The comparison figures drawn by a process forked now, before the runs: it imports
    matplotlib while this process runs the controllers, then draws the runs it is sent with
    :func:`comparison_figures` (the same files, from the same code). Close it (or use it as a
    context manager) in every case: an unsent process then exits without drawing.

    Parameters
    ----------
    cfg : Config
    out : path
        The folder of the figures.
    transient : float
    workers : int
        As in :func:`comparison_figures` (the figure process forks its own pool on idle cores).
    """

    def __init__(self, cfg, out, transient: float = 1.5, *, workers: int = FIGURE_WORKERS):
        import multiprocessing as mp

        ctx = mp.get_context("fork")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_figure_process_main, name="flexbeam-figures",
                                 args=(child, self._conn, cfg, Path(out), transient,
                                       workers))
        self._proc.start()
        child.close()
        self._sent = False

    def send(self, results: dict) -> None:
        """Hand the runs over (:func:`_send_runs`); the process starts drawing."""
        if self._sent:
            raise RuntimeError("FigureProcess.send: the runs were sent already")
        self._sent = True
        _send_runs(self._conn, self._proc.pid, results)

    def wait(self) -> list[Path]:
        """The figure files, once written; the figure process's exception is raised here."""
        if not self._sent:
            raise RuntimeError("FigureProcess.wait: no runs were sent")
        try:
            status, value = self._conn.recv()
        except (EOFError, ConnectionResetError):
            self.close()
            raise RuntimeError(f"the figure process exited with code {self._proc.exitcode} "
                               "before it wrote the figures") from None
        self.close()
        if status != "ok":
            raise value
        return value

    def draw(self, results: dict) -> list[Path]:
        """:meth:`send`, then :meth:`wait`."""
        self.send(results)
        return self.wait()

    def close(self) -> None:
        """Close the pipe and reap the process (one that has not been sent runs exits)."""
        if self._conn is not None:
            self._conn.close()
            self._conn = None
            self._proc.join()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def figure_process(cfg, out, transient: float = 1.5, *, workers: int = FIGURE_WORKERS):
    """A started :class:`FigureProcess` when a core is idle besides this process's
    (:func:`_idle_cores`; under load a second process only shares this one's time, and the
    hand-over costs about 0.05 s: measured, docs/paper-notes.md N39, session 14), this platform
    forks and shares anonymous files (``os.memfd_create``, Linux) and this process may fork
    (not a pool's daemonic worker); else None (draw with :func:`comparison_figures`)."""
    import multiprocessing as mp

    if ("fork" not in mp.get_all_start_methods() or not hasattr(os, "memfd_create")
            or mp.current_process().daemon or _idle_cores() < 2):
        return None
    return FigureProcess(cfg, out, transient, workers=workers)
