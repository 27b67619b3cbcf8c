/* armctl.log._jsontext: the C renderer of armctl.log.jsontext (optional speed-up).
 *
 * render(templates, n, head) -> (body, offsets, bad)
 *
 *   templates  tuple of T (literals, slots, arrays): each row r gives T messages, template
 *              0's, template 1's, ... (message index r * T + t)
 *     literals tuple of S+1 bytes: the text before slot 0, between slots, after slot S-1
 *     slots    bytes, S records of 3 int32 (native order): array index, column, decimals
 *              (decimals -1: an integer from an int64 array; d >= 0: a float64 array's
 *              value rounded to d places, ki = nearbyint(v * 10**d), written as the double
 *              ki / 10**d)
 *     arrays   tuple of C-contiguous 8-byte buffers (int64 or float64), each n rows
 *   n          rows
 *   head       None, or (channel id, sequence numbers int64 (n*T,), log times int64
 *              (n*T,)): each message is preceded by its MCAP Message record header
 *              (opcode 5, record length, channel, sequence, log time, publish = log time)
 *
 * Returns the n*T messages one after another, their n*T + 1 offsets (int64 bytes) and one
 * byte per message, 1 where a value was not finite or |ki| >= 10**15: that message's text
 * is not meaningful and the caller writes it another way.
 *
 * Numbers are written exactly as orjson writes the double ki / 10**d (its shortest
 * round-trip form: fixed notation from 1e-5 up, "7.3e-8" below) and integers as orjson
 * writes them; the pure-Python renderer in jsontext.py does the same with numpy and orjson,
 * and the tests compare the two on random values.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#define SLOT_MAX 32 /* room per number (its text is at most 26 bytes) */

static const char DIG2[201] =
    "00010203040506070809101112131415161718192021222324252627282930313233343536373839"
    "40414243444546474849505152535455565758596061626364656667686970717273747576777879"
    "8081828384858687888990919293949596979899";

static const uint64_t P10[20] = {
    1ULL, 10ULL, 100ULL, 1000ULL, 10000ULL, 100000ULL, 1000000ULL, 10000000ULL,
    100000000ULL, 1000000000ULL, 10000000000ULL, 100000000000ULL, 1000000000000ULL,
    10000000000000ULL, 100000000000000ULL, 1000000000000000ULL, 10000000000000000ULL,
    100000000000000000ULL, 1000000000000000000ULL, 10000000000000000000ULL};

/* decimal digits of a (1 for 0): from its bit length (log10(2) ~ 1233 / 4096), then one
   comparison */
static inline int ndigits(uint64_t a) {
#if defined(__GNUC__) || defined(__clang__)
    if (a == 0) return 1;
    int t = ((64 - __builtin_clzll(a)) * 1233) >> 12; /* a has t or t + 1 digits */
    return t + 1 - (a < P10[t] ? 1 : 0);
#else
    int q = 1;
    for (uint64_t t = 10; q < 20 && a >= t; t *= 10) q++;
    return q;
#endif
}

/* exactly `count` decimal digits of a (leading zeros) ending just before `end`; written
   straight into the output (bytes written and then read back through a wider load stall
   the store buffer, so nothing goes through a scratch buffer) */
static inline void write_digits(char *end, uint64_t a, int count) {
    char *p = end;
    while (count >= 2) {
        unsigned i = (unsigned)(a % 100) * 2;
        a /= 100;
        p -= 2;
        p[0] = DIG2[i];
        p[1] = DIG2[i + 1];
        count -= 2;
    }
    if (count) *--p = (char)('0' + a % 10);
}

/* copy n bytes in 16-byte blocks (one at least): src has 16 readable bytes after n, dst 16
   writable */
static inline char *copy_lit(char *p, const char *src, Py_ssize_t n) {
    memcpy(p, src, 16);
    for (Py_ssize_t i = 16; i < n; i += 16) memcpy(p + i, src + i, 16);
    return p + n;
}

static uint64_t magnitude(int64_t v) { return v < 0 ? (uint64_t)(-(v + 1)) + 1 : (uint64_t)v; }

static char *put_int(char *p, int64_t v) {
    if (v < 0) *p++ = '-';
    uint64_t a = magnitude(v);
    int q = ndigits(a);
    write_digits(p + q, a, q);
    return p + q;
}

