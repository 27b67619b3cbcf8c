/* armctl.log._fastjson: the C parser of armctl.log.fastjson's layouts (optional speed-up).
 *
 * parse(raw, starts, ends, program) -> (n, ints, floats, widths, kept) | None
 *
 *   raw        a buffer (a decompressed chunk)
 *   starts     int64 buffer: where each message starts in raw
 *   ends       int64 buffer: where each message ends (the same count)
 *   program    (width, ops, literals, n_int, n_float), made by fastjson.Program:
 *     width    the numpy layout's row width: only the first `width` bytes of a message are
 *              looked at (the whole message must fit when the program ends with END whole)
 *     ops      bytes, records of 4 int32 (native order): op, a, b, c
 *     literals tuple of bytes (the LIT, SELECT and CHOICE operands)
 *
 * Each message is read from its first byte by the ops, in order:
 *
 *   LIT a          literals[a] here
 *   INT a b        an integer up to the first ',' (flag BRACE: or '}'), which is not taken:
 *                  JSON digits, no leading zero, 1 to 18 digits, a '-' first with flag
 *                  SIGNED; stored in int column a (-1: checked only). Flag LAZY: the bytes
 *                  up to the first ',' are not checked (only that there is at least one and
 *                  no '"'), unless the message is kept (see SELECT): then as above
 *   SELECT a b     literals[a] here: the message is kept, literals[b]: it is skipped (its
 *                  layout checked, nothing of it read); neither: refused
 *   LIST a b       a list's numbers up to the first ']' (not taken): numbers or nulls
 *                  (NaN) separated by ',', b of them (-1: as many as in the first kept
 *                  message), appended to float column a's row. In a skipped message: at
 *                  least one byte and no '"' up to the first ']'
 *   CHOICE a b     one of literals[a .. a+b) here (none is a prefix of another)
 *   END a          a = 1: the message ends here; a = 0: the rest is not looked at
 *
 * The first message that does not follow the ops makes the result None, and so does any
 * number this parser does not convert exactly (below): the caller then reads the messages
 * another way. Otherwise: n kept messages, a tuple of n_int bytes (n int64 each), a tuple of
 * n_float bytes (n * widths[i] float64 each, row-major), the widths, and `kept` (bytes, one
 * 0/1 per message) when the program has a SELECT, else None.
 *
 * Numbers follow the JSON grammar exactly (-?(0|[1-9][0-9]*)(\.[0-9]+)?([eE][+-]?[0-9]+)?)
 * and come out as the double orjson.loads gives (an integer such as "-0" or "7": the
 * integer's value as a float, so "-0" is 0.0 while "-0.0" is -0.0). With M the decimal
 * digits from the first non-zero one (at most 19, else refused) and E the decimal exponent
 * (value = M * 10**E):
 *   - M == 0: a zero (whatever E);
 *   - M <= 2**53 and |E| <= 22: one IEEE multiplication or division by an exact power of
 *     ten (Clinger's fast path: one correctly rounded operation on exact operands);
 *   - -54 <= E <= 27: exact integer arithmetic in 128 bits (5**54 < 2**127, 5**27 < 2**63),
 *     rounded once to the nearest double, ties to even: M * 5**E, or q = floor(M * 2**s /
 *     5**-E) (55 or 56 bits) and whether a remainder is left, then scaled by a power of two
 *     (exact: every such value is a normal double);
 *   - anything else is refused. No strtod (nor anything that depends on the locale).
 *
 * The GIL is released while the messages are read.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <float.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

enum { OP_LIT = 1, OP_INT = 2, OP_SELECT = 3, OP_LIST = 4, OP_CHOICE = 5, OP_END = 6 };
enum { F_SIGNED = 1, F_LAZY = 2, F_BRACE = 4 };

#define MAX_COLS 8          /* int or float output columns */
#define MAX_LAZY 8          /* LAZY integers per message */
#define MAX_INT_DIGITS 18   /* as fastjson.MAX_INT_DIGITS */
#define MAX_SIG_DIGITS 19   /* a number's significant digits (below 2**64) */
#define MAX_WIDTH (1 << 20) /* a sane bound on a program's width */

#if defined(FLT_EVAL_METHOD) && FLT_EVAL_METHOD == 0
#define EXACT_DOUBLES 1 /* double operations round to double (not to x87 extended) */
#else
#define EXACT_DOUBLES 0 /* every number other than zero is refused */
#endif

