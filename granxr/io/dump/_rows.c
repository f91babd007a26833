/* The dump row parser of granxr (loaded with ctypes by granxr/io/dump/_ckernel.py).
 *
 * Plain C99 with no Python API but the empty module init at the end (so that
 * setuptools can build this file as the extension module granxr.io.dump._rows).
 * The grammar and status codes are those of granxr.io.dump.text._python_parse,
 * the reference these functions are tested against:
 *
 *   a row is a line of blank-separated tokens (blanks: space, tab, CR; lines end
 *   at LF; lines holding only blanks are ignored); a number is
 *   [+-]digits[.digits][(e|E)[+-]digits] (or [+-].digits...), nothing else.
 *
 * Numbers with at most 19 digits, a mantissa below 2**53 and a decimal exponent
 * within +-22 are converted exactly here (Clinger's fast path: one correctly
 * rounded multiply or divide of two exact doubles); anything else (e.g. 17-digit
 * %.17g output) is stored as NaN and re-parsed exactly by the caller with float().
 * NaN cannot come from the file: "nan" text is a bad number.
 *
 * Build: -O3 is fine; no -ffast-math (the conversions must be exact).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h> /* first, as Python asks; used only by the module init at the end */

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

enum { OK = 0, TOO_FEW_VALUES, TOO_MANY_VALUES, BAD_NUMBER, TOO_FEW_ROWS, TOO_MANY_ROWS };
enum { BAD_ARGUMENTS = -1, OUT_OF_MEMORY = -2 };

#define TWO53 ((uint64_t)1 << 53)

static const double POW10[23] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,
                                 1e8,  1e9,  1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
                                 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

/* byte classes: 1 blank (space, tab, CR), 2 line end (LF) */
static const uint8_t CLASS[256] = {['\t'] = 1, ['\r'] = 1, [' '] = 1, ['\n'] = 2};

#define IS_BLANK(c) (CLASS[(uint8_t)(c)] == 1)
#define IS_DELIM(c) (CLASS[(uint8_t)(c)] != 0) /* blank or LF: a token ends */
#define DIGIT(c) ((unsigned)((c) - '0'))        /* < 10 for a digit */

/* The state of one parse_block call, carried from the body to the copied tail. */
typedef struct {
    int64_t nrows, ncols, stop_col, row0, nout, out_cols;
    const int64_t *colmap;
    double *out;
    int64_t row;
    int64_t result[4]; /* status, row, col, found */
} Block;

#if defined(__GNUC__)
#define INLINE static inline __attribute__((always_inline))
#else
#define INLINE static inline
#endif

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__ && defined(__GNUC__)
#define SWAR 1 /* eight bytes at a time (the first byte of the eight is the lowest) */
#else
#define SWAR 0
#endif

#if SWAR
#define ONES 0x0101010101010101ULL
#define HIGHS 0x8080808080808080ULL
#endif

/* The run of digits at p: mant = mant * 10**k + its value (wrapping when the run is
 * long: the caller counts the digits), *count += k. Stops at the first non-digit, which
 * is before the block's end (an LF follows). A plain loop: its predicted branches let the
 * CPU run ahead (eight-digit word versions measured slower: each pointer advance waits for
 * the word's arithmetic). */
INLINE const uint8_t *digits(const uint8_t *p, uint64_t *mant, int64_t *count) {
    uint64_t m = *mant;
    const uint8_t *start = p;
    for (;;) {
        unsigned d = DIGIT(*p);
        if (d >= 10)
            break;
        m = m * 10 + d;
        p++;
    }
    *mant = m;
    *count += p - start;
    return p;
}

/* The end of the token at p: the first blank or LF (which is before end). */
INLINE const uint8_t *skip_token(const uint8_t *p, const uint8_t *end) {
#if SWAR
    while (end - p >= 8) {
        uint64_t v;
        memcpy(&v, p, 8);
        uint64_t low = (v - 0x21 * ONES) & ~v & HIGHS; /* first byte < 0x21 exactly */
        if (low == 0) {
            p += 8;
            continue;
        }
        p += __builtin_ctzll(low) >> 3;
        if (IS_DELIM(*p))
            return p;
        p++; /* another control byte: part of the token */
    }
#else
    (void)end;
#endif
    while (!IS_DELIM(*p))
        p++;
    return p;
}

/* One number at p; the caller guarantees that an LF follows (every loop stops at a
 * byte that is not a digit, so no bounds checks are needed). Returns the byte after the token, or NULL
 * for a bad token. */