/* a / 10**d, d = 0..15, as a division by a constant (a multiplication): a division by a
   variable costs as much as writing the number */
static inline uint64_t div_pow10(uint64_t a, int d) {
    switch (d) {
#define DIV_CASE(k, c) \
    case k:            \
        return a / c;
        DIV_CASE(1, 10ULL)
        DIV_CASE(2, 100ULL)
        DIV_CASE(3, 1000ULL)
        DIV_CASE(4, 10000ULL)
        DIV_CASE(5, 100000ULL)
        DIV_CASE(6, 1000000ULL)
        DIV_CASE(7, 10000000ULL)
        DIV_CASE(8, 100000000ULL)
        DIV_CASE(9, 1000000000ULL)
        DIV_CASE(10, 10000000000ULL)
        DIV_CASE(11, 100000000000ULL)
        DIV_CASE(12, 1000000000000ULL)
        DIV_CASE(13, 10000000000000ULL)
        DIV_CASE(14, 100000000000000ULL)
        DIV_CASE(15, 1000000000000000ULL)
#undef DIV_CASE
    default:
        return a;
    }
}

/* The 8 decimal digits of n < 10**8 (leading zeros) as one 64-bit word, digit i in byte i
   (values 0-9): two lanes of 4 digits, split into lanes of 2, then of 1, by multiplications
   (x * 5243 >> 19 is x / 100 below 43699; x * 103 >> 10 is x / 10 below 179). */
static inline uint64_t digits8(uint32_t n) {
    uint64_t x = (uint64_t)(n / 10000) | ((uint64_t)(n % 10000) << 32);
    uint64_t h = ((x * 5243) >> 19) & 0x0000007F0000007FULL;
    x = h | ((x - h * 100) << 16);
    uint64_t t = ((x * 103) >> 10) & 0x000F000F000F000FULL;
    return t | ((x - t * 10) << 8);
}

#if (defined(__GNUC__) || defined(__clang__)) && defined(__BYTE_ORDER__) && \
    __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
/* how many of the 8 digits of digits8 come before its trailing zeros (1 for none) */
static inline int kept_digits(uint64_t v) { return v ? 8 - (__builtin_clzll(v) >> 3) : 1; }

/* the 8 digits of digits8 as text at p, digit 0 first (one store, nothing read back) */
static inline void store8(char *p, uint64_t v) {
    v += 0x3030303030303030ULL;
    memcpy(p, &v, 8);
}
#else /* the same, byte by byte (several times slower) */
static inline int kept_digits(uint64_t v) {
    int kept = 8;
    while (kept > 1 && (v >> (8 * (kept - 1))) == 0) kept--;
    return kept;
}

static inline void store8(char *p, uint64_t v) {
    for (int i = 0; i < 8; i++) p[i] = (char)('0' + ((v >> (8 * i)) & 0xFF));
}
#endif

/* the d digits of frac < 10**d (d = 1..15, leading zeros) at p without their trailing
   zeros, one digit at least; returns the end. Written 8 digits at a time: the output has
   room (SLOT_MAX) for the digits past the end. */
static inline char *put_fraction(char *p, uint64_t frac, int d) {
    if (d <= 8) {
        uint64_t v = digits8((uint32_t)(frac * P10[8 - d]));
        store8(p, v);
        return p + kept_digits(v);
    }
    uint64_t f = frac * P10[16 - d]; /* 16 digits */
    uint64_t v1 = digits8((uint32_t)(f / 100000000ULL));
    uint32_t low = (uint32_t)(f % 100000000ULL);
    store8(p, v1);
    if (!low) return p + kept_digits(v1);
    uint64_t v2 = digits8(low);
    store8(p + 8, v2);
    return p + 8 + kept_digits(v2);
}

