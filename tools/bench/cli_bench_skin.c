/* blush bench skin: accuracy of the skin colour model and its table.
 *
 *  1. The transport solver (adding-doubling) and, for comparison, the
 *     paper's kind of diffusion solver against Monte Carlo photon transport
 *     in the same slab, per test point: R at a few wavelengths and CIEDE2000.
 *     Monte Carlo runs at every 20 nm; both solvers are sampled at the same
 *     wavelengths and all spectra go through the same interpolation to 1 nm,
 *     so ΔE measures the solvers, not the sampling.
 *  2. LUT side N against interpolation error: max and mean CIEDE2000 of the
 *     bilinear table against direct evaluation at random points.
 *  3. Build time of the default table (cold, no cache) and of a cache hit. */
#include "cli.h"
#include "skin_mc.h"
#include "skin.h"

#include <dirent.h>
#include <errno.h>
#include <math.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#define MC_STEP 20
#define MC_NL ((780 - 380) / MC_STEP + 1)

static const double CM_PTS[] = { 0, 0.005, 0.05, 0.15, 0.5 };
static const double CHD_PTS[] = { 0, 0.01, 0.05, 0.32 };
#define NCM ((int)(sizeof CM_PTS / sizeof *CM_PTS))
#define NCHD ((int)(sizeof CHD_PTS / sizeof *CHD_PTS))
#define NPTS (NCM * NCHD)

static void lab_of(const double *lambda, const double *r, int n, const double white[3], double lab[3])
{
    double xyz[3];
    skin_sparse_spectrum_to_xyz(lambda, r, n, xyz, NULL);
    skin_xyz_to_lab(xyz, white, lab);
}

