/* Spectral tables and optical properties of the two-layer skin model,
 * exactly as ../data/spectra/SKIN_MODEL.md states them (mm^-1, nm). */
#include "skin_internal.h"

#include <errno.h>
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The tables are a few kB; anything much larger is not one of them. */
#define SKIN_CSV_MAX_BYTES (1 << 20)

static const char *data_dir(void) { return rig_data_dir(); }

/* Reads a CSV with one header line and `ncols` numeric columns into
 * cols[c][row]; checks strictly increasing first column, finite values >= 0. */
static int read_csv(const char *name, int ncols, int maxrows, double **cols, int *nrows,
                    uint64_t *hash, rig_error *err)
{
    char path[4096];
    if (snprintf(path, sizeof path, "%s/spectra/%s", data_dir(), name) >= (int)sizeof path)
        return rig_error_set(err, RIG_EINVAL, "%s: data path too long", name);
    FILE *f = fopen(path, "rb");
    if (!f)
        return rig_error_set(err, RIG_EIO, "%s: cannot open: %s (set BLUSH_DATA_DIR to the data folder)",
                             path, strerror(errno));
    char *buf = malloc(SKIN_CSV_MAX_BYTES + 1);
    if (!buf) {
        fclose(f);
        return rig_error_set(err, RIG_ENOMEM, "%s: out of memory", path);
    }
    size_t len = fread(buf, 1, SKIN_CSV_MAX_BYTES + 1, f);
    int ioerr = ferror(f);
    fclose(f);
    int rc = 0;
    if (ioerr) {
        rc = rig_error_set(err, RIG_EIO, "%s: read error", path);
        goto done;
    }
    if (len > SKIN_CSV_MAX_BYTES) {
        rc = rig_error_set(err, RIG_EFORMAT, "%s: larger than %d bytes", path, SKIN_CSV_MAX_BYTES);
        goto done;
    }
    buf[len] = 0;
    *hash = skin__fnv1a(*hash, buf, len);
    char *line = buf, *next;
    int lineno = 0, row = 0;
    for (; line && *line; line = next) {
        next = strchr(line, '\n');
        if (next) *next++ = 0;
        lineno++;
        size_t l = strlen(line);
        if (l && line[l - 1] == '\r') line[--l] = 0;
        if (lineno == 1 || l == 0) continue; /* header, trailing blank line */
        if (row >= maxrows) {
            rc = rig_error_set(err, RIG_EFORMAT, "%s: more than %d rows", path, maxrows);
            goto done;
        }
        char *p = line;
        for (int c = 0; c < ncols; c++) {
            char *end;
            errno = 0;
            double v = strtod(p, &end);
            if (end == p || errno || !isfinite(v) || v < 0) {
                rc = rig_error_set(err, RIG_EFORMAT, "%s: line %d field %d: not a finite number >= 0",
                                   path, lineno, c + 1);
                goto done;
            }
            if (*end != (c + 1 < ncols ? ',' : 0)) {
                rc = rig_error_set(err, RIG_EFORMAT, "%s: line %d: expected %d comma-separated fields",
                                   path, lineno, ncols);
                goto done;
            }
            cols[c][row] = v;
            p = end + 1;
        }
        if (row > 0 && !(cols[0][row] > cols[0][row - 1])) {
            rc = rig_error_set(err, RIG_EFORMAT, "%s: line %d: wavelength %g not increasing", path,
                               lineno, cols[0][row]);
            goto done;
        }
        row++;
    }
    *nrows = row;
done:
    free(buf);
    return rc;
}

/* Linear interpolation in a table on an increasing grid; x must be inside. */
static double interp(const double *xs, const double *ys, int n, double x)
{
    int lo = 0, hi = n - 1;
    while (hi - lo > 1) {
        int mid = (lo + hi) / 2;
        if (xs[mid] <= x) lo = mid; else hi = mid;
    }
    double t = (x - xs[lo]) / (xs[hi] - xs[lo]);
    return ys[lo] + t * (ys[hi] - ys[lo]);
}

/* Checks that a table covers [lo, hi] on an exact step (the files state
 * their grids; a different grid means a different file). */
