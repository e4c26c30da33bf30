/* test_fit_voxel -- the voxel path (shdda/fit.h): shipped VCCTL grains
 * voxelised by our own rasteriser (inside: |p| < r(direction), r from the
 * anm expansion), surfaces by marching tetrahedra, fits; accuracy against
 * the true grain; the hard cases (noise, speck, void, touching grains,
 * grain cut by the border, empty image); TIFF / raw / HDF5 readers. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include "check.h"
#include "shdda.h"
#include "shdda/fit.h"

static const char *grains[] = {
    SAMPLE_OTTAWA("20001"), SAMPLE_OTTAWA("20002"), SAMPLE_OTTAWA("20013"),
    SAMPLE_OTTAWA("20039"), SAMPLE_OTTAWA("20066"), SAMPLE_OTTAWA("20072"),
    SAMPLE_OTTAWA("20076"), SAMPLE_OTTAWA("20088"), SAMPLE_AZ};
#define NGRAINS 9

static sh_shape *load(const char *path, int L)
{
    sh_anm *a = NULL;
    sh_shape *s = NULL;
    sh_status st;
    if (sh_anm_read(path, L, &a, &st) || sh_anm_to_shape(a, &s, &st) ||
        sh_shape_prepare(s, &st)) {
        fprintf(stderr, "load %s: %s\n", path, st.msg);
        sh_anm_free(a);
        sh_shape_free(s);
        return NULL;
    }
    sh_anm_free(a);
    return s;
}

/* true radius along direction v (anm shapes: x = r u about the origin) */
static double r_true(const sh_shape *s, const double v[3], sh_eval_ws *ws)
{
    double th = acos(fmax(-1, fmin(1, v[2] / sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]))));
    double ph = atan2(v[1], v[0]);
    sh_surf_point sp;
    sh_shape_eval(s, 0, th, ph, 0, &sp, ws);
    return sqrt(sp.x[0] * sp.x[0] + sp.x[1] * sp.x[1] + sp.x[2] * sp.x[2]);
}

/* Rasterise shape s (translated by off) into v (binary 0/1, voxel centres
 * origin + i h). */
static void rasterise(sh_volume *v, const sh_shape *s, const double off[3],
                      float value)
{
    sh_eval_ws *ws = sh_eval_ws_alloc(s->N);
    double rmin = 1e300, rmax = 0;
    /* bounds of r over a fine grid, padded */
    for (int i = 0; i < 64; i++)
        for (int j = 0; j < 128; j++) {
            sh_surf_point sp;
            sh_shape_eval(s, 0, (i + 0.5) * M_PI / 64, j * M_PI / 64, 0, &sp, ws);
            double r = sqrt(sp.x[0] * sp.x[0] + sp.x[1] * sp.x[1] + sp.x[2] * sp.x[2]);
            rmin = fmin(rmin, r);
            rmax = fmax(rmax, r);
        }
    rmin *= 0.9;
    rmax *= 1.1;
    for (int k = 0; k < v->nz; k++)
        for (int j = 0; j < v->ny; j++)
            for (int i = 0; i < v->nx; i++) {
                double p[3] = {v->origin[0] + i * v->spacing[0] - off[0],
                               v->origin[1] + j * v->spacing[1] - off[1],
                               v->origin[2] + k * v->spacing[2] - off[2]};
                double rho = sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
                int in = rho < rmin ? 1 : rho > rmax ? 0 : rho < r_true(s, p, ws);
                if (in)
                    v->val[((size_t)k * v->ny + j) * v->nx + i] = value;
            }
    sh_eval_ws_free(ws);
}

/* Image of grain s at n voxels across its largest extent (2 r_max),
 * margin 3 voxels. */
static sh_volume *voxelise(const sh_shape *s, int n, double *h)
{
    double ext = 2 * s->mass.r_max * 1.02;
    *h = ext / n;
    int dim = n + 6;
    sh_volume *v = sh_volume_alloc(dim, dim, dim);
    for (int e = 0; e < 3; e++) {
        v->spacing[e] = *h;
        v->origin[e] = -0.5 * (dim - 1) * *h;
    }
    double off[3] = {0, 0, 0};
    rasterise(v, s, off, 1);
    return v;
}

