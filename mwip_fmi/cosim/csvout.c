/*
 * The results' CSV rows in C (compiled on `pip install` as mwip_fmi.cosim._csvout, loaded with
 * ctypes by mwip_fmi.cosim.results): every value as printf's "%.17g" (17 significant digits, so
 * that reading the CSV back gives the same doubles, bit for bit), byte for byte what Python's
 * f"{v:.17g}" writes, NaN as "nan" whatever its sign bit.
 *
 * printf's "%.17g" costs about 0.5 us per value (glibc's exact multi-precision conversion), more
 * than a step of the standalone FMUs.  Here the 17 digits are computed exactly with integers
 * where that is cheap: a = m * 2^e2 (m < 2^53) times 10^q = 5^q * 2^q with 0 <= q <= 55 is the
 * integer m * 5^q (at most 181 bits) shifted by e2 + q, so the digits and their rounding
 * (to nearest, ties to even, as printf) are exact.  That covers 1e-39 <= |a| < 1e17; zero,
 * the rest, inf and NaN go through snprintf.
 *
 * The PyInit function exists only because setuptools builds this file as an extension module
 * (how pip compiles it); nothing imports it as one.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#if defined(_WIN32)
#define MWCSV_EXPORT __declspec(dllexport)
#else
#define MWCSV_EXPORT __attribute__((visibility("default")))
#endif

#define MAX_Q 55 /* 5^55 < 2^128 */

typedef struct {
    uint64_t hi, lo;
} u128;


/* a * b as (hi, lo), portable (no __int128: MSVC builds this file too) */
static void mul64(uint64_t a, uint64_t b, uint64_t *hi, uint64_t *lo) {
    uint64_t a0 = a & 0xffffffffu, a1 = a >> 32, b0 = b & 0xffffffffu, b1 = b >> 32;
    uint64_t p00 = a0 * b0, p01 = a0 * b1, p10 = a1 * b0, p11 = a1 * b1;
    uint64_t mid = (p00 >> 32) + (p01 & 0xffffffffu) + (p10 & 0xffffffffu);
    *lo = (mid << 32) | (p00 & 0xffffffffu);
    *hi = p11 + (p01 >> 32) + (p10 >> 32) + (mid >> 32);
}

/* 5^0 .. 5^MAX_Q, exactly (a table per call: no shared state between threads) */
static void init_pow5(u128 *pow5) {
    u128 p = {0, 1};
    int q;
    for (q = 0; q <= MAX_Q; q++) {
        uint64_t hi, lo, hi2, lo2;
        pow5[q] = p;
        mul64(p.lo, 5, &hi, &lo); /* p * 5, p < 2^128 / 5 for q < MAX_Q */
        mul64(p.hi, 5, &hi2, &lo2);
        p.lo = lo;
        p.hi = lo2 + hi;
    }
}

/* the 64 bits of the 192-bit w from bit `pos` on (zeros beyond) */
static uint64_t bits_at(const uint64_t w[3], int pos) {
    int limb = pos / 64, b = pos % 64;
    uint64_t x0 = limb < 3 ? w[limb] : 0, x1 = limb + 1 < 3 ? w[limb + 1] : 0;
    return b ? (x0 >> b) | (x1 << (64 - b)) : x0;
}

/* floor(a * 10^q) and whether to round it up (to nearest, ties to even), exactly; 0 when
 * a * 10^q is beyond what the integers here hold. */
static int scaled(const u128 *pow5, uint64_t m, int e2, int q, uint64_t *floor_out, int *up) {
    uint64_t w[3], hi, lo, hi2, lo2, c;
    int s = e2 + q;
    if (q < 0 || q > MAX_Q)
        return 0;
    /* w = m * 5^q, 192 bits */
    mul64(m, pow5[q].lo, &hi, &lo);
    mul64(m, pow5[q].hi, &hi2, &lo2);
    w[0] = lo;
    w[1] = hi + lo2;
    c = w[1] < hi;
    w[2] = hi2 + c;
    if (s >= 0) { /* an integer: it must stay below 2^63 */
        if (w[2] || w[1] || s > 62 || (w[0] >> (63 - s)))
            return 0;
        *floor_out = w[0] << s;
        *up = 0;
        return 1;
    }
    s = -s; /* shift right by s, s >= 1: bits s .. s+63 of w are the integer part, none above */
    if (s >= 192 || bits_at(w, s + 64) || bits_at(w, s + 128))
        return 0;
    *floor_out = bits_at(w, s);
    {
        int b = s - 1, bl = b / 64, bb = b % 64, i; /* the first fraction bit, and any below it */
        uint64_t half = (w[bl] >> bb) & 1, below = bb ? w[bl] & (((uint64_t)1 << bb) - 1) : 0;
        for (i = 0; i < bl; i++)
            below |= w[i];
        *up = half && (below || (*floor_out & 1));
    }
    return 1;
}

