"""Bit-exactness tests of mwip_rng (C, the standalone FMUs' random stream) against numpy.

Run:  python -m pytest -q tests/test_rng.py        (needs gcc, numpy, pytest)

The C code is built into a small driver executable (mwip_rng_driver.c) in
several variants, and every variant must reproduce numpy exactly (float64
bit patterns, raw uint64 outputs, state dicts):

  int128         unsigned __int128 arithmetic (default path), libm log1p
  portable       -DMWIP_RNG_PORTABLE_128 (two-uint64 emulation)
  asan-int128    int128 path, -fsanitize=address,undefined
  asan-portable  portable path, -fsanitize=address,undefined
  fma            int128, -march=haswell -ffp-contract=fast (if the CPU has
                 FMA): mwip_rng.c must keep a*b+c unfused

Opt-in: MWIP_RNG_WINE=1 adds mingw-w64 builds run under wine
(win-int128 and win-portable, with msvcrt's log1p, which may differ from glibc's
in the last bit for a few tail values per million).
Slow: ~5 min per wine variant.
MWIP_RNG_VARIANTS=a,b,... chooses the variants (default int128,portable,asan-int128; all: every one).
"""

import glob
import math
import os
import random
import shutil
import struct
import subprocess
import sys

import numpy as np
import pytest

TESTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "rng")  # the driver and the tables generator
HERE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "mwip_fmi", "fmu", "standalone", "c")
SOURCES = [os.path.join(HERE, "mwip_rng.c"), os.path.join(TESTS, "mwip_rng_driver.c")]
N_DRAWS = 10 ** 6
SEEDS = [0, 1, 42, 2 ** 32 + 5, 2 ** 63 - 1, 2 ** 64 + 3, 2 ** 100 + 7]
# extra: more than 4 entropy words (SeedSequence's second mixing loop)
EXTRA_SEEDS = [2 ** 200 + 11, 3 ** 150]
NUMPY_GIT_DIR = os.environ.get("NUMPY_GIT_DIR", "")  # a clone of numpy's git repository (optional)
NUMPY_REV = "v2.4.6"

CC = os.environ.get("CC", "gcc")
MINGW = "x86_64-w64-mingw32-gcc"
WARN = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Wshadow", "-Wconversion", "-Werror"]
SAN = ["-O1", "-g", "-fno-omit-frame-pointer", "-fsanitize=address,undefined",
       "-fno-sanitize-recover=all"]


def _has_fma():
    try:
        with open("/proc/cpuinfo") as fh:
            return " fma " in fh.read().replace("\n", " ")
    except OSError:
        return False


def _wine():
    for w in ("/usr/lib/wine/wine64", shutil.which("wine64") or "", shutil.which("wine") or ""):
        if w and os.path.exists(w):
            return w
    return None


# name -> (compiler, flags, runner prefix, log1p flavour or None = libm)
VARIANTS = {
    "int128": (CC, ["-O2"], [], None),
    "portable": (CC, ["-O2", "-DMWIP_RNG_PORTABLE_128"], [], None),
    "asan-int128": (CC, SAN, [], None),
    "asan-portable": (CC, SAN + ["-DMWIP_RNG_PORTABLE_128"], [], None),
}
if _has_fma():
    VARIANTS["fma"] = (CC, ["-O2", "-march=haswell", "-ffp-contract=fast"], [], None)
if os.environ.get("MWIP_RNG_WINE") == "1" and _wine() and shutil.which(MINGW):
    _w = [_wine()]
    VARIANTS["win-int128"] = (MINGW, ["-O2", "-static"], _w, "mingw")
    VARIANTS["win-portable"] = (MINGW, ["-O2", "-static", "-DMWIP_RNG_PORTABLE_128"], _w, "mingw")