typedef struct {
    int32_t op, a, b, c;
} op_t;

typedef struct {
    Py_ssize_t width, n_ops, n_lits;
    int n_int, n_float, has_select;
    const op_t *ops;
    const unsigned char **lit;
    Py_ssize_t *lit_len;
    Py_ssize_t fixed[MAX_COLS]; /* a float column's values per message; -1: the first's */
} prog_t;

typedef struct {
    int64_t ints[MAX_COLS];
    Py_ssize_t lazy_lo[MAX_LAZY], lazy_hi[MAX_LAZY];
    int lazy_col[MAX_LAZY], lazy_flags[MAX_LAZY], n_lazy;
    int keep;
    Py_ssize_t fcount[MAX_COLS];
    double *f[MAX_COLS]; /* this message's values of each float column (room: fcap) */
    Py_ssize_t fcap;
} row_t;

static const double F10[23] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,
                               1e8,  1e9,  1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
                               1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

#define MAX_EXACT_E 27   /* m * 10**e exactly for 0 <= e <= 27 (5**27 < 2**63) */
#define MIN_EXACT_E (-54) /* m / 10**k exactly for k <= 54 (5**54 < 2**127) */

static inline int is_digit(unsigned char c) { return c >= '0' && c <= '9'; }

#ifdef __SIZEOF_INT128__
__extension__ typedef unsigned __int128 u128;

static u128 P5[-MIN_EXACT_E + 1]; /* 5**k, made at import */

static void make_powers(void) {
    P5[0] = 1;
    for (int k = 1; k <= -MIN_EXACT_E; k++) P5[k] = P5[k - 1] * 5;
}

static inline int bits64(uint64_t x) { /* x > 0 */
#if defined(__GNUC__) || defined(__clang__)
    return 64 - __builtin_clzll(x);
#else
    int n = 0;
    while (x) {
        n++;
        x >>= 1;
    }
    return n;
#endif
}

static inline int bits128(u128 x) { /* x > 0 */
    uint64_t hi = (uint64_t)(x >> 64);
    return hi ? 64 + bits64(hi) : bits64((uint64_t)x);
}

/* q plus a fraction below 1 (sticky: nonzero if there is one) rounded to 53 bits, ties to
   even; *shift: the bits dropped (a sticky q has at least 55 bits) */
static inline uint64_t round53(u128 q, int sticky, int *shift) {
    int nb = bits128(q);
    if (nb <= 53) {
        *shift = 0;
        return (uint64_t)q;
    }
    int sh = nb - 53;
    uint64_t mant = (uint64_t)(q >> sh);
    u128 low = q & ((((u128)1) << sh) - 1);
    u128 half = ((u128)1) << (sh - 1);
    if (low > half || (low == half && (sticky || (mant & 1)))) mant++; /* 2**53 at most */
    *shift = sh;
    return mant;
}

/* m * 10**e (m > 0, MIN_EXACT_E <= e <= MAX_EXACT_E) correctly rounded: every such value is
   a normal double, so the one rounding is that of the 53-bit mantissa */
static int exact_scaled(uint64_t m, int e, double *out) {
    int sh;
    if (e >= 0) {
        u128 p = (u128)m * P5[e]; /* exact: below 2**64 * 2**63 */
        uint64_t mant = round53(p, 0, &sh);
        *out = ldexp((double)mant, sh + e);
        return 0;
    }
    /* m / 10**k = m / 5**k * 2**-k: q = floor(m * 2**s / 5**k) with 55 or 56 bits, and
       whether a remainder is left */
    u128 d = P5[-e], q, r;
    int s = 55 + bits128(d) - bits64(m);
    if (s < 0) s = 0;
    if (bits128(d) <= 64) { /* m * 2**s has at most 55 + 64 bits */
        u128 n = ((u128)m) << s;
        q = n / d;
        r = n % d;
    } else { /* m < d: the quotient's bits one by one (r < d < 2**127: 2r fits) */
        int t = bits128(d) - bits64(m) - 1; /* m * 2**t < d: those bits are zeros */
        r = ((u128)m) << t;
        q = 0;
        for (int i = t; i < s; i++) {
            r <<= 1;
            q <<= 1;
            if (r >= d) {
                r -= d;
                q |= 1;
            }
        }
    }
    uint64_t mant = round53(q, r != 0, &sh);
    *out = ldexp((double)mant, sh - s + e);
    return 0;
}
#else
static void make_powers(void) {}