static int check_grid(const char *name, const double *l, int n, double lo, double hi, double step,
                      rig_error *err)
{
    if (n < 2 || l[0] > lo || l[n - 1] < hi)
        return rig_error_set(err, RIG_EFORMAT, "%s: covers %g-%g nm, need %g-%g", name,
                             n ? l[0] : 0.0, n ? l[n - 1] : 0.0, lo, hi);
    for (int i = 1; i < n; i++)
        if (fabs(l[i] - l[i - 1] - step) > 1e-9)
            return rig_error_set(err, RIG_EFORMAT, "%s: row %d: step %g nm, expected %g", name, i + 1,
                                 l[i] - l[i - 1], step);
    return 0;
}

static double blood_from_eps(double gamma, double oxy, double deoxy)
{
    /* SKIN_MODEL.md note 2: μa = ln(10)·ε·150/64500 per cm, /10 per mm. */
    const double k = log(10.0) * 150.0 / 64500.0 / 10.0;
    return gamma * k * oxy + (1.0 - gamma) * k * deoxy;
}

/* ---- bilirubin's band ----
 * The model's own absorption band for bilirubin IXα in chloroform, one
 * Gaussian in wavenumber (an electronic band is, to first order,
 * symmetric in energy rather than in wavelength):
 *     ε(λ) = ε_peak · exp(−4 ln 2 · ((10^7/λ − 10^7/λ_peak) / FWHM)^2)
 * Three scalars (docs/SKIN.md, data/spectra/SOURCES.md): λ_peak 451 nm
 * and ε_peak 55 000 cm^-1/M (Agati & Fusi 1990), and a full width at half
 * maximum of 4 400 cm^-1 (half maximum near 410 and 501 nm). The real
 * band is two exciton components and skewed; one Gaussian is what three
 * numbers can say, and it needs no third-party table. */
#define SKIN__BILI_PEAK_NM 451.0
#define SKIN__BILI_EPS_PEAK 55000.0
#define SKIN__BILI_FWHM_CM1 4400.0

double skin__bili_eps(double l)
{
    double x = (1e7 / l - 1e7 / SKIN__BILI_PEAK_NM) / SKIN__BILI_FWHM_CM1;
    return SKIN__BILI_EPS_PEAK * exp(-4.0 * log(2.0) * x * x);
}

static int load(skin__data *d, rig_error *err)
{
    memset(d, 0, sizeof *d);
    uint64_t h = SKIN__FNV_INIT;
    int rc;
    /* Haemoglobin. */
    double *hb[3] = { d->hb_lambda, d->hb_oxy, d->hb_deoxy };
    if ((rc = read_csv("hemoglobin_prahl.csv", 3, SKIN__HB_MAX_ROWS, hb, &d->nhb, &h, err)) < 0) return rc;
    if ((rc = check_grid("hemoglobin_prahl.csv", d->hb_lambda, d->nhb, 380, 780, 2, err)) < 0) return rc;
    for (int k = 0; k < SKIN_NLAMBDA; k++) {
        double l = skin__lambda(k);
        d->oxy[k] = blood_from_eps(1.0, interp(d->hb_lambda, d->hb_oxy, d->nhb, l), 0.0);
        d->deoxy[k] = blood_from_eps(0.0, 0.0, interp(d->hb_lambda, d->hb_deoxy, d->nhb, l));
    }
    /* Colour tables. */
    enum { CMF_MAX = 600, D65_MAX = 200 };
    static double cl[CMF_MAX], cx[CMF_MAX], cy[CMF_MAX], cz[CMF_MAX], dl[D65_MAX], dv[D65_MAX];
    double *cmf[4] = { cl, cx, cy, cz }, *d65[2] = { dl, dv };
    int ncmf = 0, nd65 = 0;
    if ((rc = read_csv("cie1931_2deg_xyz_cmf_1nm.csv", 4, CMF_MAX, cmf, &ncmf, &h, err)) < 0) return rc;
    if ((rc = check_grid("cie1931_2deg_xyz_cmf_1nm.csv", cl, ncmf, 380, 780, 1, err)) < 0) return rc;
    if ((rc = read_csv("cie_d65_relative_spd.csv", 2, D65_MAX, d65, &nd65, &h, err)) < 0) return rc;
    if ((rc = check_grid("cie_d65_relative_spd.csv", dl, nd65, 380, 780, 5, err)) < 0) return rc;
    /* 1 nm sums over 380-780; D65 linear between its 5 nm rows. */
    double norm = 0;
    for (int i = 0; i <= 400; i++) {
        double l = 380 + i, e = interp(dl, dv, nd65, l);
        double c[3] = { interp(cl, cx, ncmf, l), interp(cl, cy, ncmf, l), interp(cl, cz, ncmf, l) };
        for (int j = 0; j < 3; j++) d->w1nm[j][i] = e * c[j];
        norm += e * c[1];
    }
    if (!(norm > 0)) return rig_error_set(err, RIG_EFORMAT, "colour tables: zero luminance of white");
    for (int j = 0; j < 3; j++) {
        d->white[j] = 0;
        for (int i = 0; i <= 400; i++) {
            d->w1nm[j][i] /= norm;
            d->white[j] += d->w1nm[j][i];
        }
        /* A 5 nm sample k contributes with the hat function around it. */
        for (int k = 0; k < SKIN_NLAMBDA; k++) {
            double s = 0;
            for (int i = -4; i <= 4; i++) {
                int li = 5 * k + i;
                if (li < 0 || li > 400) continue;
                s += (1.0 - fabs((double)i) / 5.0) * d->w1nm[j][li];
            }
            d->w5nm[j][k] = s;
        }
    }
    d->checksum = h;
    /* Bilirubin: computed, not read (see skin__bili_eps). */
    {
        double c[] = { SKIN__BILI_PEAK_NM, SKIN__BILI_EPS_PEAK, SKIN__BILI_FWHM_CM1 };
        d->bili_checksum = skin__fnv1a(SKIN__FNV_INIT, c, sizeof c);
        for (int k = 0; k < SKIN_NLAMBDA; k++) d->bili[k] = skin__bili_eps(skin__lambda(k));
    }
    return 0;
}