# by default the builds the FMUs use (int128 path, the platform's libm) and the portable path, with
# and without sanitizers; MWIP_RNG_VARIANTS=all (or a list) runs the others too (about 2 minutes)
_CHOSEN = os.environ.get("MWIP_RNG_VARIANTS", "int128,portable,asan-int128")
if _CHOSEN != "all":
    VARIANTS = {k: v for k, v in VARIANTS.items() if k in _CHOSEN.split(",")}

pytestmark = pytest.mark.skipif(shutil.which(CC) is None, reason="no C compiler")

def seed_words(seed):
    """numpy's SeedSequence entropy words for a non-negative int."""
    assert seed >= 0
    words = [seed & 0xFFFFFFFF]
    seed >>= 32
    while seed:
        words.append(seed & 0xFFFFFFFF)
        seed >>= 32
    return words


@pytest.fixture(scope="session")
def builddir(tmp_path_factory):
    return tmp_path_factory.mktemp("mwip_rng_build")


_built = {}


def driver(variant, builddir):
    if variant not in _built:
        cc, flags, runner, _ = VARIANTS[variant]
        exe = str(builddir / ("driver-" + variant + (".exe" if cc == MINGW else "")))
        cmd = [cc] + WARN + flags + ["-I", HERE] + SOURCES + ["-lm", "-o", exe]
        subprocess.run(cmd, check=True)
        _built[variant] = (runner, exe)
    return _built[variant]


class Driver:
    def __init__(self, variant, builddir, tmpdir):
        self.variant = variant
        self.runner, self.exe = driver(variant, builddir)
        self.out = str(tmpdir / "draws.bin")
        self.env = dict(os.environ)
        self.env.setdefault("ASAN_OPTIONS", "detect_leaks=1")
        self.env.setdefault("UBSAN_OPTIONS", "print_stacktrace=1:halt_on_error=1")
        if self.runner:
            self.env.setdefault("WINEPREFIX", "/tmp/mwip-rng-wineprefix")
            self.env.setdefault("WINEDEBUG", "-all")

    def call(self, args):
        p = subprocess.run(self.runner + [self.exe] + [str(a) for a in args],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           env=self.env, universal_newlines=True)
        # sanitizer reports go to stderr; wine may print setup chatter
        assert p.returncode == 0 and (self.runner or p.stderr == ""), p.stderr
        return p.stdout

    def run(self, kind, n, init):
        stdout = self.call([self.out, kind, n] + list(init))
        dtype = {"normal": np.float64, "raw": np.uint64, "double": np.float64,
                 "u32": np.uint32, "log1p": np.float64}[kind]
        vals = np.fromfile(self.out, dtype=dtype)
        assert vals.shape == (n,)
        sh, sl, ih, il, has, u = stdout.split()
        state = {"state": (int(sh, 16) << 64) | int(sl, 16),
                 "inc": (int(ih, 16) << 64) | int(il, 16)}
        return vals, {"bit_generator": "PCG64", "state": state,
                      "has_uint32": int(has), "uinteger": int(u)}


def state_args(st):
    s, i = st["state"]["state"], st["state"]["inc"]
    m = (1 << 64) - 1
    return ["state", hex(s >> 64), hex(s & m), hex(i >> 64), hex(i & m),
            st["has_uint32"], st["uinteger"]]


def bits(a):
    a = np.ascontiguousarray(a)
    return a.view(np.uint64) if a.dtype == np.float64 else a


def assert_same(c_vals, np_vals, what):
    cb, nb = bits(c_vals), bits(np_vals)
    if not np.array_equal(cb, nb):
        bad = np.flatnonzero(cb != nb)
        pytest.fail("%s: %d of %d differ, first at %d: C %r numpy %r"
                    % (what, bad.size, cb.size, bad[0], c_vals[bad[0]], np_vals[bad[0]]))


@pytest.fixture(params=list(VARIANTS))
def drv(request, builddir, tmp_path):
    return Driver(request.param, builddir, tmp_path)


# ---------------------------------------------------------------- seeding