INLINE const uint8_t *number(const uint8_t *p, double *value) {
    int neg = 0;
    if (*p == '-' || *p == '+') {
        neg = *p == '-';
        p++;
    }
    uint64_t mant = 0;
    int64_t ndig = 0, nfrac = 0;
    p = digits(p, &mant, &ndig);
    if (*p == '.') {
        p = digits(p + 1, &mant, &nfrac);
        ndig += nfrac;
    }
    if (ndig == 0)
        return NULL;
    int64_t exp10 = -nfrac;
    if ((*p | 0x20) == 'e') { /* e or E */
        p++;
        int eneg = 0;
        if (*p == '-' || *p == '+') {
            eneg = *p == '-';
            p++;
        }
        const uint8_t *estart = p;
        uint64_t e = 0;
        int64_t edig = 0;
        p = digits(p, &e, &edig);
        if (edig == 0)
            return NULL;
        if (edig > 7) { /* again, capped (beyond +-22 the caller re-parses anyway) */
            e = 0;
            for (const uint8_t *q = estart; q < p; q++)
                if (e < 100000)
                    e = e * 10 + DIGIT(*q);
        }
        exp10 += eneg ? -(int64_t)e : (int64_t)e;
    }
    if (!IS_DELIM(*p)) /* the token must end here */
        return NULL;
    double v;
    if (ndig > 19) { /* the mantissa may have wrapped (leading zeros count here) */
        *value = NAN; /* exact re-parse by the caller */
        return p;
    } else if (mant == 0) {
        v = 0.0;
    } else if (mant < TWO53 && exp10 >= -22 && exp10 <= 22) {
        v = (double)mant; /* exact; then one correctly rounded operation */
        v = exp10 >= 0 ? v * POW10[exp10] : v / POW10[-exp10];
    } else {
        *value = NAN; /* exact re-parse by the caller */
        return p;
    }
    *value = neg ? -v : v;
    return p;
}

/* Rows of buf[0:len], where len > 0 and buf[len - 1] is an LF. Returns 1 to go on
 * (all lines parsed), 0 when b->result holds a final status. */
static int lines(Block *b, const uint8_t *p, const uint8_t *end) {
    const int64_t ncols = b->ncols, stop_col = b->stop_col, nrows = b->nrows;
    const int64_t *colmap = b->colmap;
    const int64_t out_cols = b->out_cols;
    double *out = b->out + b->row0;
    int64_t row = b->row;
    while (p < end) {
        while (IS_BLANK(*p))
            p++;
        if (*p == '\n') { /* a blank line */
            p++;
            continue;
        }
        if (row >= nrows) {
            b->row = row;
            b->result[0] = TOO_MANY_ROWS, b->result[1] = row;
            return 0;
        }
        int64_t col = 0;
        for (;;) {
            while (IS_BLANK(*p))
                p++;
            if (*p == '\n')
                break;
            if (col >= ncols) {
                b->result[0] = TOO_MANY_VALUES, b->result[1] = row;
                b->result[2] = col, b->result[3] = col + 1;
                return 0;
            }
            if (col > stop_col) { /* nothing more wanted in this row */
                const uint8_t *lf = memchr(p, '\n', (size_t)(end - p));
                p = lf; /* there is one: the block ends with an LF */
                col = ncols;
                break;
            }
            int64_t oc = colmap[col];
            if (oc < 0) {
                p = skip_token(p, end);
            } else {
                double v;
                const uint8_t *q = number(p, &v);
                if (q == NULL) {
                    b->result[0] = BAD_NUMBER, b->result[1] = row, b->result[2] = col;
                    return 0;
                }
                p = q;
                out[oc * out_cols + row] = v;
            }
            col++;
        }
        if (col < ncols) {
            b->result[0] = TOO_FEW_VALUES, b->result[1] = row;
            b->result[2] = col, b->result[3] = col;
            return 0;
        }
        row++;
        p++; /* the LF */
    }
    b->row = row;
    return 1;
}

/* Parse nrows rows of ncols tokens into out[colmap[j] * out_cols + row0 + row]
 * (out: nout x out_cols doubles, C order). colmap[j] = -1 skips column j; after
 * column stop_col the rest of a row is skipped without counting its values.
 * result[0:4] = (status, row, col, found); returns the status (negative for bad
 * arguments or no memory, when nothing was written). */
