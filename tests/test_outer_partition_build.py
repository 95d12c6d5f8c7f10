"""The complete law's build in rounds (workers, checkpoints) and its exact base-position rows."""

import json
import zipfile

import numpy as np
import pytest

from flexbeam import runtime
from flexbeam.outer.law import ExplicitLaw, LawFileError, _digest, base_limits_hold
from flexbeam.outer.law_check import check_explicit_law
from flexbeam.outer.mpqp import _plan_map, _prune, relaxed_planner
from flexbeam.outer.partition import _Layer, build_complete_law
from flexbeam.outer.setup import planner_for
from test_campaign import dask_cluster  # noqa: F401  (the fixture: a scheduler, two workers)


@pytest.fixture(scope="module")
def planner(hiwin):
    p, _ = planner_for(hiwin, sample_period=hiwin.outer.period)
    return p


@pytest.fixture(scope="module")
def small(planner):
    """The complete law of the default config on 1 % of the box (52 regions, about 1 s)."""
    return build_complete_law(planner, box_scale=0.01, seed=0)


def _same(a, b):
    fa, fb = a.flat(), b.flat()
    assert fa.keys() == fb.keys()
    for k in fa:
        np.testing.assert_array_equal(fa[k], fb[k], err_msg=k)
    assert [r.active for r in a.regions] == [r.active for r in b.regions]


def test_workers_do_not_change_the_partition(planner, small):
    """Two worker processes give the regions (arrays, order, active sets) of one."""
    two = build_complete_law(planner, box_scale=0.01, seed=0, workers=2)
    assert two.meta["workers"] == 2 and two.meta["complete"]
    assert two.meta["rounds"] == small.meta["rounds"] >= 2
    _same(small, two)
    with pytest.raises(ValueError, match="workers"):
        build_complete_law(planner, box_scale=0.01, workers=0)


def test_interrupted_build_resumes_to_the_same_partition(planner, small, tmp_path):
    """A build stopped after a few rounds (its state in the checkpoint) and resumed, with one
    worker or two, gives the partition of the uninterrupted build; a checkpoint of another
    box or a corrupt one is refused, naming the file."""
    ck = tmp_path / "build.ckpt"
    cut = build_complete_law(planner, box_scale=0.01, seed=0, max_regions=20,
                             checkpoint=ck, checkpoint_interval_s=0.0)
    assert cut.meta["stopped"] == "max_regions" and len(cut.regions) == 20
    assert ck.exists()
    saved = ck.read_bytes()
    resumed = build_complete_law(planner, box_scale=0.01, seed=0, checkpoint=ck)
    assert resumed.meta["resumed"] and resumed.meta["complete"]
    _same(small, resumed)
    ck.write_bytes(saved)
    again = build_complete_law(planner, box_scale=0.01, seed=0, checkpoint=ck, workers=2)
    _same(small, again)
    # the finished checkpoint: nothing left, the same law at once
    done = build_complete_law(planner, box_scale=0.01, seed=0, checkpoint=ck)
    assert done.meta["rounds"] == small.meta["rounds"]
    _same(small, done)
    with pytest.raises(ValueError, match="another build: lower"):
        build_complete_law(planner, box_scale=0.02, seed=0, checkpoint=ck)
    ck.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not readable as a checkpoint"):
        build_complete_law(planner, box_scale=0.01, seed=0, checkpoint=ck)


def test_exact_base_rows_leave_nothing_refused(planner, small):
    """Where the online problem is feasible, every point is located: no point in a region is
    refused by the base limits (the region-wide ranges of version 3 refused 10 of 2000 on
    this box, N35), and the law's input is the online one."""
    res = check_explicit_law(small, planner, samples=400, seed=1)
    assert res.feasible >= 390, res
    assert res.outside == 0 and res.refused_base_limits == 0 and res.not_in_partition == 0
    assert res.max_deviation <= 1e-6 and res.same_time == 1.0


def _base_positions_online(planner, relaxed, x, target):
    """The base positions (relative to the target) at every sub-step of the relaxed online
    plan from ``x`` (an independent path: the online solver's inputs and the condensed rows,
    not the law's plan map)."""
    relaxed.reset()
    plan = relaxed.solve(x, target)
    u = np.asarray(plan.u, float)
    c = relaxed.condensed(len(u))
    r = len(u) * c.rows_per_step
    base = (np.arange(r) % planner.grid.H.shape[0]) == 2
    y = c.R[:r, :len(u)][base] @ u + c.O[:r][base] @ x
    return y - target, len(u)