static pthread_mutex_t data_lock = PTHREAD_MUTEX_INITIALIZER;
static skin__data the_data;
static int data_loaded;

const skin__data *skin__data_get(rig_error *err)
{
    pthread_mutex_lock(&data_lock);
    if (!data_loaded) {
        static skin__data tmp;
        if (load(&tmp, err) == 0) {
            the_data = tmp;
            data_loaded = 1;
        }
    }
    int ok = data_loaded;
    pthread_mutex_unlock(&data_lock);
    return ok ? &the_data : NULL;
}

/* ---- chromophores (SKIN_MODEL.md sections 1-3) ---- */

double skin_mua_eumelanin(double l) { return 6.6e10 * pow(l, -3.33); }
double skin_mua_pheomelanin(double l) { return 2.9e14 * pow(l, -4.75); }
double skin_mua_baseline(double l) { return 0.0244 + 8.53 * exp(-(l - 154.0) / 66.2); }
double skin_musp_epidermis(double l) { return 14.74 * pow(l, -0.22) + 2.2e11 * pow(l, -4.0); }

int skin_mua_blood(double l, double *mua, rig_error *err)
{
    *mua = NAN;
    const skin__data *d = skin__data_get(err);
    if (!d) return err ? err->code : RIG_EIO;
    if (!(l >= d->hb_lambda[0] && l <= d->hb_lambda[d->nhb - 1]))
        return rig_error_set(err, RIG_ERANGE, "wavelength %g nm outside the haemoglobin table (%g-%g)",
                             l, d->hb_lambda[0], d->hb_lambda[d->nhb - 1]);
    *mua = blood_from_eps(SKIN_GAMMA, interp(d->hb_lambda, d->hb_oxy, d->nhb, l),
                          interp(d->hb_lambda, d->hb_deoxy, d->nhb, l));
    return 0;
}

/* Decadic molar extinction (cm^-1/M) to mm^-1 at 1 µmol/L. */
static double bili_from_eps(double eps) { return log(10.0) * eps * 1e-6 / 10.0; }

int skin_mua_bilirubin(double l, double *mua, rig_error *err)
{
    *mua = NAN;
    const skin__data *d = skin__data_get(err);
    if (!d) return err ? err->code : RIG_EIO;
    if (!(l >= 380 && l <= 780))
        return rig_error_set(err, RIG_ERANGE, "wavelength %g nm outside 380-780 nm", l);
    *mua = bili_from_eps(skin__bili_eps(l));
    return 0;
}