int64_t granxr_parse_block(const uint8_t *buf, int64_t len, int64_t nrows, const int64_t *colmap,
                           int64_t ncols, double *out, int64_t nout, int64_t out_cols,
                           int64_t stop_col, int64_t row0, int64_t *result) {
    for (int k = 0; k < 4; k++)
        result[k] = 0;
    if (len < 0 || nrows < 0 || ncols < 0 || nout < 0 || row0 < 0 || row0 > out_cols ||
        nrows > out_cols - row0) {
        result[0] = BAD_ARGUMENTS;
        return BAD_ARGUMENTS;
    }
    for (int64_t j = 0; j < ncols; j++) {
        if (colmap[j] >= nout) {
            result[0] = BAD_ARGUMENTS;
            return BAD_ARGUMENTS;
        }
    }
    Block b = {nrows, ncols, stop_col, row0, nout, out_cols, colmap, out, 0, {OK, 0, 0, 0}};
    /* the body up to the last LF, then the rest with an LF appended */
    int64_t body = len;
    while (body > 0 && buf[body - 1] != '\n')
        body--;
    if (body > 0 && !lines(&b, buf, buf + body)) {
        memcpy(result, b.result, sizeof b.result);
        return result[0];
    }
    int64_t k = body;
    while (k < len && IS_BLANK(buf[k]))
        k++;
    if (k < len) { /* a last line without its LF */
        uint8_t *copy = malloc((size_t)(len - k) + 1);
        if (copy == NULL) {
            result[0] = OUT_OF_MEMORY;
            return OUT_OF_MEMORY;
        }
        memcpy(copy, buf + k, (size_t)(len - k));
        copy[len - k] = '\n';
        int go_on = lines(&b, copy, copy + (len - k) + 1);
        free(copy);
        if (!go_on) {
            memcpy(result, b.result, sizeof b.result);
            return result[0];
        }
    }
    if (b.row < nrows) {
        result[0] = TOO_FEW_ROWS, result[1] = b.row;
        return TOO_FEW_ROWS;
    }
    result[0] = OK, result[1] = b.row;
    return OK;
}

/* Byte spans [starts[k], ends[k]) of the tokens at (rows[k], cols[k]), rows ascending
 * (rows count the non-blank lines). A token that is not there gets -1, -1. */
void granxr_token_spans(const uint8_t *buf, int64_t len, const int64_t *rows,
                        const int64_t *cols, int64_t n, int64_t *starts, int64_t *ends) {
    for (int64_t k = 0; k < n; k++)
        starts[k] = ends[k] = -1;
    int64_t pos = 0, row = 0, k = 0;
    while (k < n && pos < len) {
        while (pos < len && IS_BLANK(buf[pos]))
            pos++;
        if (pos < len && buf[pos] == '\n') {
            pos++;
            continue;
        }
        int64_t line_start = pos;
        while (k < n && rows[k] < row) /* not ascending: left at -1 */
            k++;
        while (k < n && rows[k] == row) {
            int64_t p = line_start, col = 0;
            for (;;) {
                while (p < len && IS_BLANK(buf[p]))
                    p++;
                if (p >= len || buf[p] == '\n')
                    break; /* the row has no such column */
                int64_t s = p;
                while (p < len && !IS_DELIM(buf[p]))
                    p++;
                if (col == cols[k]) {
                    starts[k] = s, ends[k] = p;
                    break;
                }
                col++;
            }
            k++;
        }
        while (pos < len && buf[pos] != '\n')
            pos++;
        pos++;
        row++;
    }
}

/* Number of non-blank lines in buf[start:stop]. */
int64_t granxr_count_lines(const uint8_t *buf, int64_t start, int64_t stop) {
    int64_t n = 0;
    int blank = 1;
    for (int64_t i = start; i < stop; i++) {
        uint8_t c = buf[i];
        if (c == '\n') {
            n += !blank;
            blank = 1;
        } else if (!IS_BLANK(c)) {
            blank = 0;
        }
    }
    return n + !blank;
}

/* Number of '\n' bytes in buf[start:stop]: a plain loop the compiler vectorises (a frame's
 * chunks are counted before they are parsed side by side, so this pass is not threaded). */
int64_t granxr_count_newlines(const uint8_t *buf, int64_t start, int64_t stop) {
    int64_t n = 0;
    for (int64_t i = start; i < stop; i++) {
        n += buf[i] == '\n';
    }
    return n;
}

/* An empty module, so that setuptools builds this file as granxr.io.dump._rows; granxr
 * loads the functions above with ctypes (which releases the GIL around each call). */

static struct PyModuleDef rows_module = {PyModuleDef_HEAD_INIT, "_rows",
                                         "granxr's C dump row parser (used through ctypes)", -1,
                                         NULL};

PyMODINIT_FUNC PyInit__rows(void) { return PyModule_Create(&rows_module); }
