"""The persistent cache: a value is reused only for the same inputs and the same code; the design is the same with and without it."""

from pathlib import Path

import numpy as np
import pytest

from flexbeam.cache import cached_arrays

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def test_reuse_only_for_the_same_key_and_code(tmp_path, monkeypatch):
    monkeypatch.setenv("FLEXBEAM_CACHE", str(tmp_path / "c"))
    src = tmp_path / "code.py"
    src.write_text("v = 1\n")
    calls = []

    def compute(v):
        def f():
            calls.append(v)
            return {"x": np.array([v, 2.0]), "s": "text", "n": 3}
        return f

    a = cached_arrays("t", (np.arange(3.0), 0.1), (src,), compute(1.0))
    b = cached_arrays("t", (np.arange(3.0), 0.1), (src,), compute(9.0))
    assert calls == [1.0] and np.array_equal(b["x"], a["x"]) and str(b["s"]) == "text"
    cached_arrays("t", (np.arange(3.0), np.nextafter(0.1, 1.0)), (src,), compute(2.0))  # 1 ulp
    src.write_text("v = 2\n")                                     # the code changed
    cached_arrays("t", (np.arange(3.0), 0.1), (src,), compute(3.0))
    assert calls == [1.0, 2.0, 3.0]
    monkeypatch.setenv("FLEXBEAM_CACHE", "off")
    cached_arrays("t", (np.arange(3.0), 0.1), (src,), compute(4.0))
    assert calls[-1] == 4.0


def test_a_corrupt_file_is_recomputed(tmp_path, monkeypatch):
    monkeypatch.setenv("FLEXBEAM_CACHE", str(tmp_path))
    src = tmp_path / "code.py"
    src.write_text("")
    cached_arrays("t", (1,), (src,), lambda: {"x": np.zeros(2)})
    for f in (tmp_path / "t").iterdir():
        f.write_bytes(b"not an npz")
    out = cached_arrays("t", (1,), (src,), lambda: {"x": np.ones(2)})
    assert np.array_equal(out["x"], np.ones(2))


def test_the_sampled_check_from_the_cache_equals_the_search(hiwin, tmp_path, monkeypatch):
    """The design's sampled check read back from disk (a fresh process-level cache) equals
    the search computed without any cache, field by field."""
    from dataclasses import asdict

    import flexbeam.inner.design as design

    monkeypatch.setenv("FLEXBEAM_CACHE", "off")
    design._SAMPLED_CACHE.clear()
    plain = design.design_inner(hiwin).sampled
    monkeypatch.setenv("FLEXBEAM_CACHE", str(tmp_path))
    design._SAMPLED_CACHE.clear()
    design.design_inner(hiwin)                         # computes and writes
    design._SAMPLED_CACHE.clear()
    again = design.design_inner(hiwin).sampled         # reads
    assert len(list((tmp_path / "sampled").iterdir())) == 1
    for k, v in asdict(plain).items():
        w = getattr(again, k)
        if isinstance(v, np.ndarray):
            np.testing.assert_array_equal(w, v)
        elif isinstance(v, float) and np.isnan(v):
            assert np.isnan(w)
        else:
            assert w == v and type(w) is type(v), k
    design._SAMPLED_CACHE.clear()