/* RMS and max radial error of fitted shape f against the true grain s,
 * over Fibonacci directions of f's own parameterisation; a conservative
 * stand-in for the surface distance (radial >= normal distance). */
static void true_error(const sh_shape *f, const sh_shape *s, double *rms, double *mx)
{
    sh_eval_ws *wf = sh_eval_ws_alloc(f->N), *ws = sh_eval_ws_alloc(s->N);
    const int n = 4000;
    double ss = 0, m = 0;
    for (int i = 0; i < n; i++) {
        double z = 1 - (2.0 * i + 1) / n, ph = M_PI * (3 - sqrt(5.0)) * i;
        sh_surf_point sp;
        sh_shape_eval(f, 0, acos(z), fmod(ph, 2 * M_PI), 0, &sp, wf);
        double rho = sqrt(sp.x[0] * sp.x[0] + sp.x[1] * sp.x[1] + sp.x[2] * sp.x[2]);
        double e = rho - r_true(s, sp.x, ws);
        ss += e * e;
        m = fmax(m, fabs(e));
    }
    *rms = sqrt(ss / n);
    *mx = m;
    sh_eval_ws_free(wf);
    sh_eval_ws_free(ws);
}

static int fit_image(const sh_volume *v, const sh_voxel_opts *vo, sh_shape ***out,
                     sh_fit_diag **dg, int *n, sh_voxel_report *rep, sh_status *st)
{
    sh_mesh **m = NULL;
    sh_fit_diag *d = NULL;
    int rc = sh_voxel_surfaces(v, vo, &m, &d, n, rep, st);
    if (rc)
        return rc;
    /* the fit's own surface-distance diagnostics are not checked here (the
     * accuracy is measured against the true grain): a coarse grid for them;
     * 1600 rays (6 x the 256 unknowns) instead of 4225: the sampling error
     * of the fit stays far below the 0.5 voxel of the marching surface */
    sh_fit_opts fo;
    sh_fit_opts_default(&fo);
    fo.diag_grid = 16;
    fo.nsamples = 1600;
    *out = calloc(*n, sizeof **out);
    for (int i = 0; i < *n; i++) {
        if (!rc)
            rc = sh_fit_mesh(m[i], &fo, &(*out)[i], &d[i], st);
        sh_mesh_free(m[i]);
    }
    free(m);
    *dg = d;
    return rc;
}

static void free_shapes(sh_shape **s, int n)
{
    for (int i = 0; i < n; i++)
        sh_shape_free(s[i]);
    free(s);
}

/* Grains (radial degree 14) at 30 voxels across, and 20001 at 60: RMS
 * radial error <= 0.5 voxel, volume within 1 % at 60.  The smoothing
 * (sigma 1 voxel) moves the 0.5 level inward by about sigma^2 H (H the mean
 * curvature, ~2/R): 0.03-0.07 voxel, a volume error of ~3 x 0.05/R = 0.5 %
 * at R = 30 voxels (-1.2 % measured for 20001 at 60 without it), which the
 * iso-level correction removes: the 1 % check fails if it does not act.
 * At 30 voxels: the grains with the largest RMS (20001, 20072), the largest
 * volume error (20013) and the AZ aggregate.  Every grain at 30, 60 and 120
 * voxels: bench_fit (time under ASan). */
static void test_voxel_accuracy(void)
{
    const int res[2] = {30, 60};
    for (int g = 0; g < NGRAINS; g++) {
        if (g != 0 && g != 2 && g != 5 && g != 8)
            continue;
        sh_shape *s = load(grains[g], 14);
        if (!s)
            continue;
        for (int r = 0; r < 2; r++) {
            if (r == 1 && g != 0)
                continue; /* 60 voxels: grain 20001 */
            double h;
            sh_volume *v = voxelise(s, res[r], &h);
            sh_shape **f = NULL;
            sh_fit_diag *d = NULL;
            int n = 0;
            sh_voxel_report rep;
            sh_status st;
            int rc = fit_image(v, NULL, &f, &d, &n, &rep, &st);
            CHECK(rc == SH_OK && n == 1, "%s at %d: %s (n %d)", grains[g], res[r], st.msg, n);
            if (rc == SH_OK && n == 1) {
                double rms, mx;
                true_error(f[0], s, &rms, &mx);
                double ve = f[0]->mass.volume / s->mass.volume - 1;
                printf("# %s %3d voxels: RMS %.3f voxel, max %.3f voxel, volume %+.3f %%\n",
                       grains[g], res[r], rms / h, mx / h, 100 * ve);
                CHECK(rms <= 0.5 * h, "%s at %d: RMS %.3f voxel", grains[g], res[r], rms / h);
                if (res[r] == 60)
                    CHECK(fabs(ve) <= 0.01, "%s at 60: volume error %.3g", grains[g], ve);
                CHECK(d[0].touches_border == 0 && d[0].specks == 0 && d[0].voids == 0 &&
                      d[0].split_from == 0, "%s: spurious clean-up", grains[g]);
                CHECK(d[0].mesh.holes_filled == 0 && d[0].mesh.nonmanifold_edges == 0,
                      "marching surface not closed");
            }
            free_shapes(f, n);
            free(d);
            sh_volume_free(v);
        }
        sh_shape_free(s);
    }
}