/* ki / 10**d as orjson writes that double (see the file comment) */
static char *put_fixed(char *p, int64_t ki, int d) {
    if (ki == 0) {
        memcpy(p, "0.0", 3);
        return p + 3;
    }
    if (ki < 0) *p++ = '-';
    uint64_t a = magnitude(ki);
    if (d >= 6 && a < P10[d - 5]) { /* below 1e-5: D[.DDD]e-E */
        int sig = ndigits(a);     /* < d - 5 <= 10 */
        char *e;
        if (sig <= 8) {
            uint64_t v = digits8((uint32_t)(a * P10[8 - sig])); /* the first digit in byte 0 */
            int kept = kept_digits(v);
            store8(p + 1, v); /* at p+1.., then the first digit moves left */
            p[0] = (char)('0' + (v & 0xFF));
            e = p + (kept > 1 ? 1 + kept : 1);
        } else {
            write_digits(p + 1 + sig, a, sig);
            p[0] = p[1];
            e = p + 1 + sig; /* trailing zeros are not significant */
            while (e[-1] == '0') e--;
            if (e - p <= 2) e = p + 1; /* one digit: no '.' */
        }
        p[1] = '.'; /* overwritten by 'e' when no decimal follows: "7e-8" */
        *e++ = 'e';
        *e++ = '-';
        return put_int(e, d + 1 - sig);
    }
    if (d == 0) { /* "5.0" */
        p = put_int(p, (int64_t)a);
        memcpy(p, ".0", 2);
        return p + 2;
    }
    uint64_t whole = div_pow10(a, d), frac = a - whole * P10[d];
    p = put_int(p, (int64_t)whole); /* "0" below 1 */
    *p++ = '.';
    return put_fraction(p, frac, d); /* at least one decimal: "1.0" */
}

static void put_le(char *p, uint64_t v, int n) {
    for (int i = 0; i < n; i++) {
        p[i] = (char)(v & 0xFF);
        v >>= 8;
    }
}

static const double F10[16] = {1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7,
                               1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15};

typedef struct {
    int32_t array, column, decimals;
} slot_t;

typedef struct { /* one template, checked */
    PyObject *lits;
    char *lit_block;       /* the literals one after another, 16 bytes of padding */
    Py_ssize_t *lit_at;    /* where literal i starts in lit_block; lit_at[S+1] = end */
    const slot_t *slots;
    Py_ssize_t n_slot, n_arr, lit_len;
    Py_buffer slots_buf;
    Py_buffer *bufs;
    Py_ssize_t *cols;
    struct op *ops; /* per slot: its literal before it and where its values are */
} tpl_t;

typedef struct op {         /* a slot, ready: */
    const char *lit;          /* the literal before it (16 readable bytes at least) */
    const char *base;         /* its value in row 0 */
    Py_ssize_t lit_len;       /* */
    Py_ssize_t stride;        /* bytes from one row's value to the next */
    int dec;                  /* -1: an int64, else the decimals of a float64 */
    double scale;             /* 10**dec */
} op_t;

static void tpl_release(tpl_t *t) {
    if (t->slots_buf.obj != NULL) PyBuffer_Release(&t->slots_buf);
    for (Py_ssize_t i = 0; t->bufs != NULL && i < t->n_arr; i++)
        if (t->bufs[i].obj != NULL) PyBuffer_Release(&t->bufs[i]);
    PyMem_Free(t->bufs);
    PyMem_Free(t->cols);
    PyMem_Free(t->lit_block);
    PyMem_Free(t->lit_at);
    PyMem_Free(t->ops);
}