static int cmp_d(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

static double median(double *v, int n)
{
    double *c = malloc(sizeof(double) * (size_t)n);
    if (!c) return NAN;
    memcpy(c, v, sizeof(double) * (size_t)n);
    qsort(c, (size_t)n, sizeof *c, cmp_d);
    double m = n % 2 ? c[n / 2] : 0.5 * (c[n / 2 - 1] + c[n / 2]);
    free(c);
    return m;
}

typedef struct direct_job {
    const skin_model *m;
    const double *u, *v;
    double (*lab)[3];
    int failed;
    const double *betam; /* per point, or NULL: the set's */
} direct_job;

static void direct_chunk(void *ctx, int begin, int end)
{
    direct_job *j = ctx;
    for (int i = begin; i < end; i++) {
        skin_params p;
        skin_params_model(&p, j->m, SKIN_CM_MAX * pow(j->u[i], 3), SKIN_CHD_MAX * pow(j->v[i], 3));
        if (j->betam) p.betam = j->betam[i];
        skin_result r;
        if (skin_eval(&p, &r, NULL) < 0) j->failed = 1;
        memcpy(j->lab[i], r.lab, sizeof r.lab);
    }
}

/* ---- --measured: the model against measured skin reflectance ---- */

/* A measurement CSV: one header line "wavelength_nm,NAME,...", then rows of
 * a wavelength and one reflectance (0-1) per column. Files are a few MB at
 * most (the NIST set is 0.1 MB); columns and rows are capped so a stray
 * file cannot run the bench out of memory. */
#define MEAS_MAX_BYTES (64 << 20)
#define MEAS_MAX_COLS 4096
#define MEAS_MAX_ROWS 4096
#define MEAS_MAX_SPECTRA 20000

typedef struct meas_spectrum {
    char name[96];
    int n;
    double *lambda, *refl; /* owned */
    double lab[3], ita;
    int group;
} meas_spectrum;

typedef struct meas_set {
    meas_spectrum *s;
    int n, cap;
} meas_set;

static void meas_free(meas_set *m)
{
    for (int i = 0; i < m->n; i++) {
        free(m->s[i].lambda);
        free(m->s[i].refl);
    }
    free(m->s);
    memset(m, 0, sizeof *m);
}

/* Splits line at commas in place; returns the field count (or -1 past max). */
static int split_csv(char *line, char **f, int max)
{
    int n = 0;
    for (char *p = line;;) {
        if (n >= max) return -1;
        f[n++] = p;
        char *c = strchr(p, ',');
        if (!c) break;
        *c = 0;
        p = c + 1;
    }
    return n;
}

static int meas_read_csv(const char *path, meas_set *m, char *err, size_t errlen)
{
    FILE *f = fopen(path, "rb");
    if (!f) {
        snprintf(err, errlen, "%s: cannot open: %s", path, strerror(errno));
        return -1;
    }
    char *buf = malloc(MEAS_MAX_BYTES + 1);
    char **fields = malloc(sizeof(char *) * (MEAS_MAX_COLS + 1));
    double *lam = malloc(sizeof(double) * MEAS_MAX_ROWS);
    double *vals = NULL;
    char **names = NULL;
    int rc = -1, ncols = 0, nrows = 0;
    if (!buf || !fields || !lam) {
        snprintf(err, errlen, "%s: out of memory", path);
        goto done;
    }
    size_t len = fread(buf, 1, MEAS_MAX_BYTES + 1, f);
    if (ferror(f)) {
        snprintf(err, errlen, "%s: read error", path);
        goto done;
    }
    if (len > MEAS_MAX_BYTES) {
        snprintf(err, errlen, "%s: larger than %d MB", path, MEAS_MAX_BYTES >> 20);
        goto done;
    }
    buf[len] = 0;
    char *line = buf, *next;
    int lineno = 0;
    for (; line && *line; line = next) {
        next = strchr(line, '\n');
        if (next) *next++ = 0;
        lineno++;
        size_t l = strlen(line);
        if (l && line[l - 1] == '\r') line[--l] = 0;
        if (!l) continue;
        int nf = split_csv(line, fields, MEAS_MAX_COLS + 1);
        if (nf < 0) {
            snprintf(err, errlen, "%s: line %d: more than %d columns", path, lineno, MEAS_MAX_COLS);
            goto done;
        }
        if (!names) {
            if (nf < 2) {
                snprintf(err, errlen, "%s: header needs a wavelength column and at least one spectrum", path);
                goto done;
            }
            ncols = nf - 1;
            names = calloc((size_t)ncols, sizeof *names);
            vals = malloc(sizeof(double) * (size_t)ncols * MEAS_MAX_ROWS);
            if (!names || !vals) {
                snprintf(err, errlen, "%s: out of memory", path);
                goto done;
            }
            for (int c = 0; c < ncols; c++) names[c] = fields[c + 1];
            continue;
        }
        if (nf != ncols + 1) {
            snprintf(err, errlen, "%s: line %d: %d fields, the header has %d", path, lineno, nf, ncols + 1);
            goto done;
        }
        if (nrows >= MEAS_MAX_ROWS) {
            snprintf(err, errlen, "%s: more than %d rows", path, MEAS_MAX_ROWS);
            goto done;
        }
        for (int c = 0; c <= ncols; c++) {
            char *end;
            errno = 0;
            double v = strtod(fields[c], &end);
            if (end == fields[c] || *end || errno || !isfinite(v) || (c && (v < -0.05 || v > 1.5)) ||
                (!c && (v < 200 || v > 3000))) {
                snprintf(err, errlen, "%s: line %d field %d: \"%s\" is not a %s", path, lineno, c + 1, fields[c],
                         c ? "reflectance in [-0.05, 1.5]" : "wavelength in nm");
                goto done;
            }
            if (!c) lam[nrows] = v;
            else vals[(size_t)(c - 1) * MEAS_MAX_ROWS + nrows] = v;
        }
        if (nrows && !(lam[nrows] > lam[nrows - 1])) {
            snprintf(err, errlen, "%s: line %d: wavelength %g not increasing", path, lineno, lam[nrows]);
            goto done;
        }
        nrows++;
    }
    if (!names || nrows < 2) {
        snprintf(err, errlen, "%s: no spectra", path);
        goto done;
    }
    /* Colour needs 380-780 nm. A spectrum stopping short by up to 20 nm at
     * either end is held flat there (the CIE weights are tiny); more than
     * that is refused rather than guessed. */
    if (lam[0] > 400 || lam[nrows - 1] < 760) {
        snprintf(err, errlen, "%s: spectra cover %g-%g nm; need at least 400-760", path, lam[0], lam[nrows - 1]);
        goto done;
    }
    int pre = lam[0] > 380, post = lam[nrows - 1] < 780, n = nrows + pre + post;
    for (int c = 0; c < ncols; c++) {
        if (m->n >= MEAS_MAX_SPECTRA) {
            snprintf(err, errlen, "%s: more than %d spectra in all", path, MEAS_MAX_SPECTRA);
            goto done;
        }
        if (m->n == m->cap) {
            int cap = m->cap ? 2 * m->cap : 128;
            meas_spectrum *s = realloc(m->s, sizeof *s * (size_t)cap);
            if (!s) {
                snprintf(err, errlen, "%s: out of memory", path);
                goto done;
            }
            m->s = s;
            m->cap = cap;
        }
        meas_spectrum *s = &m->s[m->n];
        memset(s, 0, sizeof *s);
        snprintf(s->name, sizeof s->name, "%s", names[c]);
        s->n = n;
        s->lambda = malloc(sizeof(double) * (size_t)n);
        s->refl = malloc(sizeof(double) * (size_t)n);
        if (!s->lambda || !s->refl) {
            free(s->lambda);
            free(s->refl);
            snprintf(err, errlen, "%s: out of memory", path);
            goto done;
        }
        const double *v = vals + (size_t)c * MEAS_MAX_ROWS;
        int o = 0;
        if (pre) { s->lambda[o] = 380; s->refl[o++] = v[0]; }
        for (int r = 0; r < nrows; r++) { s->lambda[o] = lam[r]; s->refl[o++] = v[r]; }
        if (post) { s->lambda[o] = 780; s->refl[o++] = v[nrows - 1]; }
        m->n++;
    }
    rc = 0;
done:
    fclose(f);
    free(buf);
    free(fields);
    free(lam);
    free(vals);
    free(names);
    return rc;
}

static int cmp_str(const void *a, const void *b) { return strcmp(*(char *const *)a, *(char *const *)b); }

/* FILE.csv, or every *.csv in DIR (sorted) except files of repeat
 * measurements (name containing "repeats"), which would count their
 * subjects several times. */
static int meas_load(const char *path, meas_set *m, char *err, size_t errlen)
{
    memset(m, 0, sizeof *m);
    struct stat st;
    if (stat(path, &st) < 0) {
        snprintf(err, errlen, "%s: %s", path, strerror(errno));
        return -1;
    }
    if (!S_ISDIR(st.st_mode)) return meas_read_csv(path, m, err, errlen);
    DIR *d = opendir(path);
    if (!d) {
        snprintf(err, errlen, "%s: %s", path, strerror(errno));
        return -1;
    }
    char *names[256];
    int nn = 0;
    struct dirent *e;
    while ((e = readdir(d)) && nn < 256) {
        size_t l = strlen(e->d_name);
        if (l < 5 || strcmp(e->d_name + l - 4, ".csv") || strstr(e->d_name, "repeats")) continue;
        names[nn++] = strdup(e->d_name);
    }
    closedir(d);
    qsort(names, (size_t)nn, sizeof *names, cmp_str);
    int rc = nn ? 0 : -1;
    if (!nn) snprintf(err, errlen, "%s: no .csv files", path);
    for (int i = 0; i < nn; i++) {
        char full[4096];
        if (rc == 0 && names[i]) {
            snprintf(full, sizeof full, "%s/%s", path, names[i]);
            rc = meas_read_csv(full, m, err, errlen);
        }
        free(names[i]);
    }
    if (rc < 0) meas_free(m);
    return rc;
}

/* Tone groups by ITA° with the usual bounds (Chardon et al. 1991, Del Bino
 * et al. 2006): light > 41° (very light included), intermediate 28-41°, tan
 * 10-28°, brown -30-10°, dark < -30°. */
#define NGROUPS 5
static const char *const GROUP_NAMES[NGROUPS + 1] = { "light (>41)", "intermediate (28-41)", "tan (10-28)",
                                                      "brown (-30-10)", "dark (<-30)", "all" };
static int group_of(double ita) { return ita > 41 ? 0 : ita >= 28 ? 1 : ita >= 10 ? 2 : ita >= -30 ? 3 : 4; }

typedef struct fit_job {
    const skin_table *t;
    const meas_set *m;
    skin_fit_opts o;
    skin_fit_result *res;
    const unsigned char *sel; /* fit only spectra with sel[i] (NULL: all) */
    int failed;
} fit_job;

static void fit_chunk(void *ctx, int begin, int end)
{
    fit_job *j = ctx;
    for (int i = begin; i < end; i++) {
        if (j->sel && !j->sel[i]) continue;
        const meas_spectrum *s = &j->m->s[i];
        if (skin_fit(j->t, s->lambda, s->refl, s->n, &j->o, &j->res[i], NULL) < 0) j->failed = 1;
    }
}

static double pct(double *v, int n, double q)
{
    if (n <= 0) return NAN;
    qsort(v, (size_t)n, sizeof *v, cmp_d);
    double x = q * (n - 1);
    int i = (int)x;
    if (i >= n - 1) return v[n - 1];
    return v[i] + (x - i) * (v[i + 1] - v[i]);
}

/* Median, p90 and max ΔE2000 of the selected spectra of group g (NGROUPS:
 * all); returns the count. */
static int group_stats(const meas_set *m, const skin_fit_result *r, const unsigned char *sel, int g, double *md,
                       double *p90, double *mx)
{
    double *de = malloc(sizeof(double) * (size_t)(m->n ? m->n : 1));
    int n = 0;
    *md = *p90 = *mx = NAN;
    if (!de) return 0;
    for (int i = 0; i < m->n; i++)
        if ((!sel || sel[i]) && (g == NGROUPS || m->s[i].group == g)) de[n++] = r[i].de2000;
    *md = pct(de, n, 0.5);
    *p90 = pct(de, n, 0.9);
    *mx = n ? de[n - 1] : NAN;
    free(de);
    return n;
}

static void print_fit_table(const char *title, const meas_set *m, const skin_fit_result *r, int show_betam,
                            const unsigned char *sel)
{
    printf("   %s\n", title);
    printf("   %-21s %4s | %6s %6s %6s | %8s | %-15s %-15s%s\n", "group (ITA°)", "n", "med ΔE", "p90", "max",
           "med RMS", "Cm range", "Chd range", show_betam ? " βm range" : "");
    double *de = malloc(sizeof(double) * (size_t)m->n), *rms = malloc(sizeof(double) * (size_t)m->n);
    if (!de || !rms) {
        free(de);
        free(rms);
        return;
    }
    int nsel = 0;
    for (int g = 0; g <= NGROUPS; g++) {
        int n = 0;
        double cm0 = INFINITY, cm1 = -INFINITY, ch0 = INFINITY, ch1 = -INFINITY, b0 = INFINITY, b1 = -INFINITY;
        for (int i = 0; i < m->n; i++) {
            if (sel && !sel[i]) continue;
            if (g < NGROUPS && m->s[i].group != g) continue;
            de[n] = r[i].de2000;
            rms[n] = r[i].rms;
            n++;
            cm0 = fmin(cm0, r[i].p.cm); cm1 = fmax(cm1, r[i].p.cm);
            ch0 = fmin(ch0, r[i].p.chd); ch1 = fmax(ch1, r[i].p.chd);
            b0 = fmin(b0, r[i].p.betam); b1 = fmax(b1, r[i].p.betam);
        }
        if (g == NGROUPS) nsel = n;
        if (!n) {
            printf("   %-21s %4d |\n", GROUP_NAMES[g], 0);
            continue;
        }
        double mr = pct(rms, n, 0.5);
        double md = pct(de, n, 0.5), p90 = pct(de, n, 0.9), mx = de[n - 1];
        printf("   %-21s %4d | %6.2f %6.2f %6.2f | %8.4f | %.4f-%.4f   %.4f-%.4f%s", GROUP_NAMES[g], n, md, p90, mx,
               mr, cm0, cm1, ch0, ch1, show_betam ? "" : "\n");
        if (show_betam) printf("   %.2f-%.2f\n", b0, b1);
    }
    /* Which way it misses: measured minus model, medians over the selection. */
    double *dl = malloc(sizeof(double) * (size_t)m->n * 4);
    if (dl && nsel) {
        int within = 0, n = 0;
        for (int i = 0; i < m->n; i++) {
            if (sel && !sel[i]) continue;
            const double *a = r[i].lab_measured, *b = r[i].lab_model;
            dl[n] = a[0] - b[0];
            dl[nsel + n] = a[1] - b[1];
            dl[2 * nsel + n] = a[2] - b[2];
            dl[3 * nsel + n] = hypot(a[1], a[2]) - hypot(b[1], b[2]);
            within += r[i].de2000 <= 1.0;
            n++;
        }
        printf("   measured − model, medians: ΔL* %+.2f  Δa* %+.2f  Δb* %+.2f  ΔC* %+.2f;  %d of %d within 1 ΔE2000\n",
               pct(dl, nsel, 0.5), pct(dl + nsel, nsel, 0.5), pct(dl + 2 * nsel, nsel, 0.5),
               pct(dl + 3 * nsel, nsel, 0.5), within, nsel);
    }
    free(dl);
    free(de);
    free(rms);
}

/* The k largest residuals of the selection, by name, with which way each misses. */
static void print_worst(const meas_set *m, const skin_fit_result *r, const unsigned char *sel, int k)
{
    int *idx = malloc(sizeof(int) * (size_t)(m->n ? m->n : 1));
    if (!idx) return;
    int n = 0;
    for (int i = 0; i < m->n; i++)
        if (!sel || sel[i]) idx[n++] = i;
    /* Selection sort of the top k: n is at most a few hundred. */
    printf("   largest residuals:");
    for (int a = 0; a < k && a < n; a++) {
        int b = a;
        for (int c = a + 1; c < n; c++)
            if (r[idx[c]].de2000 > r[idx[b]].de2000) b = c;
        int t = idx[a]; idx[a] = idx[b]; idx[b] = t;
        const meas_spectrum *s = &m->s[idx[a]];
        const double *x = r[idx[a]].lab_measured, *y = r[idx[a]].lab_model;
        printf("%s\n     %-32s ITA %+6.1f  L* %5.1f  ΔE %5.2f  (ΔL* %+.1f Δa* %+.1f Δb* %+.1f)", a ? "" : "",
               s->name, s->ita, s->lab[0], r[idx[a]].de2000, x[0] - y[0], x[1] - y[1], x[2] - y[2]);
    }
    printf("\n");
    free(idx);
}

/* The set's fields that --tweak sets and --holdout may tune, with the range
 * a tuning searches. */
typedef struct set_field {
    const char *k;
    size_t off;
    double lo, hi;
} set_field;
static const set_field FIELDS[] = {
    { "betam", offsetof(skin_model, betam), 0, 1 },
    { "che_per_chd", offsetof(skin_model, che_per_chd), 0, 0.3 },
    { "gamma", offsetof(skin_model, gamma), 0.5, 1 },
    { "epi_mie", offsetof(skin_model, epi_mie), 1, 12 },
    { "epi_bmie", offsetof(skin_model, epi_bmie), 0.2, 2.5 },
    { "epi_ray", offsetof(skin_model, epi_ray), 0, 5 },
    { "derm_mie", offsetof(skin_model, derm_mie), 1, 12 },
    { "derm_bmie", offsetof(skin_model, derm_bmie), 0.2, 2.5 },
    { "derm_ray", offsetof(skin_model, derm_ray), 0, 5 },
    { "bili_epi_um", offsetof(skin_model, bili_epi_um), 0, 100 },
    { "bili_derm_um", offsetof(skin_model, bili_derm_um), 0, 100 },
};
#define NFIELDS ((int)(sizeof FIELDS / sizeof *FIELDS))

static const set_field *field_find(const char *k, size_t len)
{
    for (int i = 0; i < NFIELDS; i++)
        if (strlen(FIELDS[i].k) == len && !strncmp(k, FIELDS[i].k, len)) return &FIELDS[i];
    return NULL;
}

static double *field_ptr(skin_model *m, const set_field *f) { return (double *)((char *)m + f->off); }

/* Applies "field=value" to a copy of a set (sensitivity runs). */
static int apply_tweak(skin_model *m, const char *kv)
{
    const char *eq = strchr(kv, '=');
    if (!eq) return -1;
    const set_field *f = field_find(kv, (size_t)(eq - kv));
    double v;
    if (!f || cli_parse_float(eq + 1, 0, 1e6, &v) < 0) return -1;
    *field_ptr(m, f) = v;
    return 0;
}

/* ---- --holdout: tune on one half of the subjects, report on the other ---- */

/* The fixed split: subjects ranked by ITA° (lightest first, ties by name)
 * go alternately to half A (even ranks) and half B (odd ranks), so both
 * halves span every tone. It depends only on the measurements, so every
 * run, and every set, sees the same halves. */
static void holdout_split(const meas_set *m, unsigned char *half)
{
    for (int i = 0; i < m->n; i++) {
        int rank = 0;
        for (int j = 0; j < m->n; j++) {
            double a = m->s[j].ita, b = m->s[i].ita;
            if (a > b || (a == b && strcmp(m->s[j].name, m->s[i].name) < 0)) rank++;
        }
        half[i] = (unsigned char)(rank & 1);
    }
}

typedef struct tune_ctx {
    const meas_set *m;
    const unsigned char *sel;
    double specular;
    rig_pool *pool;
    skin_fit_result *res;
    int evals, builds;
    /* The last table and the set it was built for: βm and Che/Chd do not
     * change the table (it spans both), so tuning them reuses it. */
    skin_table *t;
    const skin_model *built_for;
    skin_model built;
} tune_ctx;

static int table_stale(const tune_ctx *c, const skin_model *sm)
{
    if (!c->t || c->built_for != sm) return 1;
    skin_model a = *sm, b = c->built;
    a.betam = b.betam = 0;
    a.che_per_chd = b.che_per_chd = 0;
    a.name = b.name = NULL;
    return memcmp(&a, &b, sizeof a) != 0;
}

/* Fits the selected spectra with set sm by ΔE2000; *mean is their mean
 * ΔE2000 (the tuning objective: smoother than the median it is judged by). */
static int fit_selected(tune_ctx *c, const skin_model *sm, double *mean)
{
    rig_error err;
    if (table_stale(c, sm)) {
        skin_table_free(c->t);
        c->t = NULL;
        if (skin_table_build(sm, c->pool, &c->t, &err) < 0) {
            cli_error("bench skin: %s", err.msg);
            return -1;
        }
        c->built_for = sm;
        c->built = *sm;
        c->builds++;
    }
    fit_job j = { c->t, c->m, { SKIN_FIT_DE2000, 0, c->specular }, c->res, c->sel, 0 };
    rig_pool_run(c->pool, c->m->n, 1, fit_chunk, &j);
    if (j.failed) {
        cli_error("bench skin: fit failed");
        return -1;
    }
    double s = 0;
    int n = 0;
    for (int i = 0; i < c->m->n; i++)
        if (c->sel[i]) {
            s += c->res[i].de2000;
            n++;
        }
    *mean = n ? s / n : NAN;
    c->evals++;
    return 0;
}

/* Coordinate descent: golden-section search of each field over its range,
 * two sweeps. The set is a handful of numbers shared by every subject, so
 * 50 subjects pin them well. */
#define TUNE_SWEEPS 2
#define TUNE_GOLDEN 10
static int tune_set(tune_ctx *c, skin_model *sm, const set_field *const *tf, int ntf, double *best)
{
    if (fit_selected(c, sm, best) < 0) return -1;
    const double g = 0.5 * (sqrt(5.0) - 1);
    for (int sw = 0; sw < TUNE_SWEEPS; sw++)
        for (int q = 0; q < ntf; q++) {
            double *v = field_ptr(sm, tf[q]), keep = *v, a = tf[q]->lo, b = tf[q]->hi;
            double x1 = b - g * (b - a), x2 = a + g * (b - a), f1, f2;
            *v = x1;
            if (fit_selected(c, sm, &f1) < 0) return -1;
            *v = x2;
            if (fit_selected(c, sm, &f2) < 0) return -1;
            for (int it = 0; it < TUNE_GOLDEN; it++) {
                if (f1 < f2) {
                    b = x2; x2 = x1; f2 = f1; x1 = b - g * (b - a);
                    *v = x1;
                    if (fit_selected(c, sm, &f1) < 0) return -1;
                } else {
                    a = x1; x1 = x2; f1 = f2; x2 = a + g * (b - a);
                    *v = x2;
                    if (fit_selected(c, sm, &f2) < 0) return -1;
                }
            }
            double xb = f1 < f2 ? x1 : x2, fb = fmin(f1, f2);
            if (fb < *best) {
                *best = fb;
                *v = xb;
            } else {
                *v = keep;
            }
        }
    return 0;
}

static void print_set_values(const skin_model *sm, const set_field *const *tf, int ntf)
{
    for (int q = 0; q < ntf; q++) printf("%s%s %.4g", q ? ", " : "", tf[q]->k, *field_ptr((skin_model *)sm, tf[q]));
}

/* One summary line of a half against the targets (median ≤ 1.5, p90 ≤ 3.0,
 * every group's median ≤ 2.0). */
static void print_targets(const char *label, const meas_set *m, const skin_fit_result *r, const unsigned char *sel)
{
    double md = NAN, p90 = NAN, mx = NAN, worst = 0;
    group_stats(m, r, sel, NGROUPS, &md, &p90, &mx);
    const char *wname = "-";
    for (int g = 0; g < NGROUPS; g++) {
        double gm, gp, gx;
        if (group_stats(m, r, sel, g, &gm, &gp, &gx) && gm > worst) {
            worst = gm;
            wname = GROUP_NAMES[g];
        }
    }
    printf("   %s: median %.2f (≤ 1.5 %s), p90 %.2f (≤ 3.0 %s), worst group median %.2f %s (≤ 2.0 %s)\n", label, md,
           md <= 1.5 ? "met" : "missed", p90, p90 <= 3.0 ? "met" : "missed", worst, wname,
           worst <= 2.0 ? "met" : "missed");
}

static int bench_holdout(const meas_set *m, const skin_model *base, const char *tune, double specular,
                         rig_pool *pool)
{
    const set_field *tf[NFIELDS];
    int ntf = 0;
    /* "none": the split and the reports without tuning (a quick check). */
    for (const char *p = strcmp(tune, "none") ? tune : ""; *p && ntf < NFIELDS;) {
        const char *e = strchr(p, ',');
        size_t len = e ? (size_t)(e - p) : strlen(p);
        if (!(tf[ntf++] = field_find(p, len))) {
            cli_error("bench skin: --tune: unknown field \"%.*s\"", (int)len, p);
            return CLI_USAGE;
        }
        p += len + (e ? 1 : 0);
    }
    unsigned char *half = malloc((size_t)m->n), *sel = malloc((size_t)m->n);
    skin_fit_result *res = malloc(sizeof *res * (size_t)m->n);
    tune_ctx c = { m, sel, specular, pool, res, 0, 0, NULL, NULL, { 0 } };
    int rc = half && sel && res ? CLI_OK : CLI_FAIL;
    if (rc != CLI_OK) goto done;
    holdout_split(m, half);
    int na = 0;
    for (int i = 0; i < m->n; i++) na += !half[i];
    printf("\n== held-out validation, set %s: subjects ranked by ITA°, alternate ranks to half A (%d) and B (%d);\n"
           "   tuned by the mean ΔE2000 of one half (%s; golden section, %d sweeps), reported on the other\n",
           base->name, na, m->n - na, tune, TUNE_SWEEPS);
    for (int h = 0; h < 2 && rc == CLI_OK; h++) {
        double mean;
        for (int i = 0; i < m->n; i++) sel[i] = half[i] == h;
        if (fit_selected(&c, base, &mean) < 0) { rc = CLI_FAIL; break; }
        char title[160];
        snprintf(title, sizeof title, "half %c, set %s as given (mean ΔE2000 %.3f):", 'A' + h, base->name, mean);
        print_fit_table(title, m, res, 0, sel);
        print_targets("as given", m, res, sel);
    }
    skin_model tuned; /* outlives the loop: the cached table points at it */
    for (int h = 0; h < 2 && rc == CLI_OK; h++) {
        double t0 = cli_now(), mean;
        tuned = *base;
        tuned.name = "tuned";
        for (int i = 0; i < m->n; i++) sel[i] = half[i] == h;
        c.evals = c.builds = 0;
        if (tune_set(&c, &tuned, tf, ntf, &mean) < 0) { rc = CLI_FAIL; break; }
        printf("\n   tuned on half %c: ", 'A' + h);
        print_set_values(&tuned, tf, ntf);
        printf(" (in-sample mean ΔE2000 %.3f; %d fits of the half, %d tables, %.1f s)\n", mean, c.evals, c.builds,
               cli_now() - t0);
        for (int i = 0; i < m->n; i++) sel[i] = half[i] != h;
        if (fit_selected(&c, &tuned, &mean) < 0) { rc = CLI_FAIL; break; }
        char title[160];
        snprintf(title, sizeof title, "reported on half %c (held out; mean ΔE2000 %.3f):", 'B' - h, mean);
        print_fit_table(title, m, res, 0, sel);
        print_targets("held out", m, res, sel);
        print_worst(m, res, sel, 5);
    }
done:
    skin_table_free(c.t);
    free(half);
    free(sel);
    free(res);
    return rc;
}

static int bench_measured(const char *path, const skin_model *only, const skin_model *tweaked,
                          int fit_betam, double specular, const char *holdout_tune, rig_pool *pool)
{
    meas_set m;
    char e[512];
    if (meas_load(path, &m, e, sizeof e) < 0) {
        cli_error("bench skin: %s", e);
        return CLI_FAIL;
    }
    double white[3];
    rig_error err;
    if (skin_white_xyz(white, &err) < 0) {
        cli_error("bench skin: %s", err.msg);
        meas_free(&m);
        return CLI_FAIL;
    }
    int count[NGROUPS] = { 0 };
    for (int i = 0; i < m.n; i++) {
        double xyz[3];
        if (skin_sparse_spectrum_to_xyz(m.s[i].lambda, m.s[i].refl, m.s[i].n, xyz, &err) < 0) {
            cli_error("bench skin: %s: %s", m.s[i].name, err.msg);
            meas_free(&m);
            return CLI_FAIL;
        }
        skin_xyz_to_lab(xyz, white, m.s[i].lab);
        m.s[i].ita = atan2(m.s[i].lab[0] - 50, m.s[i].lab[2]) * 180 / M_PI;
        m.s[i].group = group_of(m.s[i].ita);
        count[m.s[i].group]++;
    }
    printf("Fit to measured skin: %d spectra from %s (by ITA°: %d light, %d intermediate, %d tan, %d brown, %d dark)\n",
           m.n, path, count[0], count[1], count[2], count[3], count[4]);
    printf("Per spectrum the best (Cm, Chd%s) by each metric; model R(λ) %s; colour D65, CIE 1931 2°.\n",
           fit_betam ? ", βm" : "",
           specular > 0 ? "+ Fresnel surface reflection 0.028 (the measurement geometry includes specular)"
                        : "diffuse only (no surface reflection added)");
    if (holdout_tune) {
        int rc = bench_holdout(&m, tweaked ? tweaked : only ? only : skin_model_default(), holdout_tune, specular,
                               pool);
        meas_free(&m);
        return rc;
    }
    const skin_model *sets[3];
    int ns = 0;
    if (only) sets[ns++] = only;
    else {
        sets[ns++] = skin_model_find("dj2006");
        sets[ns++] = skin_model_default();
    }
    if (tweaked) sets[ns++] = tweaked;
    skin_fit_result *res = malloc(sizeof *res * (size_t)m.n);
    int rc = res ? CLI_OK : CLI_FAIL;
    for (int si = 0; si < ns && rc == CLI_OK; si++) {
        const skin_model *sm = sets[si];
        double t0 = cli_now();
        skin_table *t = NULL;
        if (skin_table_build(sm, pool, &t, &err) < 0) {
            cli_error("bench skin: %s", err.msg);
            rc = CLI_FAIL;
            break;
        }
        printf("\n== parameter set %s%s: betam %.2f, Che %.2f·Chd, γ %.2f; μs' epidermis %.3g(λ/500)^-%.3g + %.3g(λ/500)^-4,"
               " dermis %.3g(λ/500)^-%.3g + %.3g(λ/500)^-4 mm^-1\n",
               sm->name, sm == tweaked ? " (tweaked)" : sm == skin_model_default() ? " (default)" : "", sm->betam,
               sm->che_per_chd, sm->gamma, sm->epi_mie, sm->epi_bmie, sm->epi_ray, sm->derm_mie, sm->derm_bmie,
               sm->derm_ray);
        if (sm->bili_epi_um > 0 || sm->bili_derm_um > 0)
            printf("   bilirubin: epidermis %.3g, dermis %.3g µmol/L\n", sm->bili_epi_um, sm->bili_derm_um);
        for (int metric = 0; metric < 2 && rc == CLI_OK; metric++) {
            fit_job j = { t, &m, { metric, fit_betam, specular }, res, NULL, 0 };
            rig_pool_run(pool, m.n, 1, fit_chunk, &j);
            if (j.failed) {
                cli_error("bench skin: fit failed");
                rc = CLI_FAIL;
                break;
            }
            print_fit_table(metric == 0 ? "fit by ΔE2000:" : "fit by spectral RMS (ΔE2000 of that fit):", &m, res,
                            fit_betam, NULL);
        }
        printf("   (%.1f s)\n", cli_now() - t0);
        skin_table_free(t);
    }
    free(res);
    meas_free(&m);
    return rc;
}

/* ---- 4. the cost of βm as a third axis: K tables at βm = 0, 1/(K-1), ...,
 * 1, sampled bilinearly in (Cm, Chd) and linearly between the two slices
 * around a point's βm, against direct evaluation at random (Cm, Chd, βm).
 * Nothing uses such a table yet; this measures what one would cost. */
static int bench_betam_slices(const skin_model *set, long npoints, const double white[3], rig_pool *pool)
{
    double *u = malloc(sizeof(double) * (size_t)npoints), *v = malloc(sizeof(double) * (size_t)npoints);
    double *b = malloc(sizeof(double) * (size_t)npoints), *de = malloc(sizeof(double) * (size_t)npoints);
    double (*ref)[3] = malloc(sizeof(double[3]) * (size_t)npoints);
    int rc = u && v && b && de && ref ? 0 : -1;
    rig_rng rr = rig_rng_make(2, 0);
    for (long i = 0; rc == 0 && i < npoints; i++) {
        u[i] = rig_rng_uniform(&rr);
        v[i] = rig_rng_uniform(&rr);
        b[i] = rig_rng_uniform(&rr);
    }
    direct_job dj = { set, u, v, ref, 0, b };
    if (rc == 0) rig_pool_run(pool, (int)npoints, 1, direct_chunk, &dj);
    if (rc == 0 && dj.failed) rc = -1;
    if (rc == 0) {
        printf("\n4. βm as a third axis, %dx%d slices (cost of a 3-D table; not used by unmix or the renderer):\n"
               "   bilinear in each slice, linear between slices, vs direct evaluation at %ld random (Cm, Chd, βm)\n",
               SKIN_LUT_DEFAULT_SIZE, SKIN_LUT_DEFAULT_SIZE, npoints);
        printf("   %6s %10s %10s %10s %10s\n", "slices", "max ΔE", "mean ΔE", "build s", "size kB");
    }
    static const int ks[] = { 2, 3, 5, 9 };
    for (size_t ki = 0; rc == 0 && ki < sizeof ks / sizeof *ks; ki++) {
        int k = ks[ki];
        skin_model ms[9];
        skin_lut *sl[9] = { NULL };
        double tb = cli_now();
        rig_error err;
        for (int q = 0; q < k && rc == 0; q++) {
            ms[q] = *set;
            ms[q].betam = (double)q / (k - 1);
            if (skin_lut_build_model(&ms[q], SKIN_LUT_DEFAULT_SIZE, pool, &sl[q], &err) < 0) {
                cli_error("bench skin: %s", err.msg);
                rc = -1;
            }
        }
        tb = cli_now() - tb;
        double mx = 0, sum = 0;
        for (long i = 0; rc == 0 && i < npoints; i++) {
            double x = b[i] * (k - 1);
            int q = (int)x;
            if (q > k - 2) q = k - 2;
            double t = x - q;
            float c0[3], c1[3];
            float cm = (float)(SKIN_CM_MAX * pow(u[i], 3)), chd = (float)(SKIN_CHD_MAX * pow(v[i], 3));
            skin_lut_sample(sl[q], cm, chd, c0);
            skin_lut_sample(sl[q + 1], cm, chd, c1);
            double r[3], xyz[3], lab[3];
            for (int c = 0; c < 3; c++) r[c] = (1 - t) * c0[c] + t * c1[c];
            skin_linear_srgb_to_xyz(r, xyz);
            skin_xyz_to_lab(xyz, white, lab);
            de[i] = skin_ciede2000(lab, ref[i]);
            mx = fmax(mx, de[i]);
            sum += de[i];
        }
        for (int q = 0; q < k; q++) skin_lut_free(sl[q]);
        if (rc == 0)
            printf("   %6d %10.4f %10.4f %10.2f %10.0f\n", k, mx, sum / (double)npoints, tb,
                   k * SKIN_LUT_DEFAULT_SIZE * SKIN_LUT_DEFAULT_SIZE * 3 * 4 / 1024.0);
    }
    free(u);
    free(v);
    free(b);
    free(de);
    free(ref);
    return rc;
}

int cli_bench_skin_main(int argc, char **argv)
{
    long photons = 50000, npoints = 200;
    int skip_mc = 0, fit_betam = 0, no_spec = 0, holdout = 0;
    const char *tune = "betam";
    const char *measured = NULL;
    const skin_model *set = NULL;
    skin_model tweak;
    int ntweak = 0;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) {
            printf("usage: blush bench skin [--photons P] [--points K] [--no-mc] [--params NAME]\n"
                   "       blush bench skin --measured DIR|FILE.csv [--params NAME] [--fit-betam] [--no-specular]\n"
                   "                        [--tweak FIELD=VALUE ...] [--holdout [--tune F,F...]]\n"
                   "  Solver accuracy against Monte Carlo (P photons per wavelength, default 50000),\n"
                   "  LUT size against interpolation error at K random points (default 200), and the\n"
                   "  default table's build time. Takes a few minutes on two cores.\n"
                   "  --params NAME  optical set: " SKIN_MODEL_NAMES "\n"
                   "  --measured     fit every measured spectrum (CSV: wavelength_nm, then one column per\n"
                   "                 spectrum; a folder: its *.csv except *repeats*) by ΔE2000 and by spectral\n"
                   "                 RMS, per ITA° group, dj2006 beside the default unless --params is given\n"
                   "  --fit-betam    also fit the eumelanin share per spectrum\n"
                   "  --no-specular  compare diffuse reflectance only (default adds the surface's Fresnel\n"
                   "                 reflection, as sphere measurements with specular included see it)\n"
                   "  --tweak F=V    add a third set: the --params set (else the default) with field F\n"
                   "                 (betam, che_per_chd, gamma, epi_mie, epi_bmie, epi_ray, derm_mie,\n"
                   "                 derm_bmie, derm_ray, bili_epi_um, bili_derm_um) set to V (sensitivity\n"
                   "                 runs, SKIN.md)\n"
                   "  --holdout      held-out validation: the subjects split in two fixed halves (ranked by\n"
                   "                 ITA°, alternate ranks), the set (--params, with any --tweak) tuned on\n"
                   "                 one half and reported on the other, then the halves swapped; prints\n"
                   "                 both halves as given, both held-out reports and the largest residuals\n"
                   "  --tune F,F     the fields --holdout tunes (default betam; the --tweak names)\n");
            return CLI_OK;
        } else if (!strcmp(argv[i], "--photons") && i + 1 < argc) {
            if (cli_parse_int(argv[++i], 100, 100000000, &photons) < 0)
                return cli_usage_error("bench skin", "--photons: bad value \"%s\"", argv[i]);
        } else if (!strcmp(argv[i], "--points") && i + 1 < argc) {
            if (cli_parse_int(argv[++i], 1, 100000, &npoints) < 0)
                return cli_usage_error("bench skin", "--points: bad value \"%s\"", argv[i]);
        } else if (!strcmp(argv[i], "--no-mc")) {
            skip_mc = 1;
        } else if (!strcmp(argv[i], "--measured") && i + 1 < argc) {
            measured = argv[++i];
        } else if (!strcmp(argv[i], "--params") && i + 1 < argc) {
            if (!(set = skin_model_find(argv[++i])))
                return cli_usage_error("bench skin", "--params: unknown set \"%s\" (" SKIN_MODEL_NAMES ")", argv[i]);
        } else if (!strcmp(argv[i], "--fit-betam")) {
            fit_betam = 1;
        } else if (!strcmp(argv[i], "--holdout")) {
            holdout = 1;
        } else if (!strcmp(argv[i], "--tune") && i + 1 < argc) {
            tune = argv[++i];
        } else if (!strcmp(argv[i], "--no-specular")) {
            no_spec = 1;
        } else if (!strcmp(argv[i], "--tweak") && i + 1 < argc) {
            if (!ntweak++) tweak = set ? *set : *skin_model_default();
            if (apply_tweak(&tweak, argv[++i]) < 0)
                return cli_usage_error("bench skin", "--tweak: bad FIELD=VALUE \"%s\"", argv[i]);
            tweak.name = "tweaked";
        } else {
            return cli_usage_error("bench skin", "unknown option \"%s\"", argv[i]);
        }
    }
    if (ntweak && !measured) return cli_usage_error("bench skin", "--tweak needs --measured");
    if (holdout && !measured) return cli_usage_error("bench skin", "--holdout needs --measured");
    if (holdout && fit_betam) return cli_usage_error("bench skin", "--holdout fits (Cm, Chd) only: drop --fit-betam");
    if (measured)
        return bench_measured(measured, set, ntweak ? &tweak : NULL, fit_betam, no_spec ? 0 : SKIN_FRESNEL0,
                              holdout ? tune : NULL, cli_pool());
    if (!set) set = skin_model_default();
    rig_error err;
    double white[3];
    if (skin_white_xyz(white, &err) < 0) {
        cli_error("bench skin: %s", err.msg);
        return CLI_FAIL;
    }
    rig_pool *pool = cli_pool();
    int threads = pool ? rig_pool_threads(pool) : 1;
    printf("blush bench skin  (%d threads, %ld CPUs online)\n", threads, sysconf(_SC_NPROCESSORS_ONLN));
    printf("slab: epidermis %.2f mm over semi-infinite dermis, n %.1f under air, HG g %.1f (mus = mus'/(1-g)),\n"
           "      collimated normal beam, specular excluded; parameter set %s: betam %.2f, Che = %.2f Chd\n\n",
           SKIN_EPI_MM, SKIN_INDEX, SKIN_G, set->name, set->betam, set->che_per_chd);

    /* ---- 1. solvers against Monte Carlo ---- */
    if (!skip_mc) {
        static double lam[MC_NL], mc[NPTS][MC_NL], mcse[NPTS][MC_NL], ad[NPTS][MC_NL], dif[NPTS][MC_NL];
        double t0 = cli_now();
        for (int k = 0; k < MC_NL; k++) {
            lam[k] = 380 + MC_STEP * k;
            skin_mc_point pts[NPTS];
            skin_optics o[NPTS];
            for (int a = 0; a < NCM; a++)
                for (int b = 0; b < NCHD; b++) {
                    skin_params p;
                    skin_params_model(&p, set, CM_PTS[a], CHD_PTS[b]);
                    int i = a * NCHD + b;
                    if (skin_optics_at(&p, lam[k], &o[i], &err) < 0) {
                        cli_error("bench skin: %s", err.msg);
                        return CLI_FAIL;
                    }
                    pts[i].mua_epi = o[i].mua_epi;
                    pts[i].mua_derm = o[i].mua_derm;
                    ad[i][k] = skin_slab_reflectance(&o[i], 0);
                    dif[i][k] = skin_slab_reflectance_diffusion(&o[i]);
                }
            skin_mc_config cfg = { o[0].musp_epi, o[0].musp_derm, 0, 0, 0, photons, 0x5eed0000u + (uint64_t)k };
            skin_mc_result res[NPTS];
            if (skin_mc_run(&cfg, pts, NPTS, pool, res) < 0) {
                cli_error("bench skin: Monte Carlo failed at %g nm", lam[k]);
                return CLI_FAIL;
            }
            for (int i = 0; i < NPTS; i++) {
                mc[i][k] = res[i].r;
                mcse[i][k] = res[i].se;
            }
            fprintf(stderr, "\rblush bench skin: Monte Carlo %3.0f nm (%.0f s)   ", lam[k], cli_now() - t0);
        }
        fprintf(stderr, "\n");
        double tmc = cli_now() - t0;
        printf("1. Solver accuracy against Monte Carlo (%ld photons per wavelength, %d wavelengths 380-780 nm every %d nm, %.0f s)\n",
               photons, MC_NL, MC_STEP, tmc);
        printf("   R: Monte Carlo ± standard error / adding-doubling / diffusion (multipole+dipole);\n"
               "   ΔE2000 of each solver's colour against the Monte Carlo colour\n");
        printf("   %-6s %-5s | %-27s | %-27s | %-27s | %7s %7s\n", "Cm", "Chd", "R(460 nm)", "R(560 nm)",
               "R(660 nm)", "ΔE AD", "ΔE diff");
        double dead[NPTS], dedif[NPTS];
        int show[3] = { (460 - 380) / MC_STEP, (560 - 380) / MC_STEP, (660 - 380) / MC_STEP };
        for (int i = 0; i < NPTS; i++) {
            double lm[3], la[3], ld[3];
            lab_of(lam, mc[i], MC_NL, white, lm);
            lab_of(lam, ad[i], MC_NL, white, la);
            lab_of(lam, dif[i], MC_NL, white, ld);
            dead[i] = skin_ciede2000(la, lm);
            dedif[i] = skin_ciede2000(ld, lm);
            printf("   %-6.3f %-5.2f |", CM_PTS[i / NCHD], CHD_PTS[i % NCHD]);
            for (int s = 0; s < 3; s++) {
                int k = show[s];
                printf(" %.4f±%.4f %.4f %.4f |", mc[i][k], mcse[i][k], ad[i][k], dif[i][k]);
            }
            printf(" %7.3f %7.3f\n", dead[i], dedif[i]);
        }
        double mxa = 0, mxd = 0;
        for (int i = 0; i < NPTS; i++) {
            if (dead[i] > mxa) mxa = dead[i];
            if (dedif[i] > mxd) mxd = dedif[i];
        }
        printf("   adding-doubling vs Monte Carlo: median %.3f  max %.3f ΔE2000 (target ≤ 1.0; includes MC noise)\n",
               median(dead, NPTS), mxa);
        printf("   diffusion       vs Monte Carlo: median %.3f  max %.3f ΔE2000\n\n", median(dedif, NPTS), mxd);
    }

    /* ---- 2. LUT size against interpolation error ---- */
    double *u = malloc(sizeof(double) * (size_t)npoints), *v = malloc(sizeof(double) * (size_t)npoints);
    double (*ref)[3] = malloc(sizeof(double[3]) * (size_t)npoints);
    if (!u || !v || !ref) {
        cli_error("bench skin: out of memory");
        return CLI_FAIL;
    }
    rig_rng rr = rig_rng_make(1, 0);
    for (long i = 0; i < npoints; i++) {
        /* Uniform over the table's own (cube-root) domain, edges included. */
        u[i] = rig_rng_uniform(&rr);
        v[i] = rig_rng_uniform(&rr);
    }
    double t0 = cli_now();
    direct_job dj = { set, u, v, ref, 0, NULL };
    rig_pool_run(pool, (int)npoints, 1, direct_chunk, &dj);
    double tdirect = cli_now() - t0;
    if (dj.failed) {
        cli_error("bench skin: direct evaluation failed");
        return CLI_FAIL;
    }
    printf("2. LUT side N against error (bilinear sampling vs direct evaluation at %ld random points,\n"
           "   uniform in (cbrt(Cm/0.5), cbrt(Chd/0.32)); direct: %.1f ms per point per thread)\n",
           npoints, 1e3 * tdirect * threads / (double)npoints);
    printf("   %5s %10s %10s %10s %9s\n", "N", "max ΔE", "mean ΔE", "p99 ΔE", "build s");
    static const int sizes[] = { 8, 16, 24, 32, 48, 64, 96, 128, 256 };
    double *de = malloc(sizeof(double) * (size_t)npoints);
    for (size_t si = 0; si < sizeof sizes / sizeof *sizes; si++) {
        skin_lut *lut = NULL;
        double tb = cli_now();
        if (skin_lut_build_model(set, sizes[si], pool, &lut, &err) < 0) {
            cli_error("bench skin: %s", err.msg);
            return CLI_FAIL;
        }
        tb = cli_now() - tb;
        double mx = 0, sum = 0;
        for (long i = 0; i < npoints; i++) {
            float rgb[3];
            skin_lut_sample(lut, (float)(SKIN_CM_MAX * pow(u[i], 3)), (float)(SKIN_CHD_MAX * pow(v[i], 3)), rgb);
            double r[3] = { rgb[0], rgb[1], rgb[2] }, xyz[3], lab[3];
            skin_linear_srgb_to_xyz(r, xyz);
            skin_xyz_to_lab(xyz, white, lab);
            de[i] = skin_ciede2000(lab, ref[i]);
            if (de[i] > mx) mx = de[i];
            sum += de[i];
        }
        qsort(de, (size_t)npoints, sizeof *de, cmp_d);
        printf("   %5d %10.4f %10.4f %10.4f %9.2f%s\n", sizes[si], mx, sum / (double)npoints,
               de[(size_t)((npoints - 1) * 0.99)], tb, sizes[si] == SKIN_LUT_DEFAULT_SIZE ? "   <- default" : "");
        skin_lut_free(lut);
    }
    free(de);
    free(u);
    free(v);
    free(ref);

    /* ---- 3. default table: cold build and cache hit ---- */
    char dir[] = "/tmp/blush-bench-skin-XXXXXX";
    if (!mkdtemp(dir)) {
        cli_error("bench skin: cannot make a temporary cache folder");
        return CLI_FAIL;
    }
    const char *old = getenv("BLUSH_CACHE_DIR");
    char *saved = old ? strdup(old) : NULL;
    setenv("BLUSH_CACHE_DIR", dir, 1);
    skin_lut *lut = NULL;
    double tc = cli_now();
    int from = -1, rc = skin_lut_cached_model(set, SKIN_LUT_DEFAULT_SIZE, pool, &lut, &from, &err);
    tc = cli_now() - tc;
    skin_lut_free(lut);
    lut = NULL;
    double th = cli_now();
    int from2 = -1;
    if (rc == 0) rc = skin_lut_cached_model(set, SKIN_LUT_DEFAULT_SIZE, pool, &lut, &from2, &err);
    th = cli_now() - th;
    skin_lut_free(lut);
    char path[4400];
    if (skin_lut_cache_path_model(set, SKIN_LUT_DEFAULT_SIZE, path, sizeof path, NULL) == 0) unlink(path);
    rmdir(dir);
    if (saved) setenv("BLUSH_CACHE_DIR", saved, 1);
    else unsetenv("BLUSH_CACHE_DIR");
    free(saved);
    if (rc < 0) {
        cli_error("bench skin: %s", err.msg);
        return CLI_FAIL;
    }
    printf("\n3. Default table %dx%d: cold build %.2f s on %d threads (target < 10 s on two cores), cache hit %.4f s%s\n",
           SKIN_LUT_DEFAULT_SIZE, SKIN_LUT_DEFAULT_SIZE, tc, threads, th,
           (from == 0 && from2 == 1) ? "" : "  (cache did not behave: check)");
    return bench_betam_slices(set, npoints, white, pool) < 0 ? CLI_FAIL : CLI_OK;
}