/* Hard cases on one grain at 30 voxels. */
static void test_hard_cases(void)
{
    sh_shape *s = load(grains[0], 14);
    if (!s)
        return;
    double h;
    sh_status st;
    sh_voxel_report rep;
    sh_shape **f;
    sh_fit_diag *d;
    int n;
    /* reference fit */
    sh_volume *v0 = voxelise(s, 30, &h);
    fit_image(v0, NULL, &f, &d, &n, &rep, &st);
    double V0 = n ? f[0]->mass.volume : 0;
    free_shapes(f, n);
    free(d);
    size_t N = (size_t)v0->nx * v0->ny * v0->nz;

    /* noise: 1 % of voxels flipped -> specks dropped, pinholes filled, the
     * volume stays within 1 % */
    {
        sh_volume *v = sh_volume_alloc(v0->nx, v0->ny, v0->nz);
        memcpy(v->spacing, v0->spacing, sizeof v->spacing);
        memcpy(v->origin, v0->origin, sizeof v->origin);
        unsigned long long x = 12345;
        for (size_t i = 0; i < N; i++) {
            x = x * 6364136223846793005ull + 1442695040888963407ull;
            int flip = (x >> 33) % 100 == 0;
            v->val[i] = flip ? 1 - v0->val[i] : v0->val[i];
        }
        int rc = fit_image(v, NULL, &f, &d, &n, &rep, &st);
        CHECK(rc == SH_OK && n == 1, "noise: %s", st.msg);
        if (n == 1) {
            CHECK(d[0].specks > 10, "noise: specks %d", d[0].specks);
            CHECK(d[0].voids >= 3, "noise: voids %d", d[0].voids);
            CHECK(fabs(f[0]->mass.volume / V0 - 1) < 0.01, "noise: volume %g vs %g",
                  f[0]->mass.volume, V0);
        }
        free_shapes(f, n);
        free(d);
        sh_volume_free(v);
    }
    /* a detached speck and an internal void */
    {
        sh_volume *v = sh_volume_alloc(v0->nx, v0->ny, v0->nz);
        memcpy(v->spacing, v0->spacing, sizeof v->spacing);
        memcpy(v->origin, v0->origin, sizeof v->origin);
        memcpy(v->val, v0->val, N * sizeof *v->val);
        int c = v->nx / 2;
        for (int k = -1; k <= 1; k++)
            for (int j = -1; j <= 1; j++)
                for (int i = -1; i <= 1; i++)
                    v->val[((size_t)(c + k) * v->ny + c + j) * v->nx + c + i] = 0; /* void */
        v->val[1 * v->nx * v->ny + v->nx + 1] = 1;                                  /* speck */
        v->val[1 * v->nx * v->ny + v->nx + 2] = 1;
        int rc = fit_image(v, NULL, &f, &d, &n, &rep, &st);
        CHECK(rc == SH_OK && n == 1, "speck/void: %s", st.msg);
        if (n == 1) {
            CHECK(d[0].specks == 1 && d[0].speck_voxels == 2, "specks %d (%lld voxels)",
                  d[0].specks, d[0].speck_voxels);
            CHECK(d[0].voids == 1 && d[0].void_voxels == 27, "voids %d (%lld voxels)",
                  d[0].voids, d[0].void_voxels);
            CHECK(fabs(f[0]->mass.volume / V0 - 1) < 1e-6, "void changed the fit");
        }
        free_shapes(f, n);
        free(d);
        sh_volume_free(v);
    }
    /* two touching grains: --all separates them (watershed) */
    {
        double xl = s->mass.bbox[0], xh = s->mass.bbox[1];
        /* side by side along x, one voxel apart, joined by a 3 x 3 voxel
         * contact bar along the line of their centres */
        double a = 0.5 * (xh - xl) + h;
        int nx = (int)(2 * (xh - xl) / h) + 10, ny = 36, nz = 36;
        sh_volume *v = sh_volume_alloc(nx, ny, nz);
        for (int e = 0; e < 3; e++)
            v->spacing[e] = h;
        v->origin[0] = -0.5 * (nx - 1) * h;
        v->origin[1] = v->origin[2] = -0.5 * (ny - 1) * h;
        double o1[3] = {-a - 0.5 * (xl + xh), 0, 0}, o2[3] = {a - 0.5 * (xl + xh), 0, 0};
        rasterise(v, s, o1, 1);
        rasterise(v, s, o2, 1);
        for (int k = ny / 2 - 1; k <= ny / 2 + 1; k++)
            for (int j = ny / 2 - 1; j <= ny / 2 + 1; j++)
                for (int i = 0; i < nx; i++) {
                    double x = v->origin[0] + i * h;
                    if (x > o1[0] && x < o2[0])
                        v->val[((size_t)k * ny + j) * nx + i] = 1;
                }
        sh_voxel_opts vo;
        sh_voxel_opts_default(&vo);
        vo.all = 1;
        int rc = fit_image(v, &vo, &f, &d, &n, &rep, &st);
        CHECK(rc == SH_OK, "touching: %s", st.msg);
        CHECK(rep.components == 1, "touching: %d components (should touch)", rep.components);
        CHECK(n == 2 && rep.splits == 1, "touching: %d grains, %d splits", n, rep.splits);
        for (int i = 0; i < n && n == 2; i++) {
            CHECK(d[i].split_from == 2, "split_from %d", d[i].split_from);
            /* each part within 5 % of one grain's volume (the cut runs
             * through the contact) */
            CHECK(fabs(f[i]->mass.volume / V0 - 1) < 0.05, "part %d volume %g vs %g", i,
                  f[i]->mass.volume, V0);
        }
        free_shapes(f, n);
        free(d);
        /* without splitting: one non-star, or badly fitted, body; reported */
        vo.split = 0;
        rc = fit_image(v, &vo, &f, &d, &n, &rep, &st);
        CHECK(rep.splits == 0 && (rc != SH_OK || n == 1), "no split");
        free_shapes(f, n);
        free(d);
        sh_volume_free(v);
    }
    /* grain partly outside the image: closed along the border, reported */
    {
        int cut = v0->nx / 3;
        sh_volume *v = sh_volume_alloc(v0->nx - cut, v0->ny, v0->nz);
        memcpy(v->spacing, v0->spacing, sizeof v->spacing);
        memcpy(v->origin, v0->origin, sizeof v->origin);
        v->origin[0] += cut * h;
        for (int k = 0; k < v->nz; k++)
            for (int j = 0; j < v->ny; j++)
                for (int i = 0; i < v->nx; i++)
                    v->val[((size_t)k * v->ny + j) * v->nx + i] =
                        v0->val[((size_t)k * v0->ny + j) * v0->nx + i + cut];
        int rc = fit_image(v, NULL, &f, &d, &n, &rep, &st);
        CHECK(rc == SH_OK && n == 1, "border: %s", st.msg);
        if (n == 1) {
            CHECK(d[0].touches_border == 1, "border not reported");
            CHECK(f[0]->mass.volume < 0.95 * V0, "cut grain volume %g vs %g",
                  f[0]->mass.volume, V0);
            CHECK(d[0].mesh.holes_filled == 0, "surface not closed at the border");
        }
        free_shapes(f, n);
        free(d);
        sh_volume_free(v);
    }
    /* empty image: clear error naming the value range */
    {
        sh_volume *v = sh_volume_alloc(10, 10, 10);
        sh_mesh **m = NULL;
        int rc = sh_voxel_surfaces(v, NULL, &m, &d, &n, &rep, &st);
        CHECK(rc == SH_EINVAL, "empty image rc %d", rc);
        CHECK(strstr(st.msg, "empty image") != NULL, "%s", st.msg);
        sh_volume_free(v);
    }
    sh_volume_free(v0);
    sh_shape_free(s);
}