def test_base_rows_decide_the_limits_as_the_online_plan(planner, small):
    """At points of the regions with targets near both limits, the exact check (Python and
    C) accepts iff the base positions of the relaxed online plan stay in the limits, and the
    kept rows give the same extremes as all the plan's rows (the dominance pruning)."""
    law = small
    relaxed = relaxed_planner(planner)
    c = runtime.PwaLaw(law.flat())
    g = planner.grid
    lo_b, hi_b = law.base_lower, law.base_upper
    rng = np.random.default_rng(4)
    decided = {True: 0, False: 0}
    for k in range(120):
        i = int(rng.integers(len(law.regions)))
        r = law.regions[i]
        verts = _prune(r.A, r.b, law.lower, law.upper)[4]
        theta = rng.dirichlet(np.ones(len(verts))) @ verts
        y, N = _base_positions_online(planner, relaxed, theta, 0.0)
        if N != r.horizon:
            continue
        # every row of the plan (the law's plan map, not pruned) against the kept rows
        ly = _Layer(relaxed, r.horizon, 4)
        U = _plan_map(ly.G, ly.w, ly.S, ly.E, ly.F, list(r.active))[0]
        full = ly.Rb @ U[:, 0] + (ly.Rb @ U[:, 1:] + ly.Ob) @ theta
        kept = r.base_rows[:, 0] + r.base_rows[:, 1:] @ theta
        assert abs(full.max() - kept.max()) <= 1e-12 and abs(full.min() - kept.min()) <= 1e-12
        np.testing.assert_allclose(np.sort(full), np.sort(y), atol=1e-9)
        # targets that put the plan's extreme just inside / outside a limit
        for target in (lo_b - y.min() + 1e-7, lo_b - y.min() - 1e-7,
                       hi_b - y.max() - 1e-7, hi_b - y.max() + 1e-7,
                       rng.uniform(lo_b, hi_b)):
            truth = bool(np.all((lo_b <= target + y) & (target + y <= hi_b)))
            x = theta.copy()
            x[2] += target
            assert base_limits_hold(r, x[2], target, lo_b, hi_b, theta=theta) == truth
            u, region, status = c.evaluate(x, target)
            py_u, py_region = law.evaluate(x, target)
            assert region == py_region and abs(u - py_u) <= 1e-12 * (1 + abs(u))
            # the located region has the online horizon, so the online plan: its base rows
            assert (region >= 0) == truth, (i, region, target, truth)
            decided[truth] += 1
    assert decided[True] >= 100 and decided[False] >= 100, decided
    assert (g.lower[2], g.upper[2]) == (lo_b, hi_b)        # the limits of the online problem


def test_version_3_law_files_still_load_and_check_the_ranges(small, tmp_path):
    """A law file of format version 3 (no base rows) loads; its regions check the base limits
    with the region-wide ranges, in Python and in C, as before."""
    path = small.save(tmp_path / "v4.npz")
    with np.load(path) as d:
        arrays = {k: d[k] for k in d.files if k not in ("meta", "base_start", "base_rows")}
        meta = json.loads(bytes(d["meta"]).decode())
    meta["format_version"] = 3
    meta["content_sha256"] = _digest(arrays)
    old = tmp_path / "v3.npz"
    np.savez_compressed(old, meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
                        **arrays)
    law = ExplicitLaw.load(old)
    assert all(r.base_rows is None for r in law.regions)
    c = runtime.PwaLaw(law.flat())
    rng = np.random.default_rng(3)
    ranges_refused = 0
    for _ in range(2000):
        theta = rng.uniform(law.lower, law.upper)
        target = rng.uniform(law.base_lower, law.base_upper)
        x = theta.copy()
        x[2] += target
        u, region, _ = c.evaluate(x, target)
        py_u, py_region = law.evaluate(x, target)
        assert region == py_region and abs(u - py_u) <= 1e-12 * (1 + abs(u))
        exact_u, exact_region = small.evaluate(x, target)
        if exact_region >= 0 and region < 0:
            ranges_refused += 1
        assert region < 0 or region == exact_region          # the ranges never accept more
    assert ranges_refused >= 1                 # ... and refuse some that the rows accept
    with zipfile.ZipFile(path) as z:
        assert "base_rows.npy" in z.namelist()


