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

/* copy n bytes in 16-byte blocks: src has 15 readable bytes after n, dst 15 writable */
static inline char *copy16s(char *p, const char *src, Py_ssize_t n) {
    for (Py_ssize_t i = 0; i < n; i += 16) memcpy(p + i, src + i, 16);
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

/* ki / 10**d as orjson writes that double (see the file comment) */
static char *put_fixed(char *p, int64_t ki, int d) {
    if (ki == 0) {
        memcpy(p, "0.0", 3);
        return p + 3;
    }
    if (ki < 0) *p++ = '-';
    uint64_t a = magnitude(ki);
    int sig = ndigits(a);
    if (d >= 6 && sig <= d - 5) { /* below 1e-5 (a < 10**(d-5)): D[.DDD]e-E */
        write_digits(p + 1 + sig, a, sig); /* at p+1.., then the first digit moves left */
        p[0] = p[1];
        char *last = p + 1 + sig; /* trailing zeros are not significant */
        while (last[-1] == '0') last--;
        if (last - p > 2) {
            p[1] = '.';
            p = last;
        } else {
            p += 1;
        }
        *p++ = 'e';
        *p++ = '-';
        return put_int(p, d + 1 - sig);
    }
    int ni = sig > d ? sig - d : 1; /* integer digits */
    write_digits(p + 1 + ni + d, a, ni + d); /* at p+1.., then the integer part moves left */
    for (int i = 0; i < ni; i++) p[i] = p[i + 1];
    p[ni] = '.';
    char *last = p + 1 + ni + d;
    if (d == 0) *last++ = '0'; /* "5.0" */
    while (last > p + ni + 2 && last[-1] == '0') last--; /* at least one decimal: "1.0" */
    return last;
}

static void put_le(char *p, uint64_t v, int n) {
    for (int i = 0; i < n; i++) {
        p[i] = (char)(v & 0xFF);
        v >>= 8;
    }
}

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
} tpl_t;

static void tpl_release(tpl_t *t) {
    if (t->slots_buf.obj != NULL) PyBuffer_Release(&t->slots_buf);
    for (Py_ssize_t i = 0; t->bufs != NULL && i < t->n_arr; i++)
        if (t->bufs[i].obj != NULL) PyBuffer_Release(&t->bufs[i]);
    PyMem_Free(t->bufs);
    PyMem_Free(t->cols);
    PyMem_Free(t->lit_block);
    PyMem_Free(t->lit_at);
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
    return 0;
}

static const double F10[16] = {1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7,
                               1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15};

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
            for (Py_ssize_t s = 0; s <= tp->n_slot; s++) {
                Py_ssize_t a0 = tp->lit_at[s];
                p = copy16s(p, tp->lit_block + a0, tp->lit_at[s + 1] - a0);
                if (s == tp->n_slot) break;
                slot_t sl = tp->slots[s];
                Py_ssize_t at = r * tp->cols[sl.array] + sl.column;
                if (sl.decimals < 0) {
                    p = put_int(p, ((const int64_t *)tp->bufs[sl.array].buf)[at]);
                    continue;
                }
                double x = ((const double *)tp->bufs[sl.array].buf)[at] * F10[sl.decimals];
                double q = 0.0;
                if (fabs(x) < 2251799813685248.0) { /* 2**51: rint by the 1.5 * 2**52 trick */
                    q = (x + 6755399441055744.0) - 6755399441055744.0;
                }
                if (!(fabs(q) < 1e15) || !(fabs(x) < 2251799813685248.0)) {
                    flag = 1; /* NaN, inf or too large: written another way */
                    q = 0.0;
                }
                p = put_fixed(p, (int64_t)q, sl.decimals);
            }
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