def test_seed_words_match_numpy():
    from numpy.random.bit_generator import _coerce_to_uint32_array
    for s in SEEDS + EXTRA_SEEDS:
        assert seed_words(s) == [int(w) for w in _coerce_to_uint32_array(s)]


@pytest.mark.parametrize("seed", SEEDS + EXTRA_SEEDS)
def test_initial_state(drv, seed):
    _, st = drv.run("raw", 0, ["seed"] + seed_words(seed))
    assert st == np.random.default_rng(seed).bit_generator.state


def test_empty_and_padded_entropy(drv):
    ref = np.random.default_rng(np.random.SeedSequence([])).bit_generator.state
    assert drv.run("raw", 0, ["seed"])[1] == ref
    # SeedSequence zero-pads entropy to 4 words: 0 == [0,0,0,0] != [0]*5
    assert drv.run("raw", 0, ["seed", 0, 0, 0, 0])[1] == ref
    ref5 = np.random.default_rng([0] * 5).bit_generator.state
    assert drv.run("raw", 0, ["seed"] + [0] * 5)[1] == ref5 != ref


@pytest.mark.parametrize("seed", [s for s in SEEDS if s < 2 ** 64])
def test_seed_u64(drv, seed):
    _, st = drv.run("raw", 0, ["seedu64", seed])
    assert st == np.random.default_rng(seed).bit_generator.state


# ---------------------------------------------------------------- streams

@pytest.mark.parametrize("seed", SEEDS)
def test_raw_stream(drv, seed):
    rng = np.random.default_rng(seed)
    ref = rng.bit_generator.random_raw(N_DRAWS)
    vals, st = drv.run("raw", N_DRAWS, ["seed"] + seed_words(seed))
    assert_same(vals, ref, "next64 seed=%d" % seed)
    assert st == rng.bit_generator.state


@pytest.mark.parametrize("seed", SEEDS)
def test_standard_normal_stream(drv, seed):
    rng = np.random.default_rng(seed)
    ref = rng.standard_normal(N_DRAWS)
    vals, st = drv.run("normal", N_DRAWS, ["seed"] + seed_words(seed))
    assert_same(vals, ref, "standard_normal seed=%d" % seed)
    assert st == rng.bit_generator.state
    # the tail (|x| > r) and wedge paths must actually have been exercised
    assert np.count_nonzero(np.abs(ref) > 3.6541528853610088) > 100


@pytest.mark.parametrize("seed", EXTRA_SEEDS)
def test_standard_normal_long_seed(drv, seed):
    rng = np.random.default_rng(seed)
    ref = rng.standard_normal(10 ** 5)
    vals, st = drv.run("normal", 10 ** 5, ["seed"] + seed_words(seed))
    assert_same(vals, ref, "standard_normal seed=%d" % seed)
    assert st == rng.bit_generator.state


def test_double_stream(drv):
    rng = np.random.default_rng(42)
    ref = rng.random(10 ** 5)
    vals, st = drv.run("double", 10 ** 5, ["seed"] + seed_words(42))
    assert_same(vals, ref, "double")
    assert st == rng.bit_generator.state


def test_u32_stream(drv):
    # Generator.integers(0, 2**32, dtype=uint32) returns next_uint32 directly
    rng = np.random.default_rng(7)
    ref = rng.integers(0, 2 ** 32, size=10 ** 5 + 1, dtype=np.uint32)
    vals, st = drv.run("u32", 10 ** 5 + 1, ["seed", 7])
    assert_same(vals, ref, "next32")
    assert st == rng.bit_generator.state and st["has_uint32"] == 1


# ---------------------------------------------------------------- state round trip