def test_roots_bound_and_mu_from_the_cache_equal_the_computations(hiwin, tmp_path, monkeypatch):
    """The three values `flexbeam simulate` reads from the cache instead of importing
    scipy.optimize or bisecting (frequency roots, the inter-sample bound of X', mu*) equal,
    bit for bit, the computations themselves, and each is written once then read."""
    import sys

    from flexbeam.inner.certificate import _min_ratio_on_ellipsoid, min_ratio_on_ellipsoid
    from flexbeam.inner.design import design_inner
    from flexbeam.model import beam
    from flexbeam.outer import reference

    monkeypatch.setenv("FLEXBEAM_CACHE", str(tmp_path))
    mu = hiwin.beam.tip_mass_ratio
    direct = beam._frequency_roots(mu, 4)
    monkeypatch.delitem(sys.modules, "scipy.optimize", raising=False)
    for _ in range(2):                               # computed and written, then read
        np.testing.assert_array_equal(beam.frequency_roots(mu, 4), direct)
    assert len(list((tmp_path / "frequency-roots").iterdir())) == 1
    d = design_inner(hiwin)
    P, Q, PB = d.P, d.Q, d.PB
    assert min_ratio_on_ellipsoid(P, Q, PB) == _min_ratio_on_ellipsoid(P, Q, PB)
    assert min_ratio_on_ellipsoid(P, Q, PB) == _min_ratio_on_ellipsoid(P, Q, PB)
    m = d.model
    H = np.array([m.output(k) for k in ("tip_deflection", "base_position")])
    lo, hi = np.array([-0.01, 0.0]), np.array([0.01, 0.4])
    want = reference._second_derivative_bound_lp(m, H, lo, hi, 2.0)
    for _ in range(2):
        np.testing.assert_array_equal(reference._second_derivative_bound(m, H, lo, hi, 2.0),
                                      want)
    for ns in ("min-ratio", "second-derivative-bound"):
        assert len(list((tmp_path / ns).iterdir())) >= 1


def test_a_memo_value_is_read_once_and_handed_out_as_copies(tmp_path, monkeypatch):
    """cached_arrays(..., memo=True): the first call reads (or computes) the value, later
    calls with the same key and code take it from the process, not from the file (a file
    corrupted after the first read is not seen), and every caller gets its own arrays."""
    from flexbeam import cache

    monkeypatch.setenv("FLEXBEAM_CACHE", str(tmp_path))
    monkeypatch.setattr(cache, "_MEMO", {})
    src = tmp_path / "code.py"
    src.write_text("")
    calls = []

    def compute():
        calls.append(1)
        return {"x": np.arange(3.0)}

    a = cached_arrays("m", (1,), (src,), compute, memo=True)
    for f in (tmp_path / "m").iterdir():
        f.write_bytes(b"not an npz")
    b = cached_arrays("m", (1,), (src,), compute, memo=True)
    assert calls == [1] and np.array_equal(b["x"], np.arange(3.0))
    b["x"][0] = 7.0                                   # a caller's copy, not the memo's
    c = cached_arrays("m", (1,), (src,), compute, memo=True)
    assert np.array_equal(c["x"], np.arange(3.0)) and c["x"] is not a["x"]
    cached_arrays("m", (1,), (src,), compute)         # without memo: the corrupt file
    assert calls == [1, 1]