static const uint64_t P16 = 10000000000000000ULL, P17 = 100000000000000000ULL;

/* "%.17g" of a finite a > 0 into out (no sign), or -1 when the integers do not reach it */
static int fast17(const u128 *pow5, double a, char *out) {
    uint64_t bits, m, d;
    int e2, E, up, tries, nd, n = 0, i;
    char dig[18];
    memcpy(&bits, &a, 8);
    e2 = (int)((bits >> 52) & 0x7ff);
    if (e2 == 0)
        return -1; /* subnormal */
    m = (bits & (((uint64_t)1 << 52) - 1)) | ((uint64_t)1 << 52);
    e2 -= 1075;
    E = (int)floor(log10(a));
    for (tries = 0;; tries++) {
        if (tries > 3 || !scaled(pow5, m, e2, 16 - E, &d, &up))
            return -1;
        if (d >= P17)
            E++;
        else if (d < P16)
            E--;
        else
            break;
    }
    d += (uint64_t)up;
    if (d == P17) {
        d = P16;
        E++;
    }
    for (i = 16; i >= 0; i--) {
        dig[i] = (char)('0' + d % 10);
        d /= 10;
    }
    for (nd = 17; nd > 1 && dig[nd - 1] == '0'; nd--)
        ;
    if (E >= -4 && E < 17) {
        if (E >= 0) {
            for (i = 0; i <= E; i++)
                out[n++] = i < nd ? dig[i] : '0';
            if (nd > E + 1) {
                out[n++] = '.';
                for (i = E + 1; i < nd; i++)
                    out[n++] = dig[i];
            }
        } else {
            out[n++] = '0';
            out[n++] = '.';
            for (i = 0; i < -E - 1; i++)
                out[n++] = '0';
            for (i = 0; i < nd; i++)
                out[n++] = dig[i];
        }
    } else {
        int x = E < 0 ? -E : E;
        out[n++] = dig[0];
        if (nd > 1) {
            out[n++] = '.';
            for (i = 1; i < nd; i++)
                out[n++] = dig[i];
        }
        out[n++] = 'e';
        out[n++] = E < 0 ? '-' : '+';
        if (x >= 100)
            out[n++] = (char)('0' + x / 100);
        out[n++] = (char)('0' + x / 10 % 10);
        out[n++] = (char)('0' + x % 10);
    }
    return n;
}

/* one value, at most 24 characters */
static int format17(const u128 *pow5, double v, char *out) {
    int n;
    if (v != v) {
        memcpy(out, "nan", 3);
        return 3;
    }
    if (v != 0 && !isinf(v)) {
        double a = v < 0 ? -v : v;
        n = fast17(pow5, a, out + (v < 0));
        if (n >= 0) {
            if (v < 0)
                out[0] = '-';
            return n + (v < 0);
        }
    }
    {
        char tmp[40];
        n = snprintf(tmp, sizeof tmp, "%.17g", v);
        if (n < 0 || n > 24)
            return -1;
        memcpy(out, tmp, (size_t)n);
        return n;
    }
}

#define MWCSV_MAX_CHARS 26 /* a value and its separator (\r\n at the end of a row) */

/* Rows [0, n_rows) of the row-major table `data` (n_cols values a row) as CSV lines into buf,
 * which has room for n_rows * n_cols * MWCSV_MAX_CHARS bytes (`cap`, checked).  Returns the
 * bytes written, or -1 for a bad size. */
MWCSV_EXPORT int64_t mwcsv_rows(const double *data, int64_t n_rows, int32_t n_cols, char *buf, int64_t cap) {
    int64_t r, n = 0;
    int32_t c;
    u128 pow5[MAX_Q + 1];
    init_pow5(pow5);
    if (n_rows < 0 || n_cols < 1 || cap < 0 || n_rows > cap / MWCSV_MAX_CHARS / n_cols)
        return -1;
    for (r = 0; r < n_rows; r++) {
        const double *row = data + r * n_cols;
        for (c = 0; c < n_cols; c++) {
            int k = format17(pow5, row[c], buf + n);
            if (k < 0)
                return -1;
            n += k;
            if (c + 1 < n_cols) {
                buf[n++] = ',';
            } else { /* the line end of Python's csv module (RFC 4180) */
                buf[n++] = '\r';
                buf[n++] = '\n';
            }
        }
    }
    return n;
}

MWCSV_EXPORT int mwcsv_max_chars(void) { return MWCSV_MAX_CHARS; }

MWCSV_EXPORT void *PyInit__csvout(void) { return NULL; }