static int exact_scaled(uint64_t m, int e, double *out) {
    (void)m;
    (void)e;
    (void)out;
    return -1; /* no 128-bit integers: refused */
}
#endif

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
#define SWAR 1 /* eight digits at a time in a 64-bit word (its first byte the lowest) */
#else
#define SWAR 0
#endif

/* digits of x, 0 < x < 10**8 */
static inline int digits8(uint64_t x) {
    int n = 1;
    for (uint64_t t = 10; n < 8 && x >= t; t *= 10) n++;
    return n;
}

/* the digits from s[q] on (up to lim) into *m, *nsig its significant digits so far (leading
   zeros are not); past MAX_SIG_DIGITS the others are left out and *too_long is set. Returns
   where the digits end */
static inline Py_ssize_t digit_run(const unsigned char *s, Py_ssize_t q, Py_ssize_t lim,
                                   uint64_t *m, int *nsig, int *too_long) {
#if SWAR
    while (q + 8 <= lim && *nsig <= MAX_SIG_DIGITS - 8) { /* *m * 10**8 + x: below 10**19 */
        uint64_t w;
        memcpy(&w, s + q, 8);
        if ((w & 0xF0F0F0F0F0F0F0F0ULL) != 0x3030303030303030ULL ||
            ((w + 0x0606060606060606ULL) & 0xF0F0F0F0F0F0F0F0ULL) != 0x3030303030303030ULL)
            break; /* not eight digits */
        uint64_t x = w - 0x3030303030303030ULL;
        x = (x * 10 + (x >> 8)) & 0x00FF00FF00FF00FFULL;
        x = (x * 100 + (x >> 16)) & 0x0000FFFF0000FFFFULL;
        x = (x * 10000 + (x >> 32)) & 0xFFFFFFFFULL;
        if (*m != 0) {
            *nsig += 8;
        } else if (x != 0) {
            *nsig = digits8(x);
        }
        *m = *m * 100000000ULL + x;
        q += 8;
    }
#endif
    while (q < lim && is_digit(s[q])) {
        unsigned d = (unsigned)(s[q] - '0');
        if (*m != 0 || d != 0) {
            if (*nsig < MAX_SIG_DIGITS) {
                *m = *m * 10 + d;
                (*nsig)++;
            } else {
                *too_long = 1;
            }
        }
        q++;
    }
    return q;
}

/* the JSON number at *pos (the bytes up to lim); 0 and *pos after it, or -1: refused */
static int parse_number(const unsigned char *s, Py_ssize_t *pos, Py_ssize_t lim, double *out) {
    Py_ssize_t q = *pos;
    int neg = 0, is_float = 0, nsig = 0, too_long = 0;
    uint64_t m = 0;
    Py_ssize_t e10 = 0;
    if (q < lim && s[q] == '-') {
        neg = 1;
        q++;
    }
    if (q >= lim || !is_digit(s[q])) return -1;
    if (s[q] == '0') {
        q++; /* a digit after it: the list refuses it (not ',' nor ']') */
    } else {
        q = digit_run(s, q, lim, &m, &nsig, &too_long);
    }
    if (q < lim && s[q] == '.') {
        q++;
        is_float = 1;
        if (q >= lim || !is_digit(s[q])) return -1;
        Py_ssize_t f0 = q;
        q = digit_run(s, q, lim, &m, &nsig, &too_long);
        e10 -= q - f0;
    }
    if (q < lim && (s[q] == 'e' || s[q] == 'E')) {
        q++;
        is_float = 1;
        int eneg = 0;
        Py_ssize_t ex = 0;
        if (q < lim && (s[q] == '+' || s[q] == '-')) {
            eneg = s[q] == '-';
            q++;
        }
        if (q >= lim || !is_digit(s[q])) return -1;
        while (q < lim && is_digit(s[q])) {
            if (ex < 1000000) ex = ex * 10 + (s[q] - '0');
            q++;
        }
        e10 += eneg ? -ex : ex;
    }
    *pos = q;
    if (m == 0 && !too_long) { /* a zero: -0.0 only written as a float (an integer -0: 0) */
        *out = neg && is_float ? -0.0 : 0.0;
        return 0;
    }
    if (too_long || !EXACT_DOUBLES) return -1;
    double d;
    if (m <= (1ULL << 53) && e10 >= -22 && e10 <= 22) {
        d = e10 >= 0 ? (double)m * F10[e10] : (double)m / F10[-e10];
    } else if (e10 >= MIN_EXACT_E && e10 <= MAX_EXACT_E) {
        if (exact_scaled(m, (int)e10, &d) < 0) return -1;
    } else {
        return -1;
    }
    *out = neg ? -d : d;
    return 0;
}

