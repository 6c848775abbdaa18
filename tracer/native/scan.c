/* The NFF reader's tokenizer (tracer/native/scan.py): white-space separated tokens of an ASCII
 * text, each with its offsets and, where it is a plain decimal number, its value.
 *
 * Tokens are what Python's str.split() makes of ASCII text: runs of bytes other than 9-13,
 * 28-31 and 32. A token is a number when it matches [-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?
 * in full (tracer/loaders/nff.py's _NUMBER); its value is then the double nearest to it, as
 * Python's float() gives: exactly m * 10^e or m / 10^e when the digits m fit in 53 bits and
 * |e| <= 22 (both operands exact, one correctly rounded operation: Clinger's fast path), else
 * glibc's strtod_l in the C locale (correctly rounded too). Every other token gets NaN and no
 * flag, and Python's float() decides (the reader's error paths are Python's). Bits 2-4 of a
 * token's flags name the entities the reader reads in runs: 1 's', 2 'p', 3 'c', 4 'pp'.
 *
 * Built by setup.py into _scan.so beside this file, a plain shared object for ctypes. */
#define _GNU_SOURCE
#include <locale.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>

enum { RF_NUMBER = 1, RF_DIGITS = 2 };

static const double POW10[23] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,
                                 1e8,  1e9,  1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
                                 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

static int is_space(unsigned char c) {
    return c == 32 || (c >= 9 && c <= 13) || (c >= 28 && c <= 31);
}
static int is_digit(unsigned char c) { return c >= '0' && c <= '9'; }

static locale_t c_locale(void) {
    static locale_t loc = (locale_t)0;
    if (loc == (locale_t)0) loc = newlocale(LC_ALL_MASK, "C", (locale_t)0);
    return loc;
}

/* How many tokens s[0:n] holds. */
int64_t rf_scan_count(const char *s, int64_t n) {
    int64_t count = 0;
    int in = 0;
    for (int64_t i = 0; i < n; i++) {
        int sp = is_space((unsigned char)s[i]);
        if (!sp && !in) count++;
        in = !sp;
    }
    return count;
}

/* One token s[a:b]: its flags, and its value in *out (NaN if not a number). s[b] must be a
 * space or the string's terminating NUL (strtod_l stops there). */
static int number(const char *s, int64_t a, int64_t b, double *out) {
    int64_t i = a;
    int neg = 0, flags = 0;
    *out = NAN;
    if (s[i] == '+' || s[i] == '-') neg = s[i++] == '-';
    uint64_t m = 0;
    int frac = 0, intd = 0, fracd = 0, exact = 1;
    while (i < b && is_digit((unsigned char)s[i])) {
        if (m < 100000000000000000ULL) {
            m = m * 10 + (uint64_t)(s[i] - '0');
        } else {
            exact = 0;
        }
        i++, intd++;
    }
    if (intd == b - a) flags |= RF_DIGITS;
    if (i < b && s[i] == '.') {
        i++;
        while (i < b && is_digit((unsigned char)s[i])) {
            if (m < 100000000000000000ULL) {
                    m = m * 10 + (uint64_t)(s[i] - '0');
                frac++;
            } else {
                exact = 0;
            }
            i++, fracd++;
        }
    }
    if (intd + fracd == 0) return 0;
    int64_t e = 0;
    if (i < b && (s[i] == 'e' || s[i] == 'E')) {
        i++;
        int eneg = 0;
        if (i < b && (s[i] == '+' || s[i] == '-')) eneg = s[i++] == '-';
        int ed = 0;
        while (i < b && is_digit((unsigned char)s[i])) {
            if (e < 100000) e = e * 10 + (s[i] - '0');
            i++, ed++;
        }
        if (ed == 0) return 0;
        if (eneg) e = -e;
    }
    if (i != b) return 0;
    int64_t e10 = e - frac;
    if (exact && m <= (1ULL << 53) && e10 >= -22 && e10 <= 22) {
        double v = (double)m;
        v = e10 >= 0 ? v * POW10[e10] : v / POW10[-e10];
        *out = neg ? -v : v;
    } else {
        char *end = NULL;
        double v = strtod_l(s + a, &end, c_locale());
        if (end != s + b) return 0;
        *out = v;
    }
    return flags | RF_NUMBER;
}

/* Fill start/end (byte offsets), value and flags for every token of s[0:n] (arrays of
 * rf_scan_count(s, n) entries); s[n] must be NUL. Returns the number of tokens. */
int64_t rf_scan(const char *s, int64_t n, int64_t *start, int64_t *end, double *value,
                uint8_t *flags) {
    int64_t k = 0, i = 0;
    while (i < n) {
        while (i < n && is_space((unsigned char)s[i])) i++;
        if (i >= n) break;
        int64_t a = i;
        while (i < n && !is_space((unsigned char)s[i])) i++;
        start[k] = a;
        end[k] = i;
        int f = number(s, a, i, &value[k]);
        if (i - a == 1 && (s[a] == 's' || s[a] == 'p' || s[a] == 'c'))
            f |= (s[a] == 's' ? 1 : s[a] == 'p' ? 2 : 3) << 2;
        else if (i - a == 2 && s[a] == 'p' && s[a + 1] == 'p')
            f |= 4 << 2;
        flags[k] = (uint8_t)f;
        k++;
    }
    return k;
}