static int tpl_get(PyObject *spec, Py_ssize_t n, tpl_t *t) {
    PyObject *slots, *arrays;
    if (!PyArg_ParseTuple(spec, "O!OO!", &PyTuple_Type, &t->lits, &slots, &PyTuple_Type,
                          &arrays))
        return -1;
    if (PyObject_GetBuffer(slots, &t->slots_buf, PyBUF_SIMPLE) < 0) return -1;
    t->n_slot = t->slots_buf.len / (Py_ssize_t)sizeof(slot_t);
    t->slots = (const slot_t *)t->slots_buf.buf;
    if (PyTuple_GET_SIZE(t->lits) != t->n_slot + 1 ||
        t->slots_buf.len % (Py_ssize_t)sizeof(slot_t)) {
        PyErr_SetString(PyExc_ValueError, "render: literals must be one more than slots");
        return -1;
    }
    for (Py_ssize_t i = 0; i <= t->n_slot; i++) {
        PyObject *lit = PyTuple_GET_ITEM(t->lits, i);
        if (!PyBytes_Check(lit)) {
            PyErr_SetString(PyExc_TypeError, "render: literals must be bytes");
            return -1;
        }
        t->lit_len += PyBytes_GET_SIZE(lit);
    }
    t->lit_block = PyMem_Calloc((size_t)t->lit_len + 16, 1);
    t->lit_at = PyMem_Calloc((size_t)t->n_slot + 2, sizeof(Py_ssize_t));
    if (t->lit_block == NULL || t->lit_at == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    for (Py_ssize_t i = 0, at = 0; i <= t->n_slot; i++) {
        PyObject *lit = PyTuple_GET_ITEM(t->lits, i);
        t->lit_at[i] = at;
        memcpy(t->lit_block + at, PyBytes_AS_STRING(lit), (size_t)PyBytes_GET_SIZE(lit));
        at += PyBytes_GET_SIZE(lit);
        t->lit_at[i + 1] = at;
    }
    Py_ssize_t na = PyTuple_GET_SIZE(arrays);
    t->bufs = PyMem_Calloc((size_t)na + 1, sizeof(Py_buffer));
    t->cols = PyMem_Calloc((size_t)na + 1, sizeof(Py_ssize_t));
    if (t->bufs == NULL || t->cols == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    t->n_arr = na;
    for (Py_ssize_t i = 0; i < na; i++) {
        if (PyObject_GetBuffer(PyTuple_GET_ITEM(arrays, i), &t->bufs[i],
                               PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
            return -1;
        if (t->bufs[i].itemsize != 8 || (n && t->bufs[i].len % (8 * n))) {
            PyErr_SetString(PyExc_ValueError, "render: arrays must be 8-byte with n rows");
            return -1;
        }
        t->cols[i] = n ? t->bufs[i].len / (8 * n) : 0;
    }
    for (Py_ssize_t k = 0; k < t->n_slot; k++) {
        slot_t sl = t->slots[k];
        if (!n) break;
        if (sl.array < 0 || sl.array >= na || sl.column < 0 || sl.column >= t->cols[sl.array] ||
            sl.decimals < -1 || sl.decimals > 15) {
            PyErr_SetString(PyExc_ValueError, "render: a slot outside its array");
            return -1;
        }
        const char *f = t->bufs[sl.array].format;
        int is_float = f != NULL && f[0] == 'd' && f[1] == 0;
        if (is_float != (sl.decimals >= 0)) {
            PyErr_SetString(PyExc_TypeError,
                            "render: integer slots need int64 arrays, fixed ones float64");
            return -1;
        }
    }
    t->ops = PyMem_Calloc((size_t)t->n_slot + 1, sizeof(op_t));
    if (t->ops == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    for (Py_ssize_t k = 0; k <= t->n_slot; k++) {
        op_t *o = &t->ops[k];
        o->lit = t->lit_block + t->lit_at[k];
        o->lit_len = t->lit_at[k + 1] - t->lit_at[k];
        if (k == t->n_slot || !n) continue;
        slot_t sl = t->slots[k];
        o->base = (const char *)t->bufs[sl.array].buf + 8 * sl.column;
        o->stride = 8 * t->cols[sl.array];
        o->dec = sl.decimals;
        o->scale = F10[sl.decimals < 0 ? 0 : sl.decimals];
    }
    return 0;
}

static PyObject *render(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *specs, *head;
    Py_ssize_t n;
    if (!PyArg_ParseTuple(args, "O!nO", &PyTuple_Type, &specs, &n, &head)) return NULL;
    Py_ssize_t T = PyTuple_GET_SIZE(specs);
    if (n < 0 || T < 1) {
        PyErr_SetString(PyExc_ValueError, "render: n >= 0 and at least one template");
        return NULL;
    }
    PyObject *result = NULL, *out = NULL, *offs = NULL, *bad = NULL;
    Py_buffer hb[2];
    memset(hb, 0, sizeof(hb));
    tpl_t *tpls = PyMem_Calloc((size_t)T, sizeof(tpl_t));
    int have_head = head != Py_None;
    unsigned long channel = 0;
    const int64_t *seq = NULL, *log_t = NULL;
    Py_ssize_t m = n * T, row_max = 0;
    if (tpls == NULL) return PyErr_NoMemory();
    for (Py_ssize_t t = 0; t < T; t++) {
        if (tpl_get(PyTuple_GET_ITEM(specs, t), n, &tpls[t]) < 0) goto done;
        row_max += tpls[t].lit_len + (tpls[t].n_slot + 1) * SLOT_MAX + (have_head ? 31 : 0);
    }
    if (have_head) {
        PyObject *sq, *lt;
        if (!PyArg_ParseTuple(head, "kOO", &channel, &sq, &lt)) goto done;
        if (PyObject_GetBuffer(sq, &hb[0], PyBUF_C_CONTIGUOUS) < 0) goto done;
        if (PyObject_GetBuffer(lt, &hb[1], PyBUF_C_CONTIGUOUS) < 0) goto done;
        if (hb[0].len != 8 * m || hb[1].len != 8 * m) {
            PyErr_SetString(PyExc_ValueError, "render: head arrays must have n*T int64");
            goto done;
        }
        seq = hb[0].buf;
        log_t = hb[1].buf;
    }
    if (n && row_max > PY_SSIZE_T_MAX / n) {
        PyErr_NoMemory();
        goto done;
    }
    out = PyBytes_FromStringAndSize(NULL, row_max * n + 64); /* + fixed-size over-writes */
    offs = PyBytes_FromStringAndSize(NULL, 8 * (m + 1));
    bad = PyBytes_FromStringAndSize(NULL, m);
    if (out == NULL || offs == NULL || bad == NULL) goto done;
    char *base = PyBytes_AS_STRING(out), *p = base, *badp = PyBytes_AS_STRING(bad);
    int64_t *off = (int64_t *)PyBytes_AS_STRING(offs);
    Py_ssize_t k = 0; /* message index */
    /* only our buffers from here: other threads may run while a big batch renders (a few
       messages, as the runner's, keep the GIL: two hand-overs would cost more) */
    PyThreadState *released = m >= 256 ? PyEval_SaveThread() : NULL;
    for (Py_ssize_t r = 0; r < n; r++) {
        for (Py_ssize_t t = 0; t < T; t++, k++) {
            const tpl_t *tp = &tpls[t];
            off[k] = p - base;
            char *rec = p;
            if (have_head) p += 31;
            char *text = p;
            char flag = 0;
            const op_t *o = tp->ops;
            for (Py_ssize_t s = 0; s < tp->n_slot; s++, o++) {
                p = copy_lit(p, o->lit, o->lit_len);
                const char *src = o->base + r * o->stride;
                if (o->dec < 0) {
                    p = put_int(p, *(const int64_t *)src);
                    continue;
                }
                /* rint by the 1.5 * 2**52 trick: exact below 2**51, and any x beyond gives
                   |q| >= 1e15 too (as NaN and inf do): written another way */
                double q = (*(const double *)src * o->scale + 6755399441055744.0) -
                           6755399441055744.0;
                if (!(fabs(q) < 1e15)) {
                    flag = 1;
                    q = 0.0;
                }
                p = put_fixed(p, (int64_t)q, o->dec);
            }
            p = copy_lit(p, o->lit, o->lit_len);
            badp[k] = flag;
            if (have_head) {
                rec[0] = 5;
                put_le(rec + 1, (uint64_t)(22 + (p - text)), 8);
                put_le(rec + 9, channel, 2);
                put_le(rec + 11, (uint64_t)seq[k], 4);
                put_le(rec + 15, (uint64_t)log_t[k], 8);
                put_le(rec + 23, (uint64_t)log_t[k], 8);
            }
        }
    }
    off[m] = p - base;
    if (released != NULL) PyEval_RestoreThread(released);
    if (_PyBytes_Resize(&out, p - base) < 0) goto done;
    result = PyTuple_Pack(3, out, offs, bad);
done:
    for (Py_ssize_t t = 0; t < T; t++) tpl_release(&tpls[t]);
    PyMem_Free(tpls);
    for (int i = 0; i < 2; i++)
        if (hb[i].obj != NULL) PyBuffer_Release(&hb[i]);
    Py_XDECREF(out);
    Py_XDECREF(offs);
    Py_XDECREF(bad);
    return result;
}

static PyMethodDef methods[] = {
    {"render", render, METH_VARARGS, "render(templates, n, head) -> (body, offsets, bad)"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_jsontext", "C renderer of armctl.log.jsontext", -1, methods,
    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__jsontext(void) { return PyModule_Create(&module); }