/* the integer at pos as fastjson's _Rows.ints reads it, up to the first non-digit (*stop);
   0 or -1 */
static inline int int_at(const unsigned char *s, Py_ssize_t pos, Py_ssize_t lim, int is_signed,
                         int64_t *out, Py_ssize_t *stop) {
    int neg = 0;
    if (is_signed && pos < lim && s[pos] == '-') { /* "-" alone: no digit, refused */
        neg = 1;
        pos++;
    }
    Py_ssize_t q = pos;
    int64_t v = 0;
    while (q < lim && is_digit(s[q])) {
        if (q - pos >= MAX_INT_DIGITS) return -1;
        v = v * 10 + (s[q] - '0');
        q++;
    }
    if (q == pos || (q - pos > 1 && s[pos] == '0')) return -1;
    *out = neg ? -v : v;
    *stop = q;
    return 0;
}

/* an integer exactly filling [lo, hi) as fastjson's _Rows.ints reads it; 0 or -1 */
static int int_value(const unsigned char *s, Py_ssize_t lo, Py_ssize_t hi, int is_signed,
                     int64_t *out) {
    int neg = 0;
    if (is_signed && hi - lo > 1 && s[lo] == '-') {
        neg = 1;
        lo++;
    }
    Py_ssize_t nd = hi - lo;
    if (nd < 1 || nd > MAX_INT_DIGITS || (nd > 1 && s[lo] == '0')) return -1;
    int64_t v = 0;
    for (Py_ssize_t i = lo; i < hi; i++) {
        if (!is_digit(s[i])) return -1;
        v = v * 10 + (s[i] - '0');
    }
    *out = neg ? -v : v;
    return 0;
}

static inline int lit_at(const prog_t *p, int32_t i, const unsigned char *s, Py_ssize_t pos,
                         Py_ssize_t lim) {
    Py_ssize_t n = p->lit_len[i];
    return pos + n <= lim && memcmp(s + pos, p->lit[i], (size_t)n) == 0;
}

/* one message (len bytes at s) through the program into row; 0, or -1: refused */
static int parse_row(const prog_t *p, const unsigned char *s, Py_ssize_t len, row_t *row) {
    Py_ssize_t lim = len < p->width ? len : p->width, pos = 0;
    row->keep = 1;
    row->n_lazy = 0;
    for (int c = 0; c < p->n_float; c++) row->fcount[c] = 0;
    for (Py_ssize_t k = 0; k < p->n_ops; k++) {
        const op_t *op = &p->ops[k];
        switch (op->op) {
        case OP_LIT:
            if (!lit_at(p, op->a, s, pos, lim)) return -1;
            pos += p->lit_len[op->a];
            break;
        case OP_INT: {
            int brace = (op->b & F_BRACE) != 0;
            Py_ssize_t q = pos;
            if (op->b & F_LAZY) { /* up to the first ',', no '"': read if the message is kept */
                while (q < lim && s[q] != ',' && !(brace && s[q] == '}')) {
                    if (s[q] == '"') return -1;
                    q++;
                }
                if (q >= lim || q == pos) return -1;
                int i = row->n_lazy++;
                row->lazy_lo[i] = pos;
                row->lazy_hi[i] = q;
                row->lazy_col[i] = op->a;
                row->lazy_flags[i] = op->b;
            } else { /* digits then the ',': the digits are all up to the first ',' */
                int64_t v;
                if (int_at(s, pos, lim, op->b & F_SIGNED, &v, &q) < 0) return -1;
                if (q >= lim || !(s[q] == ',' || (brace && s[q] == '}'))) return -1;
                if (op->a >= 0) row->ints[op->a] = v;
            }
            pos = q;
            break;
        }
        case OP_SELECT:
            if (lit_at(p, op->a, s, pos, lim)) {
                pos += p->lit_len[op->a];
            } else if (lit_at(p, op->b, s, pos, lim)) {
                pos += p->lit_len[op->b];
                row->keep = 0;
            } else {
                return -1;
            }
            break;
        case OP_LIST: {
            if (!row->keep) {
                Py_ssize_t q = pos;
                while (q < lim && s[q] != ']') {
                    if (s[q] == '"') return -1;
                    q++;
                }
                if (q >= lim || q == pos) return -1;
                pos = q;
                break;
            }
            int c = op->a;
            Py_ssize_t count = 0;
            for (;;) {
                double v;
                if (pos + 4 <= lim && memcmp(s + pos, "null", 4) == 0) {
                    v = Py_NAN;
                    pos += 4;
                } else if (parse_number(s, &pos, lim, &v) < 0) {
                    return -1;
                }
                if (row->fcount[c] >= row->fcap) return -1;
                row->f[c][row->fcount[c]++] = v;
                count++;
                if (pos >= lim) return -1;
                if (s[pos] == ']') break;
                if (s[pos] != ',') return -1;
                pos++;
            }
            if (op->b >= 0 && count != op->b) return -1;
            break;
        }
        case OP_CHOICE: {
            int32_t i = op->a, found = 0;
            for (; i < op->a + op->b; i++) {
                if (lit_at(p, i, s, pos, lim)) {
                    found = 1;
                    break;
                }
            }
            if (!found) return -1;
            pos += p->lit_len[i];
            break;
        }
        case OP_END:
            if (op->a && pos != len) return -1;
            break;
        default:
            return -1;
        }
    }
    if (row->keep) {
        for (int i = 0; i < row->n_lazy; i++) {
            int64_t v;
            if (int_value(s, row->lazy_lo[i], row->lazy_hi[i], row->lazy_flags[i] & F_SIGNED,
                          &v) < 0)
                return -1;
            if (row->lazy_col[i] >= 0) row->ints[row->lazy_col[i]] = v;
        }
    }
    return 0;
}