int skin__model_check(const skin__data *d, const skin_model *m, rig_error *err)
{
    (void)d; /* the band is computed, so there is no table to be missing */
    if (!(m->bili_epi_um >= 0 && m->bili_epi_um <= SKIN_BILI_MAX_UM))
        return rig_error_set(err, RIG_ERANGE, "set %s: bili_epi_um = %g outside [0, %g]", m->name, m->bili_epi_um,
                             SKIN_BILI_MAX_UM);
    if (!(m->bili_derm_um >= 0 && m->bili_derm_um <= SKIN_BILI_MAX_UM))
        return rig_error_set(err, RIG_ERANGE, "set %s: bili_derm_um = %g outside [0, %g]", m->name,
                             m->bili_derm_um, SKIN_BILI_MAX_UM);
    return 0;
}

/* ---- the optical sets (docs/SKIN.md, "Parameter sets") ---- */

/* Donner & Jensen 2006 as SKIN_MODEL.md states it: epidermis
 * 14.74·λ^-0.22 + 2.2e11·λ^-4 mm^-1, written at 500 nm (14.74·500^-0.22 =
 * 3.75599, 2.2e11·500^-4 = 3.52), dermis half of it. */
static const skin_model MODEL_DJ2006 = {
    .name = "dj2006", .betam = SKIN_BETAM_DEFAULT, .che_per_chd = SKIN_CHE_PER_CHD,
    .gamma = SKIN_GAMMA,
    .epi_mie = 3.755987018393602, .epi_bmie = 0.22, .epi_ray = 3.52,
    .derm_mie = 0.5 * 3.755987018393602, .derm_bmie = 0.22, .derm_ray = 0.5 * 3.52,
};

/* The default set: Jacques 2013's average reduced scattering of skin,
 * 46.0 cm^-1 = 4.60 mm^-1 at 500 nm falling as λ^-1.421 (PMB 58 R37,
 * Table 2), in both layers; everything else as dj2006. Against the NIST
 * forearm set this one change takes the ΔE2000 fit from a median 3.8 to
 * 1.2 (SKIN.md, "Parameter sets"); βm, Che and γ were left at dj2006's
 * values on purpose, so nothing here is tuned to that set. */
static const skin_model MODEL_BLUSH2026 = {
    .name = SKIN_MODEL_DEFAULT, .betam = SKIN_BETAM_DEFAULT, .che_per_chd = SKIN_CHE_PER_CHD,
    .gamma = SKIN_GAMMA,
    .epi_mie = 4.60, .epi_bmie = 1.421, .epi_ray = 0.0,
    .derm_mie = 4.60, .derm_bmie = 1.421, .derm_ray = 0.0,
};

/* blush2026 with bilirubin (the band above, SKIN.md), the
 * amounts and βm tuned on half A of the NIST subjects only (`bench skin
 * --holdout`, SKIN.md "Held-out validation"), so half B stays a fair test. */
#define BLUSH2026B_BETAM 0.41
#define BLUSH2026B_BILI_EPI 0.0
#define BLUSH2026B_BILI_DERM 23.6
static const skin_model MODEL_BLUSH2026B = {
    .name = "blush2026b", .betam = BLUSH2026B_BETAM, .che_per_chd = SKIN_CHE_PER_CHD,
    .gamma = SKIN_GAMMA,
    .epi_mie = 4.60, .epi_bmie = 1.421, .epi_ray = 0.0,
    .derm_mie = 4.60, .derm_bmie = 1.421, .derm_ray = 0.0,
    .bili_epi_um = BLUSH2026B_BILI_EPI, .bili_derm_um = BLUSH2026B_BILI_DERM,
};

const skin_model *skin_model_default(void) { return &MODEL_BLUSH2026; }

const skin_model *skin_model_find(const char *name)
{
    if (!name) return NULL;
    if (!strcmp(name, MODEL_BLUSH2026.name)) return &MODEL_BLUSH2026;
    if (!strcmp(name, MODEL_DJ2006.name)) return &MODEL_DJ2006;
    if (!strcmp(name, MODEL_BLUSH2026B.name)) return &MODEL_BLUSH2026B;
    return NULL;
}