@pytest.mark.parametrize("seed", SEEDS)
def test_resume_mid_stream(drv, seed):
    r = random.Random(seed ^ 0x5EED)
    k = r.randrange(1, 200000)
    m = r.randrange(1, 200000)
    rng = np.random.default_rng(seed)
    rng.standard_normal(k)
    st_k = rng.bit_generator.state
    ref = rng.standard_normal(m)
    vals, st = drv.run("normal", m, state_args(st_k))
    assert_same(vals, ref, "resume seed=%d k=%d m=%d" % (seed, k, m))
    assert st == rng.bit_generator.state
    # and C's exported state continues identically in numpy
    rng2 = np.random.default_rng()
    rng2.bit_generator.state = st
    vals2, _ = drv.run("normal", 1000, state_args(st))
    assert_same(vals2, rng2.standard_normal(1000), "re-import")


def test_resume_with_uint32_buffer(drv):
    rng = np.random.default_rng(2 ** 64 + 3)
    rng.standard_normal(12345)
    rng.integers(0, 2 ** 32, dtype=np.uint32)  # leaves has_uint32 = 1
    st0 = rng.bit_generator.state
    assert st0["has_uint32"] == 1
    ref_u = rng.integers(0, 2 ** 32, size=4, dtype=np.uint32)  # buffer, new, buffer, new
    vals, st1 = drv.run("u32", 4, state_args(st0))
    assert_same(vals, ref_u, "u32 after import")
    assert st1 == rng.bit_generator.state
    # standard_normal leaves the buffer untouched
    ref_n = rng.standard_normal(1000)
    vals, st2 = drv.run("normal", 1000, state_args(st1))
    assert_same(vals, ref_n, "normal after u32")
    assert st2 == rng.bit_generator.state and st2["has_uint32"] == 1


def test_selftest(drv):
    assert drv.call(["-", "selftest"]).strip() == "selftest ok"


# ---------------------------------------------------------------- tables

def _numpy_extension_bytes():
    d = os.path.dirname(np.random.__file__)
    files = glob.glob(os.path.join(d, "_generator*"))
    files = [f for f in files if f.endswith((".so", ".pyd", ".dylib"))]
    assert files, "numpy.random._generator extension not found"
    with open(files[0], "rb") as fh:
        return fh.read()


def test_tables_equal_numpy_binary(builddir, tmp_path):
    """The compiled ziggurat tables occur byte-for-byte in the installed
    numpy's _generator extension (numpy's own compiled tables)."""
    d = Driver(list(VARIANTS)[0], builddir, tmp_path)
    out = str(tmp_path / "tables.bin")
    d.call([out, "tables"])
    with open(out, "rb") as fh:
        blob = fh.read()
    assert len(blob) == 3 * 256 * 8 + 16
    ki, wi, fi = blob[:2048], blob[2048:4096], blob[4096:6144]
    r, inv_r = struct.unpack("<2d", blob[6144:])
    so = _numpy_extension_bytes()
    for name, tab in (("ki", ki), ("wi", wi), ("fi", fi)):
        assert so.count(tab) >= 1, "%s table not found in numpy's _generator" % name
    assert r == 3.6541528853610087963519472518
    assert inv_r == 0.27366123732975827203338247596
    assert struct.unpack("<256Q", ki)[1] == 0