def test_c_refuses_inconsistent_base_rows(small):
    """flexbeam_pwa_check refuses base offsets that fall or overrun, and non-finite rows."""
    f = small.flat()
    bad = dict(f, base_start=f["base_start"].copy())
    bad["base_start"][1], bad["base_start"][2] = bad["base_start"][2], bad["base_start"][1]
    if bad["base_start"][1] == bad["base_start"][2]:
        bad["base_start"][1] += 1
    with pytest.raises(ValueError, match="flexbeam_pwa_check"):
        runtime.PwaLaw(bad)
    bad = dict(f, base_rows=f["base_rows"].copy())
    bad["base_rows"][3, 1] = np.nan
    with pytest.raises(ValueError, match="flexbeam_pwa_check"):
        runtime.PwaLaw(bad)
    bad = dict(f, base_start=np.r_[f["base_start"][:-1], f["base_start"][-1] + 1])
    with pytest.raises(ValueError, match="flexbeam_pwa_check"):
        runtime.PwaLaw(bad)


def test_law_file_refuses_inconsistent_base_rows(small, tmp_path):
    """The loader names base_start when its offsets do not rise to the rows of base_rows."""
    path = small.save(tmp_path / "law.npz")
    with np.load(path) as d:
        arrays = {k: d[k] for k in d.files if k != "meta"}
        meta = json.loads(bytes(d["meta"]).decode())
    arrays["base_start"] = arrays["base_start"][::-1].copy()
    meta["content_sha256"] = _digest(arrays)
    np.savez_compressed(path, meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
                        **arrays)
    with pytest.raises(LawFileError, match="base_start"):
        ExplicitLaw.load(path)


@pytest.mark.slow
def test_base_rows_close_the_refusals_of_the_ranges(planner, small):
    """N35's check of the 1 % law (2000 points, seed 1): with the region-wide ranges 10
    feasible points were refused by the base limits; with the exact rows none is."""
    from dataclasses import replace

    res = check_explicit_law(small, planner, samples=2000, seed=1)
    assert res.feasible == 1990 and res.located == 1990 and res.refused_base_limits == 0, res
    ranges = ExplicitLaw(regions=[replace(r, base_rows=None) for r in small.regions],
                         lower=small.lower, upper=small.upper,
                         sample_period=small.sample_period, budget=small.budget,
                         base_lower=small.base_lower, base_upper=small.base_upper,
                         meta=small.meta, tree=small.tree)
    old = check_explicit_law(ranges, planner, samples=2000, seed=1)
    assert old.refused_base_limits == 10 and old.not_in_partition == 0, old