void skin_model_musp(const skin_model *m, double l, double *epi, double *derm)
{
    double x = l / 500.0, ray = pow(x, -4.0);
    *epi = m->epi_mie * pow(x, -m->epi_bmie) + m->epi_ray * ray;
    *derm = m->derm_mie * pow(x, -m->derm_bmie) + m->derm_ray * ray;
}

const skin_model *skin__model_of(const skin_params *p)
{
    return p && p->model ? p->model : &MODEL_BLUSH2026;
}

void skin_params_model(skin_params *p, const skin_model *m, double cm, double chd)
{
    if (!m) m = &MODEL_BLUSH2026;
    p->cm = cm;
    p->chd = chd;
    p->betam = m->betam;
    p->che = m->che_per_chd * chd;
    p->model = m;
}

void skin_params_default(skin_params *p, double cm, double chd)
{
    skin_params_model(p, NULL, cm, chd);
}

static int check_one(const char *name, double v, double hi, rig_error *err)
{
    if (!(v >= 0.0 && v <= hi)) /* false for NaN too */
        return rig_error_set(err, RIG_ERANGE, "skin parameter %s = %g outside [0, %g]", name, v, hi);
    return 0;
}

int skin_params_check(const skin_params *p, rig_error *err)
{
    if (!p) return rig_error_set(err, RIG_EINVAL, "skin parameters: NULL");
    int rc;
    if ((rc = check_one("cm", p->cm, SKIN_CM_MAX, err)) < 0) return rc;
    if ((rc = check_one("chd", p->chd, SKIN_CHD_MAX, err)) < 0) return rc;
    if ((rc = check_one("betam", p->betam, 1.0, err)) < 0) return rc;
    if ((rc = check_one("che", p->che, SKIN_CHE_MAX, err)) < 0) return rc;
    return 0;
}

/* bili: bilirubin's mm^-1 at 1 µmol/L at l (only read when the set has
 * bilirubin, so 0 serves sets without it). */
static void optics(const skin_params *p, double l, double oxy, double deoxy, double bili, skin_optics *o)
{
    const skin_model *m = skin__model_of(p);
    double blood = m->gamma * oxy + (1.0 - m->gamma) * deoxy;
    double base = skin_mua_baseline(l);
    double mel = p->betam * skin_mua_eumelanin(l) + (1.0 - p->betam) * skin_mua_pheomelanin(l);
    o->mua_epi = p->cm * mel + p->che * blood + (1.0 - p->cm - p->che) * base;
    o->mua_derm = p->chd * blood + (1.0 - p->chd) * base;
    /* Dissolved in the tissue water: adds to the layer, displacing nothing
     * (µmol/L is a volume fraction of ~1e-6). Skipped at 0 so the sets
     * without it compute exactly what they did before it existed. */
    if (m->bili_epi_um > 0) o->mua_epi += m->bili_epi_um * bili;
    if (m->bili_derm_um > 0) o->mua_derm += m->bili_derm_um * bili;
    skin_model_musp(m, l, &o->musp_epi, &o->musp_derm);
}

void skin__optics_k(const skin__data *d, const skin_params *p, int k, skin_optics *o)
{
    optics(p, skin__lambda(k), d->oxy[k], d->deoxy[k], bili_from_eps(d->bili[k]), o);
}

int skin_optics_at(const skin_params *p, double l, skin_optics *out, rig_error *err)
{
    memset(out, 0, sizeof *out);
    int rc = skin_params_check(p, err);
    if (rc < 0) return rc;
    const skin__data *d = skin__data_get(err);
    if (!d) return err ? err->code : RIG_EIO;
    if (!(l >= d->hb_lambda[0] && l <= d->hb_lambda[d->nhb - 1]))
        return rig_error_set(err, RIG_ERANGE, "wavelength %g nm outside the haemoglobin table (%g-%g)",
                             l, d->hb_lambda[0], d->hb_lambda[d->nhb - 1]);
    const skin_model *m = skin__model_of(p);
    if ((rc = skin__model_check(d, m, err)) < 0) return rc;
    double bili = bili_from_eps(skin__bili_eps(l));
    optics(p, l, blood_from_eps(1.0, interp(d->hb_lambda, d->hb_oxy, d->nhb, l), 0.0),
           blood_from_eps(0.0, 0.0, interp(d->hb_lambda, d->hb_deoxy, d->nhb, l)), bili, out);
    return 0;
}