/* nx x ny x nz image (spacing h, centred on the origin) of grains A and B
 * translated by oA and oB */
static sh_volume *two_grains(const sh_shape *A, const double oA[3],
                             const sh_shape *B, const double oB[3], int nx,
                             int ny, int nz, double h)
{
    sh_volume *v = sh_volume_alloc(nx, ny, nz);
    for (int e = 0; e < 3; e++)
        v->spacing[e] = h;
    v->origin[0] = -0.5 * (nx - 1) * h;
    v->origin[1] = v->origin[2] = -0.5 * (ny - 1) * h;
    rasterise(v, A, oA, 1);
    rasterise(v, B, oB, 1);
    return v;
}

/* Two different real grains pressed into natural contact (no contact bar):
 * grain B is moved towards grain A in half-voxel steps until the raster
 * has one component; --all must split it back into the two grains. */
static void test_touching_real(void)
{
    sh_shape *A = load(grains[0], 10), *B = load(grains[4], 10);
    if (!A || !B) {
        sh_shape_free(A);
        sh_shape_free(B);
        return;
    }
    double ext = 0;
    for (int e = 0; e < 3; e++) {
        ext = fmax(ext, A->mass.bbox[2 * e + 1] - A->mass.bbox[2 * e]);
        ext = fmax(ext, B->mass.bbox[2 * e + 1] - B->mass.bbox[2 * e]);
    }
    const double h = ext / 28;
    const int nx = (int)(2 * ext / h) + 12, ny = (int)(ext / h) + 8, nz = ny;
    sh_volume *v = NULL;
    sh_shape **f = NULL;
    sh_fit_diag *d = NULL;
    int n = 0, rc = SH_OK, joined = 0;
    sh_voxel_report rep;
    sh_status st;
    sh_voxel_opts vo;
    sh_voxel_opts_default(&vo);
    vo.all = 1;
    double oA[3] = {-A->mass.bbox[1], 0, 0}, oB[3] = {0, 0, 0};
    for (double gap = 1.0; gap > -4.0 && !joined; gap -= 0.5) {
        sh_volume_free(v);
        oB[0] = -B->mass.bbox[0] + gap * h;
        v = two_grains(A, oA, B, oB, nx, ny, nz, h);
        vo.split = 0;
        rc = fit_image(v, &vo, &f, &d, &n, &rep, &st);
        joined = rep.components == 1;
        free_shapes(f, n);
        free(d);
        f = NULL;
        d = NULL;
        n = 0;
    }
    CHECK(joined, "the two grains never touched");
    /* just touching, then pressed 1.5 voxels further (a wider neck) */
    for (int press = 0; press < 2 && joined; press++) {
        if (press) {
            oB[0] -= 1.5 * h;
            sh_volume_free(v);
            v = two_grains(A, oA, B, oB, nx, ny, nz, h);
        }
        vo.split = 1;
        rc = fit_image(v, &vo, &f, &d, &n, &rep, &st);
        CHECK(rc == SH_OK && n == 2 && rep.splits == 1, "natural contact (press %d): %d "
              "grains, %d splits: %s", press, n, rep.splits, st.msg);
        for (int i = 0; i < n && n == 2; i++) {
            /* match each part to its grain by the side of the contact */
            const sh_shape *t = f[i]->mass.centroid[0] < 0 ? A : B;
            const double *o = t == A ? oA : oB;
            double dc = 0;
            for (int e = 0; e < 3; e++) {
                double q = f[i]->mass.centroid[e] - (t->mass.centroid[e] + o[e]);
                dc += q * q;
            }
            /* the watershed cut runs through the contact neck, a few voxels
             * wide at 28 voxels across: the parts keep their grain's volume
             * within 3 % and centroid within 1 voxel (the overlap lens of
             * the pressed pair holds ~ 1 % of a grain) */
            printf("# natural contact (pressed %.1f voxel) part %d: volume %+.2f %%, "
                   "centroid off %.2f voxel\n", 1.5 * press, i,
                   100 * (f[i]->mass.volume / t->mass.volume - 1), sqrt(dc) / h);
            CHECK(fabs(f[i]->mass.volume / t->mass.volume - 1) < 0.03,
                  "part %d volume %g vs %g", i, f[i]->mass.volume, t->mass.volume);
            CHECK(sqrt(dc) < h, "part %d centroid off by %g voxels", i, sqrt(dc) / h);
        }
        free_shapes(f, n);
        free(d);
        f = NULL;
        d = NULL;
        n = 0;
    }
    sh_volume_free(v);
    sh_shape_free(A);
    sh_shape_free(B);
}