/* the program tuple, checked; literals point into its bytes (alive while it is) */
static int prog_get(PyObject *spec, prog_t *p, Py_buffer *ops_buf) {
    PyObject *ops, *lits;
    if (!PyArg_ParseTuple(spec, "nOO!ii", &p->width, &ops, &PyTuple_Type, &lits, &p->n_int,
                          &p->n_float))
        return -1;
    if (PyObject_GetBuffer(ops, ops_buf, PyBUF_SIMPLE) < 0) return -1;
    if (ops_buf->len % (Py_ssize_t)sizeof(op_t) || p->width < 1 || p->width > MAX_WIDTH ||
        p->n_int < 0 || p->n_int > MAX_COLS || p->n_float < 0 || p->n_float > MAX_COLS) {
        PyErr_SetString(PyExc_ValueError, "parse: a malformed program");
        return -1;
    }
    p->ops = (const op_t *)ops_buf->buf;
    p->n_ops = ops_buf->len / (Py_ssize_t)sizeof(op_t);
    p->n_lits = PyTuple_GET_SIZE(lits);
    p->lit = PyMem_Calloc((size_t)p->n_lits + 1, sizeof(*p->lit));
    p->lit_len = PyMem_Calloc((size_t)p->n_lits + 1, sizeof(*p->lit_len));
    if (p->lit == NULL || p->lit_len == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    for (Py_ssize_t i = 0; i < p->n_lits; i++) {
        PyObject *b = PyTuple_GET_ITEM(lits, i);
        if (!PyBytes_Check(b)) {
            PyErr_SetString(PyExc_TypeError, "parse: literals must be bytes");
            return -1;
        }
        p->lit[i] = (const unsigned char *)PyBytes_AS_STRING(b);
        p->lit_len[i] = PyBytes_GET_SIZE(b);
    }
    int lazy = 0, ended = 0, lists[MAX_COLS] = {0};
    for (int c = 0; c < MAX_COLS; c++) p->fixed[c] = 0;
    p->has_select = 0;
    for (Py_ssize_t k = 0; k < p->n_ops; k++) {
        const op_t *op = &p->ops[k];
        int ok = !ended;
        switch (op->op) {
        case OP_LIT:
            ok = ok && op->a >= 0 && op->a < p->n_lits;
            break;
        case OP_INT:
            ok = ok && op->a >= -1 && op->a < p->n_int && (op->b & ~7) == 0;
            if (op->b & F_LAZY) ok = ok && lazy++ < MAX_LAZY;
            break;
        case OP_SELECT:
            ok = ok && op->a >= 0 && op->a < p->n_lits && op->b >= 0 && op->b < p->n_lits;
            p->has_select = 1;
            break;
        case OP_LIST:
            ok = ok && op->a >= 0 && op->a < p->n_float && op->b >= -1 && op->b != 0;
            if (ok && op->b < 0) {
                ok = lists[op->a] == 0; /* a list of any length: alone in its column */
                p->fixed[op->a] = -1;
            } else if (ok) {
                ok = p->fixed[op->a] >= 0 && op->b <= p->width;
                p->fixed[op->a] += op->b;
            }
            if (ok) lists[op->a]++;
            break;
        case OP_CHOICE:
            ok = ok && op->a >= 0 && op->b >= 1 && op->b <= p->n_lits - op->a;
            break;
        case OP_END:
            ok = ok && (op->a == 0 || op->a == 1);
            ended = 1;
            break;
        default:
            ok = 0;
        }
        if (!ok) {
            PyErr_SetString(PyExc_ValueError, "parse: a malformed program");
            return -1;
        }
    }
    for (int c = 0; c < p->n_float; c++) {
        if (!lists[c]) {
            PyErr_SetString(PyExc_ValueError, "parse: a float column without a list");
            return -1;
        }
    }
    if (!ended) {
        PyErr_SetString(PyExc_ValueError, "parse: a program must end with END");
        return -1;
    }
    return 0;
}

static int int64_buffer(PyObject *o, Py_buffer *b) {
    if (PyObject_GetBuffer(o, b, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return -1;
    const char *f = b->format == NULL ? "B" : b->format;
    if (*f == '<' || *f == '=' || *f == '@') f++;
    if (b->itemsize != 8 || (strcmp(f, "q") && strcmp(f, "l"))) {
        PyErr_SetString(PyExc_TypeError, "parse: starts and ends must be int64");
        return -1;
    }
    return 0;
}

typedef struct { /* what the parse produced, without the GIL */
    int64_t *ints[MAX_COLS];
    double *floats[MAX_COLS];
    Py_ssize_t widths[MAX_COLS];
    unsigned char *kept;
    Py_ssize_t n_kept;
} out_t;

/* 0 ok, 1 refused, -1 out of memory (no Python call: the GIL is not held) */
static int run(const prog_t *p, const unsigned char *raw, Py_ssize_t size, const int64_t *st,
               const int64_t *en, Py_ssize_t n, out_t *o, row_t *row) {
    for (int c = 0; c < p->n_int; c++) {
        o->ints[c] = PyMem_RawMalloc((size_t)(n ? n : 1) * sizeof(int64_t));
        if (o->ints[c] == NULL) return -1;
    }
    for (int c = 0; c < p->n_float; c++) {
        o->widths[c] = p->fixed[c];
        if (p->fixed[c] >= 0) {
            o->floats[c] = PyMem_RawMalloc((size_t)(n * p->fixed[c] + 1) * sizeof(double));
            if (o->floats[c] == NULL) return -1;
        }
    }
    if (p->has_select) {
        o->kept = PyMem_RawMalloc((size_t)n + 1);
        if (o->kept == NULL) return -1;
    }
    Py_ssize_t m = 0;
    for (Py_ssize_t i = 0; i < n; i++) {
        int64_t a = st[i], b = en[i];
        if (a < 0 || b < a || b > size) return 1;
        if (parse_row(p, raw + a, (Py_ssize_t)(b - a), row) < 0) return 1;
        if (o->kept != NULL) o->kept[i] = (unsigned char)row->keep;
        if (!row->keep) continue;
        for (int c = 0; c < p->n_int; c++) o->ints[c][m] = row->ints[c];
        for (int c = 0; c < p->n_float; c++) {
            Py_ssize_t w = row->fcount[c];
            if (o->widths[c] < 0) { /* the first kept message: this column's width */
                o->widths[c] = w;
                o->floats[c] = PyMem_RawMalloc((size_t)(n * w + 1) * sizeof(double));
                if (o->floats[c] == NULL) return -1;
            }
            if (w != o->widths[c]) return 1;
            memcpy(o->floats[c] + m * w, row->f[c], (size_t)w * sizeof(double));
        }
        m++;
    }
    for (int c = 0; c < p->n_float; c++)
        if (o->widths[c] < 0) o->widths[c] = 0; /* nothing kept */
    o->n_kept = m;
    return 0;
}

static PyObject *parse(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *raw_o, *st_o, *en_o, *spec, *result = NULL;
    if (!PyArg_ParseTuple(args, "OOOO!", &raw_o, &st_o, &en_o, &PyTuple_Type, &spec)) return NULL;
    Py_buffer raw, st, en, ops;
    memset(&raw, 0, sizeof(raw));
    memset(&st, 0, sizeof(st));
    memset(&en, 0, sizeof(en));
    memset(&ops, 0, sizeof(ops));
    prog_t p;
    memset(&p, 0, sizeof(p));
    out_t o;
    memset(&o, 0, sizeof(o));
    row_t row;
    memset(&row, 0, sizeof(row));
    double *fbuf = NULL;
    if (prog_get(spec, &p, &ops) < 0) goto done;
    if (PyObject_GetBuffer(raw_o, &raw, PyBUF_SIMPLE) < 0) goto done;
    if (int64_buffer(st_o, &st) < 0 || int64_buffer(en_o, &en) < 0) goto done;
    if (st.len != en.len) {
        PyErr_SetString(PyExc_ValueError, "parse: as many starts as ends");
        goto done;
    }
    Py_ssize_t n = st.len / 8;
    row.fcap = p.width / 2 + 1; /* a list of k numbers takes at least 2k - 1 bytes */
    fbuf = PyMem_Malloc((size_t)(p.n_float ? p.n_float : 1) * (size_t)row.fcap * sizeof(double));
    if (fbuf == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    for (int c = 0; c < p.n_float; c++) row.f[c] = fbuf + c * row.fcap;
    int status;
    Py_BEGIN_ALLOW_THREADS
    status = run(&p, raw.buf, raw.len, st.buf, en.buf, n, &o, &row);
    Py_END_ALLOW_THREADS
    if (status < 0) {
        PyErr_NoMemory();
        goto done;
    }
    if (status > 0) {
        result = Py_NewRef(Py_None);
        goto done;
    }
    PyObject *ints = PyTuple_New(p.n_int), *floats = PyTuple_New(p.n_float);
    PyObject *widths = PyTuple_New(p.n_float), *kept = NULL;
    if (ints == NULL || floats == NULL || widths == NULL) goto built;
    for (int c = 0; c < p.n_int; c++) {
        PyObject *b = PyBytes_FromStringAndSize((const char *)o.ints[c], o.n_kept * 8);
        if (b == NULL) goto built;
        PyTuple_SET_ITEM(ints, c, b);
    }
    for (int c = 0; c < p.n_float; c++) {
        Py_ssize_t nb = o.n_kept * o.widths[c] * 8;
        PyObject *b = PyBytes_FromStringAndSize(o.floats[c] ? (const char *)o.floats[c] : "", nb);
        PyObject *w = PyLong_FromSsize_t(o.widths[c]);
        if (b == NULL || w == NULL) {
            Py_XDECREF(b);
            Py_XDECREF(w);
            goto built;
        }
        PyTuple_SET_ITEM(floats, c, b);
        PyTuple_SET_ITEM(widths, c, w);
    }
    if (p.has_select) {
        kept = PyBytes_FromStringAndSize((const char *)o.kept, n);
    } else {
        kept = Py_NewRef(Py_None);
    }
    if (kept != NULL) result = Py_BuildValue("nOOOO", o.n_kept, ints, floats, widths, kept);
built:
    Py_XDECREF(ints);
    Py_XDECREF(floats);
    Py_XDECREF(widths);
    Py_XDECREF(kept);
done:
    for (int c = 0; c < MAX_COLS; c++) {
        PyMem_RawFree(o.ints[c]);
        PyMem_RawFree(o.floats[c]);
    }
    PyMem_RawFree(o.kept);
    PyMem_Free(fbuf);
    PyMem_Free(p.lit);
    PyMem_Free(p.lit_len);
    if (ops.obj != NULL) PyBuffer_Release(&ops);
    if (raw.obj != NULL) PyBuffer_Release(&raw);
    if (st.obj != NULL) PyBuffer_Release(&st);
    if (en.obj != NULL) PyBuffer_Release(&en);
    return result;
}

static PyMethodDef methods[] = {
    {"parse", parse, METH_VARARGS,
     "parse(raw, starts, ends, program) -> (n, ints, floats, widths, kept) | None"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_fastjson", "C parser of armctl.log.fastjson's layouts", -1,
    methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__fastjson(void) {
    make_powers();
    return PyModule_Create(&module);
}
