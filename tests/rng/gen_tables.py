#!/usr/bin/env python3
"""Generate mwip_rng_tables.h: the 256-layer ziggurat tables used by
numpy.random.Generator.standard_normal (float64 path).

Why the values are *read* rather than *computed*
------------------------------------------------
The tables are the Marsaglia & Tsang (2000) ziggurat for the normal
distribution, 256 layers, r = 3.6541528853610088, layer area
v ~= 0.0049286732339746, 52-bit integer comparisons:

    x[255] = r,  x[i] = sqrt(-2 log(v / x[i+1] + f(x[i+1]))),  f(x) = exp(-x^2/2)
    wi[i] = x[i] / 2^52 (wi[0] = v / f(r) / 2^52)
    fi[i] = f(x[i])     (fi[0] = 1)
    ki[i] = floor(2^52 x[i-1] / x[i])  (ki[0] = floor(2^52 r f(r) / v), ki[1] = 0)

numpy's table values (numpy/random/src/distributions/ziggurat_constants.h)
agree with that recurrence only to ~1e-15 relative: they differ in the last
bits from every evaluation we tried (float64, 64/80/113/200-bit mpmath,
several values of v, floor vs round for ki).  Since standard_normal must be
bit-identical to numpy, this script takes numpy's numbers from that header
and re-emits them as exact C99 hexadecimal floating constants.  The
recurrence above is still evaluated here, as a sanity check that the parsed
arrays are complete, in order, and really are that ziggurat.

Only the double-precision normal tables (ki_double, wi_double, fi_double,
ziggurat_nor_r, ziggurat_nor_inv_r) are emitted.

Usage
-----
    python3 gen_tables.py [--header PATH [--origin TEXT] | --git-dir DIR [--rev REV]] [-o OUT]

Default input: `git --git-dir=$NUMPY_GIT_DIR show
v2.4.6:numpy/random/src/distributions/ziggurat_constants.h`.
Default output: mwip_rng_tables.h next to this script.  Output is
deterministic (no timestamps), so re-running must reproduce the file
byte-for-byte; test_rng.py checks that, and also checks the compiled tables
against the bytes inside the installed numpy's _generator extension.
"""

import argparse
import hashlib
import math
import os
import re
import subprocess
import sys

HEADER_PATH_IN_NUMPY = "numpy/random/src/distributions/ziggurat_constants.h"
DEFAULT_GIT_DIR = os.environ.get("NUMPY_GIT_DIR", "")
DEFAULT_REV = "v2.4.6"
HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_OUT = os.path.join(HERE, "..", "..", "mwip_fmi", "fmu", "standalone", "c", "mwip_rng_tables.h")

N52 = 2.0 ** 52


def read_header(args):
    if args.header:
        with open(args.header, "rb") as fh:
            data = fh.read()
        origin = args.origin or os.path.basename(args.header)
    else:
        data = subprocess.run(
            ["git", "--git-dir=" + args.git_dir, "show",
             "%s:%s" % (args.rev, HEADER_PATH_IN_NUMPY)],
            check=True, stdout=subprocess.PIPE).stdout
        origin = "numpy %s:%s" % (args.rev, HEADER_PATH_IN_NUMPY)
    return data, origin


def parse_array(text, name, kind):
    m = re.search(r"static\s+const\s+\w+\s+%s\s*\[\s*\]\s*=\s*\{(.*?)\}\s*;"
                  % re.escape(name), text, re.S)
    if not m:
        raise SystemExit("array %s not found in header" % name)
    items = [s.strip() for s in m.group(1).split(",")]
    items = [s for s in items if s]
    out = []
    for s in items:
        if kind == "u64":
            mm = re.fullmatch(r"0[xX]([0-9A-Fa-f]+)(?:[uU][lL]{0,2}|[lL]{1,2}[uU]?)?", s)
            if not mm:
                raise SystemExit("bad integer literal %r in %s" % (s, name))
            out.append(int(mm.group(1), 16))
        else:
            mm = re.fullmatch(r"([-+0-9.eE]+)", s)
            if not mm:
                raise SystemExit("bad double literal %r in %s" % (s, name))
            # Python's float() is correctly rounded, as is a conforming C
            # compiler's decimal-literal conversion, so this is the double
            # numpy's compiler stored.
            out.append(float(mm.group(1)))
    if len(out) != 256:
        raise SystemExit("%s has %d entries, expected 256" % (name, len(out)))
    return out


def parse_scalar(text, name):
    m = re.search(r"static\s+const\s+double\s+%s\s*=\s*([-+0-9.eE]+)\s*;"
                  % re.escape(name), text)
    if not m:
        raise SystemExit("scalar %s not found in header" % name)
    return m.group(1), float(m.group(1))


def recurrence(r, v):
    """Marsaglia-Tsang 256-layer normal ziggurat evaluated in float64."""
    ki = [0] * 256
    wi = [0.0] * 256
    fi = [0.0] * 256
    x1 = r
    wi[255] = x1 / N52
    fi[255] = math.exp(-0.5 * x1 * x1)
    ki[0] = int(x1 * fi[255] / v * N52)
    wi[0] = v / fi[255] / N52
    fi[0] = 1.0
    for i in range(254, 0, -1):
        x = math.sqrt(-2.0 * math.log(v / x1 + fi[i + 1]))
        ki[i + 1] = int(x / x1 * N52)
        wi[i] = x / N52
        fi[i] = math.exp(-0.5 * x * x)
        x1 = x
    ki[1] = 0
    return ki, wi, fi