def _numpy_sdist_header():
    """numpy's ziggurat_constants.h of NUMPY_REV from numpy's sdist on PyPI (the simple index pip
    uses, PIP_INDEX_URL if set), kept in a cache folder; (path, None) or (None, why not)."""
    import hashlib
    import re
    import tarfile
    import urllib.parse
    import urllib.request

    version = NUMPY_REV.lstrip("v")
    cache = os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "mwip-fmi", "numpy-src")
    header = os.path.join(cache, "ziggurat_constants-%s.h" % version)
    if os.path.exists(header):
        return header, None
    index = os.environ.get("PIP_INDEX_URL", "https://pypi.org/simple").rstrip("/")
    name = "numpy-%s.tar.gz" % version
    try:
        with urllib.request.urlopen("%s/numpy/" % index, timeout=60) as r:
            page = r.read().decode("utf-8", "replace")
        m = re.search(r'href="([^"]*/%s)#sha256=([0-9a-f]{64})"' % re.escape(name), page)
        if not m:
            return None, "%s is not on %s/numpy/" % (name, index)
        url = urllib.parse.urljoin("%s/numpy/" % index, m.group(1))
        os.makedirs(cache, exist_ok=True)
        tar = os.path.join(cache, name + ".%d.part" % os.getpid())
        with urllib.request.urlopen(url, timeout=300) as r, open(tar, "wb") as fh:
            shutil.copyfileobj(r, fh)
    except OSError as e:  # no network, a proxy refusing: the reason is the skip's
        return None, "cannot fetch numpy's sdist from %s (%s)" % (index, e)
    try:
        with open(tar, "rb") as fh:
            if hashlib.sha256(fh.read()).hexdigest() != m.group(2):
                return None, "%s from %s does not match its sha256" % (name, index)
        with tarfile.open(tar) as t:
            data = t.extractfile("numpy-%s/%s" % (version, HEADER_PATH)).read()
        with open(header + ".part", "wb") as fh:
            fh.write(data)
        os.replace(header + ".part", header)
    finally:
        os.unlink(tar)
    return header, None


HEADER_PATH = "numpy/random/src/distributions/ziggurat_constants.h"


def test_tables_file_is_generated(tmp_path):
    """mwip_rng_tables.h is exactly what gen_tables.py produces from numpy's header: from a
    numpy git clone (NUMPY_GIT_DIR), else from numpy's sdist of the same version on PyPI
    (skipped, with the reason, when neither can be had)."""
    out = str(tmp_path / "tables.h")
    gen = [sys.executable, os.path.join(TESTS, "gen_tables.py"), "-o", out]
    if NUMPY_GIT_DIR and os.path.isdir(NUMPY_GIT_DIR):
        subprocess.run(gen + ["--git-dir", NUMPY_GIT_DIR, "--rev", NUMPY_REV], check=True)
    else:
        header, why = _numpy_sdist_header()
        if header is None:
            pytest.skip("numpy's sources: NUMPY_GIT_DIR is not set and " + why)
        subprocess.run(gen + ["--header", header, "--origin", "numpy %s:%s" % (NUMPY_REV, HEADER_PATH)], check=True)
    with open(out, "rb") as a, open(os.path.join(HERE, "mwip_rng_tables.h"), "rb") as b:
        assert a.read() == b.read()


# ---------------------------------------------------------------- build hygiene

def test_exported_symbols(tmp_path):
    """Only mwip_rng_* symbols are exported and there is no writable
    static data (no global mutable state)."""
    if shutil.which("nm") is None:
        pytest.skip("nm not available")
    for extra in ([], ["-DMWIP_RNG_PORTABLE_128"]):
        obj = str(tmp_path / "mwip_rng.o")
        subprocess.run([CC] + WARN + ["-O2", "-c"] + extra +
                       [os.path.join(HERE, "mwip_rng.c"), "-o", obj], check=True)
        syms = subprocess.run(["nm", obj], check=True, stdout=subprocess.PIPE,
                              universal_newlines=True).stdout.split("\n")
        defined = [l.split() for l in syms if len(l.split()) == 3]
        exported = [n for _, t, n in defined if t.isupper()]
        assert exported and all(n.startswith("mwip_rng_") for n in exported), exported
        assert all(t == "T" for _, t, n in defined if t.isupper()), defined
        writable = [n for _, t, n in defined if t in "dDbBcCgGsS"]
        assert not writable, writable


def test_mingw_compiles(tmp_path):
    cc = shutil.which("x86_64-w64-mingw32-gcc")
    if cc is None:
        pytest.skip("mingw-w64 not installed")
    for extra in ([], ["-DMWIP_RNG_PORTABLE_128"]):
        subprocess.run([cc] + WARN + ["-O2", "-c"] + extra +
                       [os.path.join(HERE, "mwip_rng.c"), "-o", str(tmp_path / "w.o")],
                       check=True)