def test_distribution_version_is_importlib_metadatas(tmp_path, monkeypatch):
    """distribution_version reads the same version as importlib.metadata.version, for names
    spelt with '-', '_', '.' and capitals, takes the first sys.path entry that holds the
    distribution, hands what it cannot read (no Version line) to importlib.metadata, and a
    missing distribution raises importlib.metadata's error."""
    import importlib.metadata as md
    import sys

    import pytest

    from flexbeam import cache

    for name in ("daqp", "scipy", "numpy", "typing_extensions", "typing-extensions",
                 "Typing.Extensions", "python-dateutil", "PyYAML"):
        cache.distribution_version.cache_clear()
        assert cache.distribution_version(name) == md.version(name), name
    import scipy                       # the keys that held scipy.__version__ are unchanged

    assert cache.distribution_version("scipy") == scipy.__version__
    # a fake distribution in front of sys.path: found first, by both
    site = tmp_path / "site"
    (site / "Fake_Pkg-9.8.7.dist-info").mkdir(parents=True)
    (site / "Fake_Pkg-9.8.7.dist-info" / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: fake-pkg\nVersion: 9.8.7rc1\n\nVersion: 0\n")
    (site / "numpy-0.0.1.dist-info").mkdir()
    (site / "numpy-0.0.1.dist-info" / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: numpy\nversion:  0.0.1 \n")
    monkeypatch.setattr(sys, "path", [str(site)] + sys.path)
    for name in ("fake.pkg", "fake-pkg", "numpy"):
        cache.distribution_version.cache_clear()
        assert cache.distribution_version(name) == md.version(name), name
    assert cache.distribution_version("numpy") == "0.0.1 "     # as email reads it
    (site / "numpy-0.0.1.dist-info" / "METADATA").write_text(
        "Name: numpy\nVersion: 0.0\n .1\n")                       # a folded header
    cache.distribution_version.cache_clear()
    assert cache.distribution_version("numpy") == md.version("numpy")
    # no Version header: importlib.metadata's answer (None here)
    (site / "Fake_Pkg-9.8.7.dist-info" / "METADATA").write_text("Name: fake-pkg\n")
    cache.distribution_version.cache_clear()
    assert cache.distribution_version("fake_pkg") == md.version("fake_pkg")
    cache.distribution_version.cache_clear()
    with pytest.raises(md.PackageNotFoundError):
        cache.distribution_version("no-such-distribution-here")
    cache.distribution_version.cache_clear()


def test_module_build_is_the_version_and_the_hash_of_the_modules_file(tmp_path, monkeypatch):
    """``module_build``: the distribution's version, ``+``, the first 16 hex digits of the
    SHA-256 of the module file's size, modification time and first and last 64 KiB (the
    imported module's file, else the one an import would load); a byte changed at either
    end, another size or another time is another build; a module that does not exist is
    named."""
    import hashlib
    import os
    import shutil
    import sys

    import daqp
    import pytest

    from flexbeam import cache

    assert cache.dist_info_beside(daqp.__file__, "daqp") is not None
    assert cache.dist_info_beside(str(tmp_path / "x.so"), "daqp") is None

    def expected(path):
        data, st = open(path, "rb").read(), os.stat(path)
        h = hashlib.sha256(f"{st.st_size} {st.st_mtime_ns}".encode())
        h.update(data[:65536])
        h.update(data[max(65536, len(data) - 65536):])
        return h.hexdigest()[:16]

    version = cache.distribution_version("daqp")
    assert cache.module_build("daqp") == f"{version}+{expected(daqp.__file__)}"
    monkeypatch.delitem(sys.modules, "daqp")          # not imported: found where it would be
    assert cache.module_build("daqp") == f"{version}+{expected(daqp.__file__)}"
    # a copy with the same time: the same digest; a byte changed at the head or the tail,
    # or another time: another
    copy = tmp_path / "m.so"
    shutil.copy2(daqp.__file__, copy)
    base = cache._file_digest(str(copy))
    assert base == expected(copy) == expected(daqp.__file__)
    st = os.stat(copy)
    for at in (100, st.st_size - 100):
        data = bytearray(copy.read_bytes())
        data[at] ^= 1
        copy.write_bytes(bytes(data))
        os.utime(copy, ns=(st.st_atime_ns, st.st_mtime_ns))
        assert cache._file_digest(str(copy)) != base
        data[at] ^= 1
        copy.write_bytes(bytes(data))
        os.utime(copy, ns=(st.st_atime_ns, st.st_mtime_ns))
        assert cache._file_digest(str(copy)) == base
    os.utime(copy, ns=(st.st_atime_ns, st.st_mtime_ns + 1))
    assert cache._file_digest(str(copy)) != base
    with pytest.raises(ModuleNotFoundError, match="no_such_module_here"):
        cache.module_build("no_such_module_here")


def test_the_gauss_legendre_rule_from_the_cache_equals_numpys(tmp_path, monkeypatch):
    """The 16-point rule `flexbeam simulate` reads from the cache instead of importing
    numpy.polynomial is leggauss(16) bit for bit, written once then read; with
    numpy.polynomial loaded it is leggauss's own."""
    import sys

    from flexbeam.model import beam

    monkeypatch.setenv("FLEXBEAM_CACHE", str(tmp_path))
    want = np.polynomial.legendre.leggauss(16)
    monkeypatch.delitem(sys.modules, "numpy.polynomial", raising=False)
    for _ in range(2):                               # computed and written, then read
        beam._legendre_16.cache_clear()
        got = beam._legendre_16()
        for g, w in zip(got, want):
            assert g.dtype == w.dtype and g.tobytes() == w.tobytes()
    assert len(list((tmp_path / "gauss-legendre").iterdir())) == 1
    monkeypatch.undo()
    beam._legendre_16.cache_clear()
    for g, w in zip(beam._legendre_16(), want):
        assert g.tobytes() == w.tobytes()


def test_the_cache_file_gives_back_what_numpy_load_gives(tmp_path):
    """write_arrays/read_arrays against np.savez/np.load: every value with the same type,
    dtype, shape, memory order (a Fortran-ordered array stays one) and bytes, for scalars,
    strings, empty, 0-d, strided, transposed, complex and float32 values; a damaged file is a
    ValueError; an object array is refused (np.load could not read it either)."""
    import io

    import pytest

    from flexbeam.cache import read_arrays, write_arrays

    rng = np.random.default_rng(1)
    value = {"a": np.arange(5.0), "F": np.asfortranarray(rng.normal(size=(3, 5))),
             "s": "text", "e": "", "n": 3, "z": -0.0, "nan": np.nan,
             "b": np.array([True, False]), "empty": np.zeros((0, 3)),
             "i32": np.arange(4, dtype=np.int32), "u": np.array(["ab", "cde"]),
             "strided": rng.normal(size=(4, 6))[::2, 1::2], "big": rng.normal(size=(7, 9, 2)),
             "T": rng.normal(size=(4, 3)).T, "c": np.array([1 + 2j]), "f32": np.float32(1.5),
             "last": np.zeros(0)}
    buf = io.BytesIO()
    np.savez(buf, **value)
    buf.seek(0)
    with np.load(buf, allow_pickle=False) as f:
        want = {k: f[k] for k in f.files}
    path = tmp_path / "v.arrays"
    path.write_bytes(write_arrays(value))
    got = read_arrays(path)
    assert list(got) == list(want)
    for k, w in want.items():
        g = got[k]
        assert type(g) is type(w) and g.dtype == w.dtype and g.shape == w.shape, k
        assert (g.flags.c_contiguous, g.flags.f_contiguous) == (w.flags.c_contiguous,
                                                                w.flags.f_contiguous), k
        assert g.tobytes("A") == w.tobytes("A") and g.flags.writeable, k
    assert got["F"].flags.f_contiguous and not got["F"].flags.c_contiguous
    data = write_arrays({"a": np.arange(9.0)})
    for bad in (b"", b"not a cache file", data[:100], data[:30]):
        path.write_bytes(bad)
        with pytest.raises(ValueError):
            read_arrays(path)
    with pytest.raises(ValueError, match="cannot be stored"):
        write_arrays({"o": np.array([{}], dtype=object)})


def test_simulate_from_the_cache_is_simulate_without_it_and_a_changed_parameter_misses(
        tmp_path):
    """`flexbeam simulate` of the default config: once the cache is filled (a run adds no
    file), a run reads every value from it, without importing scipy, importlib.metadata or
    numpy.polynomial, and prints what a run without the cache prints; a config whose tip
    mass changed by 1e-9 kg misses (new frequency roots, linalg values, prepared plans) and
    prints what it prints without the cache."""
    import os
    import re
    import subprocess
    import sys

    from conftest import CONFIGS

    changed = tmp_path / "changed.toml"
    text = (CONFIGS / "hiwin.toml").read_text()
    assert text.count("\ntip_mass = 0.0 ") == 1
    changed.write_text(text.replace("\ntip_mass = 0.0 ", "\ntip_mass = 1e-9 "))
    probe = ("import sys; sys.argv = ['flexbeam'] + sys.argv[1:]; "
             "from flexbeam.cli import main; code = main(); "
             "print('loaded', *[m for m in ('scipy', 'importlib.metadata', 'numpy.polynomial',"
             " 'zipfile') if m in sys.modules])")

    def run(config, cache):
        env = dict(os.environ, FLEXBEAM_CACHE=str(cache))
        r = subprocess.run([sys.executable, "-c", probe, "simulate", str(config),
                            "--controller", "c1", "--duration", "2", "--target",
                            "square:0,0.2@1"], capture_output=True, text=True, env=env,
                           timeout=300, cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        table, loaded = r.stdout.rsplit("loaded", 1)
        table = re.sub(r"(wall time a period: ).*", r"\1", table)   # the replans' times
        return re.sub(r"\(wall [0-9.]+ s\)", "", table), loaded.split()

    def files(cache):
        return {p.relative_to(cache) for p in cache.rglob("*.arrays")}

    cache = tmp_path / "cache"

    def fill(config, want):
        """Runs until one adds no file (each miss stores what it can: one that imports
        scipy.optimize stores no linalg value after it); every table is ``want``."""
        for _ in range(6):
            before = files(cache) if cache.exists() else set()
            table, loaded = run(config, cache)
            assert table == want
            if before and files(cache) == before:
                return before, loaded
        raise AssertionError("the cache was still filling after 6 runs")

    plain, _ = run(CONFIGS / "hiwin.toml", "off")
    before, loaded = fill(CONFIGS / "hiwin.toml", plain)
    assert loaded == []                                  # every value read, nothing imported
    spaces = {p.parts[0] for p in before}
    assert {"frequency-roots", "gauss-legendre", "linalg", "prepared-runs"} <= spaces
    other, _ = run(changed, "off")
    assert other != plain
    after, loaded = fill(changed, other)
    assert loaded == []
    new = {p.parts[0] for p in after - before}
    assert {"frequency-roots", "linalg", "prepared-runs"} <= new


# ----------------------------------------------- the certificate's parts (N45, session 14)
def _spy(monkeypatch, module, name):
    """Count the calls of ``module.name`` (the computation behind a cache entry)."""
    calls = []
    real = getattr(module, name)

    def counted(*args, **kwargs):
        calls.append(name)
        return real(*args, **kwargs)

    monkeypatch.setattr(module, name, counted)
    return calls


def _same(a, b):
    """Bit for bit: dtype, shape and bytes."""
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


@pytest.fixture(scope="module")
def lqg_design():
    from flexbeam import load_config
    from flexbeam.inner.design import design_inner

    cfg = load_config(CONFIGS / "hiwin-lqg.toml")
    return cfg, design_inner(cfg)


def test_the_l1_sums_from_the_cache_are_the_computed_ones_and_any_change_misses(
        lqg_design, tmp_path, monkeypatch):
    """`_l1` read back from the cache equals `_l1_sums` computed without it, bit for bit; a
    change of any input (one entry of A by 1 ulp, the horizon, the block, the chunk, the
    memory order of C) computes again."""
    import flexbeam.inner.peak as peak

    cfg, design = lqg_design
    loop = peak.sampled_loop(cfg, design)
    B, _ = loop.inputs["quantisation"]
    D = loop.feedthrough["quantisation"]
    sums = peak._l1_sums
    plain = sums(loop.A, B, loop.C, D, 3000)
    monkeypatch.setenv("FLEXBEAM_CACHE", str(tmp_path))
    calls = _spy(monkeypatch, peak, "_l1_sums")
    first = peak._l1(loop.A, B, loop.C, D, 3000)            # computes and writes
    again = peak._l1(loop.A, B, loop.C, D, 3000)            # reads
    assert len(calls) == 1 and len(list((tmp_path / "l1").iterdir())) == 1
    for got in (first, again):
        assert _same(got[0], plain[0]) and _same(got[1], plain[1])
    A1 = loop.A.copy()
    A1[3, 5] = np.nextafter(A1[3, 5], np.inf)
    changed = [((A1, B, loop.C, D, 3000), {}), ((loop.A, B, loop.C, D, 3001), {}),
               ((loop.A, B, loop.C, D, 3000), {"block": 4096}),
               ((loop.A, B, loop.C, D, 3000), {"chunk": 100}),
               ((loop.A, B, np.asfortranarray(loop.C), D, 3000), {})]
    for n, (args, kw) in enumerate(changed, start=2):
        got = peak._l1(*args, **kw)
        assert len(calls) == n, (n, kw)
        ref = sums(*args, **kw)
        assert _same(got[0], ref[0]) and _same(got[1], ref[1])


def _certificate_values(cert):
    """Every number of a move certificate: its checks, reach, and every response's arrays."""
    out = [("reach", cert.disturbance_reach)]
    out += [(c.name, c.value, c.limit, c.description) for c in cert.checks]
    for r in cert.responses:
        out.append(("scale", r.scale))
        out += [("peak", k, v, r.at[k]) for k, v in r.peaks.items()]
        out.append(("z", r.lyapunov_components.tobytes()))
        out += [("per_move", k, v.dtype.str, v.shape, v.tobytes()) for k, v in r.per_move.items()]
    return out


def test_a_cached_move_certificate_is_the_computed_one_and_a_changed_input_misses(
        lqg_design, tmp_path, monkeypatch):
    """The move certificate of the LQG law (3 vertices, 4 lengths, a 4000-sample horizon)
    from a warm cache equals the one computed without a cache in every number, bit for bit
    (checks, reach, each vertex's peaks, lengths, per-move peaks, Lyapunov components).
    One gain of the design changed by 1 ulp (one that changes the loop's matrix: the key is
    the loop's matrices, not the gains) recomputes both the l1 sums and the move
    responses; another horizon only the sums; another family only the responses."""
    from dataclasses import replace

    import flexbeam.inner.moves as moves
    import flexbeam.inner.peak as peak

    cfg, design = lqg_design
    family = moves.move_family(cfg, design, distances=[1e-4, 0.004, 0.05, 0.3])
    verts = moves.move_vertices(cfg)[:3]

    def cert(d=design, f=family, horizon=4000):
        return moves.move_certificate(cfg, d, family=f, horizon=horizon, vertices=verts)

    monkeypatch.setenv("FLEXBEAM_CACHE", "off")
    plain = _certificate_values(cert())
    monkeypatch.setenv("FLEXBEAM_CACHE", str(tmp_path))
    sums = _spy(monkeypatch, peak, "_l1_sums")
    runs = _spy(monkeypatch, moves, "_response")
    first = _certificate_values(cert())                     # computes and writes
    n_sums, n_runs = len(sums), len(runs)
    assert n_runs == len(verts) and n_sums >= 2 * len(verts)
    assert _certificate_values(cert()) == first == plain    # read back: the same bits
    assert (len(sums), len(runs)) == (n_sums, n_runs)
    K = design.K.copy()
    K[1] = np.nextafter(K[1], np.inf)        # (K[0] + 1 ulp rounds to the same loop)
    ulp = replace(design, K=K)
    assert np.any(peak.sampled_loop(cfg, ulp).A != peak.sampled_loop(cfg, design).A)
    monkeypatch.setenv("FLEXBEAM_CACHE", "off")
    plain_ulp = _certificate_values(cert(d=ulp))
    monkeypatch.setenv("FLEXBEAM_CACHE", str(tmp_path))
    del sums[:], runs[:]
    assert _certificate_values(cert(d=ulp)) == plain_ulp
    assert len(sums) == n_sums and len(runs) == n_runs      # every vertex again
    del sums[:], runs[:]
    cert(horizon=4001)
    assert len(sums) == n_sums and len(runs) == 0
    del sums[:], runs[:]
    other = moves.move_family(cfg, design, distances=[1e-4, 0.004, 0.05, 0.31])
    cert(f=other)
    assert len(sums) == 0 and len(runs) == n_runs


def test_every_field_of_the_sampled_loop_is_in_the_move_response_key(lqg_design):
    """The key of the cached move responses is built from the loop's dataclass fields, not a
    list: changing any one field (an array entry by 1 ulp, an entry of a dict, a scalar, a
    tuple item) or the memory order of an array gives another key, and an equal copy the
    same key."""
    from dataclasses import fields, replace

    import flexbeam.inner.moves as moves
    import flexbeam.inner.peak as peak
    from flexbeam.cache import _digest

    cfg, design = lqg_design
    family = moves.move_family(cfg, design, distances=[1e-4, 0.05])
    loop = peak.sampled_loop(cfg, design)

    def key(lp):
        return _digest(moves._response_key(design, family, lp, 1.0, None), ())

    def bumped(a):
        a = np.array(a, dtype=float)
        flat = a.reshape(-1)
        flat[0] = np.nextafter(flat[0], np.inf)
        return a

    base = key(loop)
    assert key(replace(loop)) == base
    changed = []
    for f in fields(loop):
        v = getattr(loop, f.name)
        if isinstance(v, np.ndarray):
            new = [bumped(v), np.asfortranarray(v) if v.ndim == 2 else bumped(v)]
        elif isinstance(v, dict):
            k0 = sorted(v)[0]
            item = v[k0]
            if isinstance(item, tuple):
                new = [{**v, k0: (bumped(item[0]), *item[1:])}]
            elif isinstance(item, np.ndarray):
                new = [{**v, k0: bumped(item)}]
            else:
                new = [{**v, k0: item + 1}]
        elif isinstance(v, tuple):
            new = [tuple(np.nextafter(x, np.inf) if i == 0 else x for i, x in enumerate(v))]
        elif v is None:
            continue
        else:
            new = [type(v)(v + 1)]
        for value in new:
            assert key(replace(loop, **{f.name: value})) != base, f.name
        changed.append(f.name)
    assert {"A", "inputs", "feedthrough", "outputs", "C", "scale", "tip_mass_scale",
            "youla_states"} <= set(changed)


_WRITER = """
import contextlib, sys, time
from pathlib import Path
import numpy as np
import flexbeam.cache
from flexbeam.cache import cached_arrays
go, src, count, locked = Path(sys.argv[1]), Path(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
if locked == "no":                       # as on a file system without flock
    flexbeam.cache._entry_lock = lambda *a: contextlib.nullcontext()
while not go.exists():
    time.sleep(0.001)
computed = 0
for i in range(count):
    def compute():
        global computed
        computed += 1
        time.sleep(0.2)                  # without the lock both writers miss, then write
        return {"x": np.full(250_000, float(i)), "i": i}
    v = cached_arrays("race", (i,), (src,), compute)
    assert v["x"].shape == (250_000,) and np.all(v["x"] == i) and int(v["i"]) == i
print(computed)
"""


@pytest.mark.parametrize("locked", ["yes", "no"])
def test_two_processes_missing_the_same_entries_leave_whole_files(tmp_path, locked):
    """The suite's xdist workers share one cache folder: two processes miss the same entries
    (2 MB each) at once. With the entry's lock the second waits and reads it: each entry is
    computed once. Without it (a file system without flock) both compute and write it. Either
    way a reader polling the folder meanwhile only ever finds whole files, and at the end each
    entry is one whole file, no temporary file left (the writes are atomic), and with the
    lock no lock file either."""
    import os
    import subprocess
    import sys
    import time

    from flexbeam.cache import read_arrays

    folder, go, src = tmp_path / "cache", tmp_path / "go", tmp_path / "code.py"
    src.write_text("")
    env = dict(os.environ, FLEXBEAM_CACHE=str(folder))
    count = 8
    procs = [subprocess.Popen([sys.executable, "-c", _WRITER, str(go), str(src), str(count),
                               locked], env=env, stdout=subprocess.PIPE, text=True)
             for _ in range(2)]
    time.sleep(1.0)                              # both started (imports done)
    go.write_text("")
    seen = 0
    while any(p.poll() is None for p in procs):
        for f in (folder / "race").glob("*.arrays") if (folder / "race").exists() else ():
            try:
                v = read_arrays(f)
            except FileNotFoundError:
                continue
            i = int(v["i"])                      # a part of a file would raise ValueError
            assert v["x"].shape == (250_000,) and np.all(v["x"] == i)
            seen += 1
    outs = [p.communicate()[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0]
    computed = [int(o.split()[-1]) for o in outs]
    if locked == "yes":
        assert sum(computed) == count            # each entry once
        assert not list((folder / ".locks").iterdir())   # no lock file stays behind
    else:
        assert sum(computed) > count             # some entries were written by both
    files = sorted((folder / "race").iterdir())
    assert len(files) == count and all(f.suffix == ".arrays" for f in files)
    assert sorted(int(read_arrays(f)["i"]) for f in files) == list(range(count))
    assert seen > 0