def test_cli_build_complete_with_workers_and_a_checkpoint(tmp_path):
    """`explicit build --complete --workers 2 --checkpoint FILE` builds and, run again, resumes
    from the finished checkpoint; --workers without --complete exits 2 naming the option."""
    import subprocess
    import sys

    from conftest import CONFIGS

    out, ck = tmp_path / "law.npz", tmp_path / "law.ckpt"
    cmd = [sys.executable, "-m", "flexbeam.cli", "explicit", "build", str(CONFIGS / "hiwin-switching.toml"),
           "--complete", "--box-scale", "0.01", "--survey", "0", "--out", str(out)]
    r = subprocess.run(cmd + ["--workers", "2", "--checkpoint", str(ck)], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "on 2 worker(s)" in r.stdout and "partition: complete" in r.stdout and ck.exists()
    first = ExplicitLaw.load(out)
    r = subprocess.run(cmd + ["--checkpoint", str(ck)], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0 and "resumed from the checkpoint" in r.stdout, r.stdout + r.stderr
    _same(first, ExplicitLaw.load(out))
    r = subprocess.run(cmd[:-7] + ["--workers", "2", "--out", str(out)], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 2 and "--workers" in r.stderr and "Traceback" not in r.stderr
    # --no-reflect: both halves explored, the same number of regions; the reflected build's
    # checkpoint is refused for it, naming the item
    r = subprocess.run(cmd + ["--no-reflect", "--checkpoint", str(ck)], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 2 and "reflect" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run(cmd + ["--no-reflect"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    direct = ExplicitLaw.load(out)
    assert first.meta["reflect"] and not direct.meta["reflect"]
    assert len(direct.regions) == len(first.regions) and direct.meta["complete"]


def test_dask_scheduler_gives_the_local_partition(planner, small, dask_cluster):
    """The rounds' tasks on a Dask scheduler (two single-threaded workers) give the regions of
    the local build."""
    addr, _ = dask_cluster
    remote = build_complete_law(planner, box_scale=0.01, seed=0, scheduler=addr)
    assert remote.meta["workers"] == addr and remote.meta["complete"]
    _same(small, remote)


def test_plan_tails_of_the_complete_law(planner, small):
    """Every region of the 1 % law gives its plan's tail (its active set is that of the
    builder's unit terminal rows; with the raw rows region 48 was refused as ill-conditioned),
    and the tail is the relaxed online plan's inputs after the first."""
    from flexbeam.outer.mpqp import plan_tails

    tails = plan_tails(small, planner)
    assert len(tails) == len(small.regions)
    relaxed = relaxed_planner(planner)
    rng = np.random.default_rng(8)
    compared = 0
    for i in rng.choice(len(small.regions), 15, replace=False):
        r = small.regions[i]
        verts = _prune(r.A, r.b, small.lower, small.upper)[4]
        theta = rng.dirichlet(np.ones(len(verts))) @ verts
        relaxed.reset()
        plan = relaxed.solve(theta, 0.0)
        if plan.steps != r.horizon:
            continue
        tail = tails[i][:, 0] + tails[i][:, 1:] @ theta
        np.testing.assert_allclose(tail, plan.u[1:], atol=1e-6)
        compared += 1
    assert compared >= 10, compared


def _rows_match(P, Q, tol, relative=True):
    """Every row of P has a row of Q within tol (relative to the row's norm, or to the
    largest entry), and back."""
    if P.shape != Q.shape:
        return False
    if relative:
        P = P / np.maximum(np.linalg.norm(P, axis=1), 1e-300)[:, None]
        Q = Q / np.maximum(np.linalg.norm(Q, axis=1), 1e-300)[:, None]
    else:
        P, Q = P / np.abs(P).max(), Q / np.abs(P).max()
    d = np.abs(P[:, None, :] - Q[None, :, :]).max(axis=2)
    return bool(d.min(axis=1).max() <= tol and d.min(axis=0).max() <= tol)


def test_reflection_gives_the_directly_built_partition(planner, small):
    """The build that stores every region with its reflection theta -> -theta (the
    default) has the regions of the build that explores both halves: the same active sets
    and horizons, the same rows, gains and base rows within rounding, and the same u_r at
    seeded points; it covers about half the facets."""
    from flexbeam.outer.search_tree import locate_python

    direct = build_complete_law(planner, box_scale=0.01, seed=0, reflect=False)
    assert small.meta["reflect"] and not direct.meta["reflect"]
    assert small.meta["complete"] and direct.meta["complete"]
    ex, ed = small.meta["exploration"], direct.meta["exploration"]
    assert ex["reflected"] > 0.4 * len(small.regions)
    assert ex["facets"] < 0.7 * ed["facets"]
    key = lambda r: (r.horizon, tuple(r.active))  # noqa: E731
    a = {key(r): r for r in direct.regions}
    b = {key(r): r for r in small.regions}
    assert len(a) == len(direct.regions) and a.keys() == b.keys()
    for k, r in a.items():
        s = b[k]
        assert _rows_match(np.c_[r.A, r.b], np.c_[s.A, s.b], 1e-7), k
        np.testing.assert_allclose(s.f, r.f, rtol=1e-7, atol=1e-9 * np.abs(r.f).max())
        assert s.g == pytest.approx(r.g, abs=1e-7)
        assert _rows_match(r.base_rows, s.base_rows, 1e-9, relative=False), k
    rng = np.random.default_rng(5)
    located = 0
    for theta in rng.uniform(small.lower, small.upper, (400, small.parameters)):
        ua, ia = locate_python(direct, theta)
        ub, ib = locate_python(small, theta)
        assert (ia >= 0) == (ib >= 0)
        if ia >= 0:
            located += 1
            assert key(direct.regions[ia]) == key(small.regions[ib]) or abs(ua - ub) < 1e-8
            assert ub == pytest.approx(ua, abs=1e-8)
    assert located > 300


def test_reflection_needs_the_exact_symmetry(planner):
    """The row permutation of the reflection exists for the default config's rows, and
    not once one bound is moved."""
    from flexbeam.outer.partition import _reflection

    layer = _Layer(relaxed_planner(planner), 6, planner.grid.n)
    perm = layer.reflect
    assert perm is not None and sorted(perm) == list(range(len(layer.w)))
    np.testing.assert_array_equal(layer.G[perm], -layer.G)
    w = layer.w.copy()
    w[0] *= 1.0 + 1e-12
    assert _reflection(layer.G, w, layer.S) is None