/* grey image: a smooth ramp across the boundary gives sub-voxel surfaces
 * without smoothing; same volume as the binary path within 1 %. */
static void test_grey_and_readers(void)
{
    sh_shape *s = load(grains[2], 10);
    if (!s)
        return;
    double h;
    sh_volume *v = voxelise(s, 30, &h);
    /* grey: blur the binary image into 0..200 */
    sh_volume *g = sh_volume_alloc(v->nx, v->ny, v->nz);
    memcpy(g->spacing, v->spacing, sizeof g->spacing);
    memcpy(g->origin, v->origin, sizeof g->origin);
    size_t N = (size_t)v->nx * v->ny * v->nz;
    for (size_t i = 0; i < N; i++)
        g->val[i] = 10;         /* background level, also on the frame */
    for (int k = 1; k + 1 < v->nz; k++)
        for (int j = 1; j + 1 < v->ny; j++)
            for (int i = 1; i + 1 < v->nx; i++) {
                double acc = 0;
                for (int c = -1; c <= 1; c++)
                    for (int b = -1; b <= 1; b++)
                        for (int a = -1; a <= 1; a++)
                            acc += v->val[((size_t)(k + c) * v->ny + j + b) * v->nx + i + a];
                g->val[((size_t)k * v->ny + j) * v->nx + i] = (float)(10 + 190 * acc / 27);
            }
    sh_shape **f;
    sh_fit_diag *d;
    int n;
    sh_voxel_report rep;
    sh_status st;
    sh_voxel_opts vo;
    sh_voxel_opts_default(&vo);
    vo.threshold = 105;
    int rc = fit_image(g, &vo, &f, &d, &n, &rep, &st);
    CHECK(rc == SH_OK && n == 1 && rep.binary == 0, "grey: %s", st.msg);
    if (n == 1) {
        double rms, mx;
        true_error(f[0], s, &rms, &mx);
        CHECK(rms < 0.5 * h, "grey RMS %.3f voxel", rms / h);
        /* The 3x3x3 box blur that made the grey image moves its 50 % level
         * inward by ~ sigma^2 H (sigma^2 = 2/3 voxel^2; about -3.6 % in
         * volume at r_eq = 9 voxels).  The blur preserves the image's sum,
         * so the partial-volume level (default) recovers the binary
         * image's voxel-count volume; what remains is the rasterisation's
         * own volume error at 30 voxels across (|.| <= 0.8 % on the shipped
         * grains, test_voxel_accuracy), so 1 % here. */
        double e1 = f[0]->mass.volume / s->mass.volume - 1;
        CHECK(fabs(e1) < 0.01, "grey volume %+.3f %%", 100 * e1);
        CHECK(fabs(rep.bg_level - 10) < 1e-9 && fabs(rep.fg_level - 200) < 1e-4,
              "grey levels %g %g", rep.bg_level, rep.fg_level);
        sh_shape **f0;
        sh_fit_diag *d0;
        int n0;
        vo.grey_volume = 0;
        rc = fit_image(g, &vo, &f0, &d0, &n0, &rep, &st);
        CHECK(rc == SH_OK && n0 == 1, "grey (threshold level): %s", st.msg);
        if (rc == SH_OK && n0 == 1) {
            double e0 = f0[0]->mass.volume / s->mass.volume - 1;
            printf("# grey image: volume error %+.3f %% at the threshold "
                   "level, %+.3f %% at the partial-volume level\n", 100 * e0,
                   100 * e1);
            /* the uncorrected level is shrunk: between -2 % and -6 % */
            CHECK(e0 < -0.02 && e0 > -0.06, "threshold-level volume %+.3f %%",
                  100 * e0);
            CHECK(fabs(e1) < 0.5 * fabs(e0), "correction did not help");
        }
        free_shapes(f0, n0);
        free(d0);
        /* the same image with uniform noise of +-20 (sd 11.5, 6 % of the
         * contrast), compared with the clean image's result: the interior
         * level is a mean of ~400 voxels (sd 0.6, 0.3 % of the contrast,
         * so 3 sd ~ 0.9 % in volume), the noise summed over the ~8000
         * neighbourhood voxels adds sd ~ 0.06 sqrt(8000) ~ 5 voxels
         * (0.2 %): the two agree within 1.2 % */
        sh_volume *gn = sh_volume_alloc(g->nx, g->ny, g->nz);
        memcpy(gn->spacing, g->spacing, sizeof g->spacing);
        memcpy(gn->origin, g->origin, sizeof g->origin);
        unsigned long long x = 12345;
        for (size_t i = 0; i < N; i++) {
            x = x * 6364136223846793005ull + 1442695040888963407ull;
            gn->val[i] = g->val[i] + (float)(40.0 * ((double)(x >> 11) / 9007199254740992.0) - 20.0);
        }
        vo.grey_volume = 1;
        rc = fit_image(gn, &vo, &f0, &d0, &n0, &rep, &st);
        sh_volume_free(gn);
        CHECK(rc == SH_OK && n0 == 1, "noisy grey: %s", st.msg);
        if (rc == SH_OK && n0 == 1) {
            double e2 = f0[0]->mass.volume / s->mass.volume - 1;
            printf("# noisy grey image: volume error %+.3f %%, levels %.2f %.2f\n",
                   100 * e2, rep.bg_level, rep.fg_level);
            CHECK(fabs(e2 - e1) < 0.012, "noisy grey volume %+.3f %%", 100 * e2);
        }
        free_shapes(f0, n0);
        free(d0);
    }
    free_shapes(f, n);
    free(d);
    /* TIFF round trip (16-bit) and raw reader give the same image */
    char dir[] = "/tmp/shdda-test-vox-XXXXXX";
    CHECK(mkdtemp(dir) != NULL, "mkdtemp");
    char tif[128], raw[128];
    snprintf(tif, sizeof tif, "%s/g.tif", dir);
    snprintf(raw, sizeof raw, "%s/g.raw", dir);
    CHECK(sh_volume_write_tiff(tif, g, 16, &st) == SH_OK, "%s", st.msg);
    sh_volume *t = NULL;
    CHECK(sh_volume_read_tiff(tif, &t, &st) == SH_OK, "%s", st.msg);
    if (t) {
        CHECK(t->nx == g->nx && t->ny == g->ny && t->nz == g->nz, "tiff dims");
        double e = 0;
        for (size_t i = 0; i < N; i++)
            e = fmax(e, fabs(t->val[i] - roundf(g->val[i])));
        CHECK(e == 0, "tiff values differ by %g", e);
    }
    FILE *fp = fopen(raw, "wb");
    for (size_t i = 0; i < N; i++) {
        unsigned short u = (unsigned short)lroundf(g->val[i]);
        unsigned char b[2] = {u >> 8, u & 255}; /* big-endian */
        fwrite(b, 1, 2, fp);
    }
    fclose(fp);
    sh_volume *r = NULL;
    int dims[3] = {g->nx, g->ny, g->nz};
    CHECK(sh_volume_read_raw(raw, dims, SH_VOX_U16, 1, 0, &r, &st) == SH_OK, "%s", st.msg);
    if (r && t)
        CHECK(memcmp(r->val, t->val, N * sizeof *r->val) == 0, "raw != tiff");
    int bad[3] = {g->nx + 1, g->ny, g->nz};
    sh_volume *x = NULL;
    CHECK(sh_volume_read_raw(raw, bad, SH_VOX_U16, 1, 0, &x, &st) == SH_EFORMAT, "raw size");
    CHECK(strstr(st.msg, "size") != NULL, "%s", st.msg);
    sh_volume_free(r);
    sh_volume_free(t);
    unlink(tif);
    unlink(raw);
    rmdir(dir);
    sh_volume_free(g);
    sh_volume_free(v);
    sh_shape_free(s);
}

int main(void)
{
    sh_init();
    RUN(test_voxel_accuracy);
    RUN(test_hard_cases);
    RUN(test_touching_real);
    RUN(test_grey_and_readers);
    CHECK_EXIT();
}