def sanity_check(ki, wi, fi, r, inv_r):
    if ki[1] != 0 or fi[0] != 1.0:
        raise SystemExit("unexpected ki[1]/fi[0]")
    if wi[255] * N52 != r:
        raise SystemExit("wi[255]*2^52 != ziggurat_nor_r")
    if abs(inv_r * r - 1.0) > 1e-15:
        raise SystemExit("ziggurat_nor_inv_r is not 1/ziggurat_nor_r")
    if any(not (fi[i] > fi[i + 1]) for i in range(1, 255)):
        raise SystemExit("fi not strictly decreasing")
    # exact layer area for r, then the recurrence
    v = r * math.exp(-0.5 * r * r) + math.sqrt(math.pi / 2) * math.erfc(r / math.sqrt(2))
    k2, w2, f2 = recurrence(r, v)
    dw = max(abs(a - b) / b for a, b in zip(wi, w2))
    df = max(abs(a - b) / b for a, b in zip(fi, f2))
    dk = max(abs(a - b) for a, b in zip(ki, k2)) / N52
    if dw > 1e-12 or df > 1e-12 or dk > 1e-12:
        raise SystemExit("header tables do not match the ziggurat recurrence "
                         "(rel. dev. wi %.3g fi %.3g ki %.3g)" % (dw, df, dk))
    return dw, df, dk


def c_double(x):
    h = float(x).hex()           # e.g. 0x1.d3b5c5b1fd0e0p-50
    assert float.fromhex(h) == x
    return h


def emit(ki, wi, fi, r_src, r, inv_src, inv_r, origin, sha, devs):
    L = []
    L.append("/* GENERATED by gen_tables.py -- do not edit.")
    L.append(" *")
    L.append(" * 256-layer normal ziggurat (Marsaglia & Tsang), float64 tables, as used by")
    L.append(" * numpy.random.Generator.standard_normal.  Values taken from")
    L.append(" *   %s" % origin)
    L.append(" *   sha256 %s" % sha)
    L.append(" * and written as exact C99 hexadecimal floating constants.")
    L.append(" * Max deviation from the float64 recurrence: wi %.2e, fi %.2e (relative), ki %.2e*2^52." % devs)
    L.append(" * Included only by mwip_rng.c; all objects have internal linkage. */")
    L.append("#ifndef MWIP_RNG_TABLES_H")
    L.append("#define MWIP_RNG_TABLES_H")
    L.append("")
    L.append("/* ziggurat_nor_r = %s */" % r_src)
    L.append("static const double mwip_zig_nor_r = %s;" % c_double(r))
    L.append("/* ziggurat_nor_inv_r = %s (numpy's literal, not computed 1/r) */" % inv_src)
    L.append("static const double mwip_zig_nor_inv_r = %s;" % c_double(inv_r))
    L.append("")

    def block(decl, vals, fmt, per):
        L.append(decl + " = {")
        for i in range(0, 256, per):
            chunk = ", ".join(fmt(v) for v in vals[i:i + per])
            L.append("    " + chunk + ("," if i + per < 256 else ""))
        L.append("};")
        L.append("")

    block("static const uint64_t mwip_zig_ki[256]", ki,
          lambda v: "UINT64_C(0x%016X)" % v, 3)
    block("static const double mwip_zig_wi[256]", wi, c_double, 3)
    block("static const double mwip_zig_fi[256]", fi, c_double, 3)
    L.append("#endif /* MWIP_RNG_TABLES_H */")
    return "\n".join(L) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--header", help="path to numpy's ziggurat_constants.h")
    g.add_argument("--git-dir", default=DEFAULT_GIT_DIR,
                   help="numpy git dir (default %(default)s)")
    ap.add_argument("--rev", default=DEFAULT_REV, help="numpy revision (default %(default)s)")
    ap.add_argument("--origin", help="with --header: where the header comes from, as the output names it "
                    "(e.g. numpy's sdist of --rev: 'numpy v2.4.6:%s')" % HEADER_PATH_IN_NUMPY)
    ap.add_argument("-o", "--output", default=DEFAULT_OUT)
    args = ap.parse_args(argv)

    data, origin = read_header(args)
    text = data.decode("ascii")
    ki = parse_array(text, "ki_double", "u64")
    wi = parse_array(text, "wi_double", "f64")
    fi = parse_array(text, "fi_double", "f64")
    r_src, r = parse_scalar(text, "ziggurat_nor_r")
    inv_src, inv_r = parse_scalar(text, "ziggurat_nor_inv_r")
    devs = sanity_check(ki, wi, fi, r, inv_r)
    out = emit(ki, wi, fi, r_src, r, inv_src, inv_r, origin,
               hashlib.sha256(data).hexdigest(), devs)
    with open(args.output, "w", newline="\n") as fh:
        fh.write(out)
    print("wrote %s (deviation from recurrence: wi %.2e fi %.2e ki %.2e)"
          % (args.output, *devs), file=sys.stderr)


if __name__ == "__main__":
    main()
