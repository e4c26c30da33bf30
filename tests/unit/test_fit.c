/* test_fit -- least-squares and quadrature fits (shdda/fit.h): exact round
 * trips on the shipped VCCTL grains, mesh clean-up, the mesh file paths
 * (native readers and the meshio helper), non-star-shaped and open meshes,
 * point clouds. */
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

static unsigned long long rng = 88172645463325252ull;
static double urand(void)
{
    rng ^= rng << 13;
    rng ^= rng >> 7;
    rng ^= rng << 17;
    return (rng >> 11) * (1.0 / 9007199254740992.0);
}

static double max_abs(const double *a, int n)
{
    double m = 0;
    for (int i = 0; i < n; i++)
        m = fmax(m, fabs(a[i]));
    return m;
}

/* Exact round trip: 1200 random (theta, phi) (4.7 x the 256 unknowns) of a
 * degree-15 grain surface (anm degree 14), fitted at degree 15 by each LSQ
 * method, must give the coefficients back.  The data are exactly
 * representable, so the only error is rounding amplified by cond(A) (~10-30
 * at this oversampling, normal equations cond^2 <~ 1e3): 1e-9 relative
 * leaves 3-4 orders of margin.  (bench_fit times the 4225-sample fits.) */
static void test_round_trip(void)
{
    for (int g = 0; g < NGRAINS; g++) {
        sh_shape *s = load(grains[g], 14);
        CHECK(s != NULL, "load");
        if (!s)
            continue;
        const int n = 1200, N = s->N, nc = s->nc;
        double *th = malloc(n * sizeof *th), *ph = malloc(n * sizeof *ph);
        double *p = malloc(3 * n * sizeof *p), *c = malloc(3 * nc * sizeof *c);
        sh_basis_ws *ws = sh_basis_ws_alloc(N);
        for (int i = 0; i < n; i++) {
            th[i] = acos(2 * urand() - 1);
            ph[i] = 2 * M_PI * urand();
            sh_surf_point sp;
            sh_coef_eval(N, s->coef, th[i], ph[i], 0, &sp, ws);
            memcpy(p + 3 * i, sp.x, sizeof sp.x);
        }
        double scale = max_abs(s->coef, 3 * nc);
        for (int meth = SH_FIT_NORMAL; meth <= SH_FIT_SVD; meth++) {
            if (g > 2 && meth != SH_FIT_NORMAL)
                continue; /* QR/SVD are slow under ASan: three grains */
            sh_status st;
            int rank = 0;
            int rc = sh_fit_lsq(N, n, th, ph, p, NULL, meth, 0, c, &rank, &st);
            CHECK(rc == SH_OK, "%s: %s", grains[g], st.msg);
            double e = 0;
            for (int k = 0; k < 3 * nc; k++)
                e = fmax(e, fabs(c[k] - s->coef[k]));
            CHECK(e / scale <= 1e-9, "%s %s: coefficient error %.3g rel",
                  grains[g], sh_fit_method_name(meth), e / scale);
            CHECK(rank == nc, "rank %d", rank);
        }
        free(th);
        free(ph);
        free(p);
        free(c);
        sh_basis_ws_free(ws);
        sh_shape_free(s);
    }
}

/* Quadrature projection of an exactly band-limited r (the anm radius of
 * degree L on the fit's own grid) reproduces the radial coefficients and
 * sh_anm_to_shape's x, y, z coefficients to rounding (1e-12 relative: the
 * quadrature is exact for degree <= 2K-1 in cos theta and < M in phi). */
static void test_quadrature_exact(void)
{
    const int L = 12;
    sh_anm *a = NULL;
    sh_shape *s = NULL;
    sh_status st;
    CHECK(sh_anm_read(grains[0], L, &a, &st) == SH_OK, "%s", st.msg);
    CHECK(sh_anm_to_shape(a, &s, &st) == SH_OK, "%s", st.msg);
    if (!a || !s)
        return;
    int K, M;
    sh_fit_quad_size(L, &K, &M);
    double *rc = malloc(SH_NCOEF(L) * sizeof *rc), *rfit = malloc(SH_NCOEF(L) * sizeof *rfit);
    double *r = malloc((size_t)K * M * sizeof *r), *x = malloc(K * sizeof *x), *w = malloc(K * sizeof *w);
    double *Y = malloc(SH_NCOEF(L) * sizeof *Y);
    double *coef = malloc(3 * SH_NCOEF(L + 1) * sizeof *coef);
    sh_basis_ws *ws = sh_basis_ws_alloc(L);
    sh_anm_radial_real(a, rc);
    sh_gauss_legendre(K, x, w);
    for (int i = 0; i < K; i++)
        for (int j = 0; j < M; j++) {
            sh_basis_eval(L, acos(x[i]), 2 * M_PI * j / M, Y, NULL, NULL, NULL, NULL, NULL, ws);
            double v = 0;
            for (int k = 0; k < SH_NCOEF(L); k++)
                v += rc[k] * Y[k];
            r[i * M + j] = v;
        }
    double c0[3] = {0, 0, 0};
    CHECK(sh_fit_quad_project(L, K, M, r, c0, coef, rfit, &st) == SH_OK, "%s", st.msg);
    double e = 0, e2 = 0, sc = max_abs(rc, SH_NCOEF(L));
    for (int k = 0; k < SH_NCOEF(L); k++)
        e = fmax(e, fabs(rfit[k] - rc[k]));
    for (int k = 0; k < 3 * SH_NCOEF(L + 1); k++)
        e2 = fmax(e2, fabs(coef[k] - s->coef[k]));
    CHECK(e / sc <= 1e-12, "radial coefficients: %.3g rel", e / sc);
    CHECK(e2 / sc <= 1e-12, "x,y,z coefficients: %.3g rel", e2 / sc);
    free(rc); free(rfit); free(r); free(x); free(w); free(Y); free(coef);
    sh_basis_ws_free(ws);
    sh_anm_free(a);
    sh_shape_free(s);
}

/* Tikhonov: with lambda > 0 the solution is smoother (smaller high-degree
 * energy) and the three methods agree (same objective) to 1e-8. */
static void test_tikhonov(void)
{
    sh_shape *s = load(grains[1], 14);
    if (!s)
        return;
    const int n = 600, N = 15, nc = SH_NCOEF(N); /* fewer samples than 3 nc */
    double th[600], ph[600], p[1800];
    double *c[3];
    sh_basis_ws *ws = sh_basis_ws_alloc(N);
    for (int i = 0; i < n; i++) {
        th[i] = acos(2 * urand() - 1);
        ph[i] = 2 * M_PI * urand();
        sh_surf_point sp;
        sh_coef_eval(N, s->coef, th[i], ph[i], 0, &sp, ws);
        for (int e = 0; e < 3; e++)
            p[3 * i + e] = sp.x[e] + 2.0 * (urand() - 0.5); /* noise */
    }
    sh_status st;
    for (int m = 0; m < 3; m++) {
        c[m] = malloc(3 * nc * sizeof(double));
        CHECK(sh_fit_lsq(N, n, th, ph, p, NULL, m, 1e-4, c[m], NULL, &st) == SH_OK, "%s", st.msg);
    }
    double *c0 = malloc(3 * nc * sizeof(double));
    sh_fit_lsq(N, n, th, ph, p, NULL, SH_FIT_NORMAL, 0, c0, NULL, &st);
    double sc = max_abs(c[0], 3 * nc), hi0 = 0, hi1 = 0, d = 0;
    for (int k = SH_NCOEF(10); k < nc; k++)
        for (int e = 0; e < 3; e++) {
            hi0 += c0[e * nc + k] * c0[e * nc + k];
            hi1 += c[0][e * nc + k] * c[0][e * nc + k];
        }
    for (int k = 0; k < 3 * nc; k++)
        d = fmax(d, fmax(fabs(c[1][k] - c[0][k]), fabs(c[2][k] - c[0][k])));
    CHECK(hi1 < hi0, "Tikhonov did not damp degrees > 10 (%g vs %g)", hi1, hi0);
    CHECK(d / sc < 1e-8, "methods disagree with Tikhonov: %.3g", d / sc);
    /* too few samples without regularisation: clear error */
    CHECK(sh_fit_lsq(N, 100, th, ph, p, NULL, SH_FIT_NORMAL, 0, c0, NULL, &st) == SH_EINVAL, "few samples");
    CHECK(strstr(st.msg, "too few") != NULL, "%s", st.msg);
    for (int m = 0; m < 3; m++)
        free(c[m]);
    free(c0);
    sh_basis_ws_free(ws);
    sh_shape_free(s);
}

/* Mesh of a grain: sh_mesh_clean leaves it alone (closed, oriented); the
 * fit through rays reproduces the surface within the mesh's chord error. */
static int cmp(const void *x, const void *y)
{
    long long p = *(const long long *)x, q = *(const long long *)y;
    return (p > q) - (p < q);
}

static int edges_ok(const sh_mesh *m)
{
    /* every directed edge appears once, its reverse once */
    long long bad = 0;
    int nv = m->nv;
    /* small meshes only: O(nt log nt) via sorting keys */
    size_t ne = 3 * (size_t)m->nt;
    long long *k = malloc(ne * sizeof *k), *r = malloc(ne * sizeof *r);
    for (int t = 0; t < m->nt; t++)
        for (int e = 0; e < 3; e++) {
            long long a = m->t[3 * t + e], b = m->t[3 * t + (e + 1) % 3];
            k[3 * t + e] = a * nv + b;
            r[3 * t + e] = b * nv + a;
        }
    qsort(k, ne, sizeof *k, cmp);
    qsort(r, ne, sizeof *r, cmp);
    for (size_t i = 0; i < ne; i++) {
        if (i && k[i] == k[i - 1])
            bad++;
        if (k[i] != r[i])
            bad++;
    }
    free(k);
    free(r);
    return bad == 0;
}

static sh_mesh *grain_mesh(const sh_shape *s, int nt)
{
    sh_mesh *m = NULL;
    sh_status st;
    if (sh_mesh_from_shape(s, nt, nt, &m, &st))
        return NULL;
    return m;
}

static void test_mesh_fit(void)
{
    sh_shape *s = load(grains[0], 14);
    if (!s)
        return;
    sh_mesh *m = grain_mesh(s, 70); /* 9800 triangles */
    sh_mesh_report r;
    sh_status st;
    CHECK(sh_mesh_clean(m, &r, &st) == SH_OK, "%s", st.msg);
    CHECK(r.components == 1 && r.removed_components == 0 && r.holes_filled == 0 &&
          r.nonmanifold_edges == 0 && r.inverted == 0, "clean report");
    CHECK(edges_ok(m), "grain mesh not closed/oriented");
    double V, A, c[3];
    sh_mesh_props(m, &V, &A, c);
    /* the 70 x 70 mesh is inscribed: volume low by O(h^2), measured 6e-3 */
    CHECK(fabs(V / s->mass.volume - 1) < 1e-2, "mesh volume %g vs %g", V, s->mass.volume);
    for (int meth = 0; meth < 4; meth++) {
        sh_fit_opts o;
        sh_fit_opts_default(&o);
        o.method = meth;
        sh_shape *f = NULL;
        sh_fit_diag d;
        memset(&d, 0, sizeof d);
        CHECK(sh_fit_mesh(m, &o, &f, &d, &st) == SH_OK, "%s: %s", sh_fit_method_name(meth), st.msg);
        if (!f)
            continue;
        /* distances: chord error of the 70 x 70 mesh ~ h^2 kappa / 8 with
         * h ~ pi r / 70: about 5e-4 r RMS, a few 1e-3 max; allow 2e-3 RMS */
        /* quadrature: 1800 grid rays alias the facets' kinks (measured
         * 2.5e-3 RMS, 2.2e-2 max) */
        int q = meth == SH_FIT_QUADRATURE;
        CHECK(d.rms_rel < (q ? 5e-3 : 2e-3), "%s: rms_rel %g", sh_fit_method_name(meth), d.rms_rel);
        CHECK(d.max_rel < (q ? 4e-2 : 2e-2), "%s: max_rel %g", sh_fit_method_name(meth), d.max_rel);
        CHECK(fabs(d.volume_error) < 2e-3, "%s: volume error %g", sh_fit_method_name(meth), d.volume_error);
        CHECK(d.nonstar == 0, "nonstar %g", d.nonstar);
        CHECK(f->N == 15, "degree %d", f->N);
        /* and against the true grain: volume within the mesh's deficit */
        CHECK(fabs(f->mass.volume / s->mass.volume - 1) < 1e-2, "true volume %g",
              f->mass.volume / s->mass.volume - 1);
        sh_shape_free(f);
    }
    sh_mesh_free(m);
    sh_shape_free(s);
}

/* The same mesh (9800 triangles) written as STL (float32), PLY and OBJ
 * (%.17g), each read by the native reader and through the meshio helper
 * (the bats tests also run meshio on VTK): the fits agree with
 * the in-memory fit to the files' precision (STL: float32 rounding, 6e-8
 * relative in positions -> 1e-6 in coefficients; PLY/OBJ: 1e-10).  Only the
 * coefficients are compared, so the diagnostics' distance grid is coarse. */
static void test_mesh_files(void)
{
    sh_shape *s = load(grains[2], 14);
    if (!s)
        return;
    sh_mesh *m = grain_mesh(s, 70); /* 9800 triangles: the issue's ~1e4 faces */
    sh_status st;
    sh_mesh_clean(m, NULL, &st);
    sh_fit_opts o;
    sh_fit_opts_default(&o);
    o.diag_grid = 16;
    o.nsamples = 1200; /* 4.7 x the 256 unknowns: the comparison is exact */
    sh_shape *ref = NULL;
    CHECK(sh_fit_mesh(m, &o, &ref, NULL, &st) == SH_OK, "%s", st.msg);
    char dir[] = "/tmp/shdda-test-fit-XXXXXX";
    CHECK(mkdtemp(dir) != NULL, "mkdtemp");
    const char *ext[3] = {"stl", "ply", "obj"};
    const double tol[3] = {1e-6, 1e-10, 1e-10};
    const char *helper = "python/sh_mesh_helper.py";
    int have_helper = access(helper, R_OK) == 0 && access("/usr/bin/python3", X_OK) == 0;
    CHECK(have_helper, "meshio helper or /usr/bin/python3 missing");
    for (int k = 0; k < 3 && ref; k++) {
        char path[128];
        snprintf(path, sizeof path, "%s/grain.%s", dir, ext[k]);
        int rc = k == 0 ? sh_mesh_write_stl(path, m, &st) : k == 1 ? sh_mesh_write_ply(path, m, &st)
                                                              : sh_mesh_write_obj(path, m, &st);
        CHECK(rc == SH_OK, "%s", st.msg);
        /* every format both natively and through the meshio helper */
        for (int native = 1; native >= (have_helper ? 0 : 1); native--) {
            sh_mesh *r = NULL;
            sh_shape *f = NULL;
            rc = sh_mesh_read(path, native, NULL, helper, &r, &st);
            CHECK(rc == SH_OK, "%s (%s): %s", path, native ? "native" : "meshio", st.msg);
            if (rc)
                continue;
            sh_mesh_report rep;
            CHECK(sh_mesh_clean(r, &rep, &st) == SH_OK, "%s", st.msg);
            CHECK(r->nt == m->nt, "%s: %d triangles, expected %d", path, r->nt, m->nt);
            CHECK(sh_fit_mesh(r, &o, &f, NULL, &st) == SH_OK, "%s", st.msg);
            if (f) {
                double e = 0, sc = max_abs(ref->coef, 3 * ref->nc);
                for (int i = 0; i < 3 * ref->nc; i++)
                    e = fmax(e, fabs(f->coef[i] - ref->coef[i]));
                CHECK(e / sc <= tol[k], "%s (%s): coefficients differ by %.3g rel",
                      path, native ? "native" : "meshio", e / sc);
            }
            sh_shape_free(f);
            sh_mesh_free(r);
        }
        unlink(path);
    }
    rmdir(dir);
    sh_shape_free(ref);
    sh_mesh_free(m);
    sh_shape_free(s);
}

/* A C-shaped tube (300 degree arc, capped): its centroid lies in the gap, so
 * most rays cross the surface 0 or 2 times: refused with the fraction. */
static sh_mesh *c_shape(double arc)
{
    const int na = 60, nb = 16;
    const double R = 1.0, rt = 0.3;
    sh_mesh *m = sh_mesh_alloc(na * nb + 2, 2 * na * nb);
    for (int i = 0; i < na; i++) {
        double a = arc * i / (na - 1);
        for (int j = 0; j < nb; j++) {
            double b = 2 * M_PI * j / nb;
            double rr = R + rt * cos(b);
            sh_mesh_add_vertex(m, rr * cos(a), rr * sin(a), rt * sin(b));
        }
    }
    int c0 = sh_mesh_add_vertex(m, R, 0, 0);
    int c1 = sh_mesh_add_vertex(m, R * cos(arc), R * sin(arc), 0);
    for (int i = 0; i + 1 < na; i++)
        for (int j = 0; j < nb; j++) {
            int a = i * nb + j, b = i * nb + (j + 1) % nb, c = a + nb, d = b + nb;
            sh_mesh_add_tri(m, a, c, b);
            sh_mesh_add_tri(m, b, c, d);
        }
    for (int j = 0; j < nb; j++) {
        sh_mesh_add_tri(m, c0, j, (j + 1) % nb);
        sh_mesh_add_tri(m, c1, (na - 1) * nb + (j + 1) % nb, (na - 1) * nb + j);
    }
    return m;
}

static void test_nonstar_refused(void)
{
    sh_mesh *m = c_shape(300 * M_PI / 180);
    sh_status st;
    sh_mesh_report r;
    CHECK(sh_mesh_clean(m, &r, &st) == SH_OK, "%s", st.msg);
    CHECK(r.holes_filled == 0 && edges_ok(m), "C-shape should be closed");
    sh_shape *f = NULL;
    sh_fit_diag d;
    memset(&d, 0, sizeof d);
    int rc = sh_fit_mesh(m, NULL, &f, &d, &st);
    CHECK(rc == SH_EINVAL && f == NULL, "C-shape fitted (rc %d)", rc);
    CHECK(strstr(st.msg, "not star-shaped") != NULL, "%s", st.msg);
    /* most rays miss or cross twice: the fraction is large */
    CHECK(d.nonstar > 0.5, "nonstar %g", d.nonstar);
    sh_mesh_free(m);
}

/* Open mesh: a grain mesh with a cap of triangles removed is closed again
 * by a fan, reported, and fits as well as the closed one. */
static void test_open_mesh(void)
{
    sh_shape *s = load(grains[3], 14);
    if (!s)
        return;
    sh_mesh *m = grain_mesh(s, 40);
    /* remove the north cap (triangles touching the north pole vertex) and
     * the first ring */
    int np = SH_MESH_NVERT(40, 40) - 2, kept = 0;
    for (int t = 0; t < m->nt; t++) {
        int drop = 0;
        for (int e = 0; e < 3; e++)
            if (m->t[3 * t + e] == np || m->t[3 * t + e] < 40)
                drop = 1;
        if (!drop) {
            memmove(m->t + 3 * kept, m->t + 3 * t, 3 * sizeof(int));
            kept++;
        }
    }
    int removed = m->nt - kept;
    m->nt = kept;
    sh_mesh_report r;
    sh_status st;
    CHECK(removed > 0, "nothing removed");
    CHECK(sh_mesh_clean(m, &r, &st) == SH_OK, "%s", st.msg);
    CHECK(r.holes_filled == 1, "holes filled %d", r.holes_filled);
    CHECK(r.hole_edges == 40, "hole edges %d", r.hole_edges);
    CHECK(edges_ok(m), "not closed after filling");
    sh_shape *f = NULL;
    sh_fit_diag d;
    memset(&d, 0, sizeof d);
    CHECK(sh_fit_mesh(m, NULL, &f, &d, &st) == SH_OK, "%s", st.msg);
    /* the patch is flat where the grain is curved: the error is the cap
     * height, a few 1e-2 r, not more */
    CHECK(d.max_rel < 0.1, "max_rel %g", d.max_rel);
    sh_shape_free(f);
    sh_mesh_free(m);
    sh_shape_free(s);
}

/* Clean-up of a messy mesh: an inside-out copy, a detached small piece,
 * duplicated triangles, unwelded (STL-like) vertices. */
static void test_mesh_cleanup(void)
{
    sh_shape *s = load(grains[4], 10);
    if (!s)
        return;
    sh_mesh *g = grain_mesh(s, 30);
    sh_mesh *m = sh_mesh_alloc(3 * g->nt, g->nt + 100);
    for (int t = 0; t < g->nt; t++) {
        int i0 = m->nv;
        for (int e = 0; e < 3; e++) {
            const double *p = g->v + 3 * g->t[3 * t + e];
            sh_mesh_add_vertex(m, p[0], p[1], p[2]);
        }
        /* reversed order: inside out; every 7th triangle flipped back */
        if (t % 7)
            sh_mesh_add_tri(m, i0, i0 + 2, i0 + 1);
        else
            sh_mesh_add_tri(m, i0, i0 + 1, i0 + 2);
    }
    sh_mesh_add_tri(m, m->t[0], m->t[1], m->t[2]); /* duplicate */
    /* a small tetrahedron far away */
    int a = sh_mesh_add_vertex(m, 1e4, 0, 0), b = sh_mesh_add_vertex(m, 1e4 + 1, 0, 0),
        c = sh_mesh_add_vertex(m, 1e4, 1, 0), d = sh_mesh_add_vertex(m, 1e4, 0, 1);
    sh_mesh_add_tri(m, a, c, b);
    sh_mesh_add_tri(m, a, b, d);
    sh_mesh_add_tri(m, a, d, c);
    sh_mesh_add_tri(m, b, c, d);
    sh_mesh_report r;
    sh_status st;
    CHECK(sh_mesh_clean(m, &r, &st) == SH_OK, "%s", st.msg);
    CHECK(r.welded > 0, "welded %d", r.welded);
    CHECK(r.duplicates == 1, "duplicates %d", r.duplicates);
    CHECK(r.components == 2 && r.removed_components == 1, "components %d removed %d",
          r.components, r.removed_components);
    /* the tetrahedron sits 1e4 away from the reference vertex: cancellation
     * of order 1e12 x eps ~ 1e-4 in the signed volumes */
    CHECK(fabs(r.removed_volume - 1.0 / 6) < 1e-3, "removed volume %g", r.removed_volume);
    /* orientation follows triangle 0 (outward), then the whole is checked */
    CHECK(r.reoriented == g->nt - (g->nt + 6) / 7 && r.inverted == 0,
          "reoriented %d inverted %d", r.reoriented, r.inverted);
    CHECK(edges_ok(m), "not closed");
    double V;
    sh_mesh_props(m, &V, NULL, NULL);
    double Vg;
    sh_mesh_props(g, &Vg, NULL, NULL);
    CHECK(fabs(V - Vg) < 1e-9 * Vg, "volume %g vs %g", V, Vg);
    sh_mesh_free(m);
    sh_mesh_free(g);
    sh_shape_free(s);
}

/* Point cloud: mesh vertices of a grain (non-uniform density near the
 * poles) with and without normals; fits within the sampling error. */
static void test_points(void)
{
    sh_shape *s = load(grains[5], 14);
    if (!s)
        return;
    const int n = 6000;
    double *p = malloc(3 * n * sizeof *p), *nr = malloc(3 * n * sizeof *nr);
    sh_eval_ws *ws = sh_eval_ws_alloc(s->N);
    for (int i = 0; i < n; i++) {
        /* denser near the north pole: theta = acos(1 - 2 u^2) */
        double u = urand();
        double th = acos(1 - 2 * u * u), ph = 2 * M_PI * urand();
        sh_surf_point sp;
        sh_shape_eval(s, 0, th, ph, 1, &sp, ws);
        memcpy(p + 3 * i, sp.x, sizeof sp.x);
        sh_surf_normal(&sp, nr + 3 * i);
    }
    for (int withn = 0; withn < 2; withn++) {
        sh_shape *f = NULL;
        sh_fit_diag d;
        sh_status st;
        sh_fit_opts o;
        sh_fit_opts_default(&o);
        o.N = 15;
        CHECK(sh_fit_points(n, p, withn ? nr : NULL, &o, &f, &d, &st) == SH_OK, "%s", st.msg);
        if (!f)
            continue;
        /* degree 15 of a degree-15 surface in another parameterisation:
         * about 1e-3 r_eq of truncation */
        CHECK(d.rms_rel < 5e-3, "points rms_rel %g", d.rms_rel);
        CHECK(fabs(f->mass.volume / s->mass.volume - 1) < 5e-3, "volume %g vs %g",
              f->mass.volume, s->mass.volume);
        CHECK(d.nonstar < 0.01, "nonstar %g", d.nonstar);
        sh_shape_free(f);
    }
    free(p);
    free(nr);
    sh_eval_ws_free(ws);
    sh_shape_free(s);
}

/* Dumbbell surface (spheres of radius 1 at x = +-1.6, neck of radius 0.3),
 * n points uniform by area; rays from its centre at 25-39 degrees from the
 * axis cross it three times (12.7 % of the directions). */
static void dumbbell(int n, double *p)
{
    int k = 0;
    while (k < n) {
        double x, y, z;
        if (urand() < 0.87) {   /* sphere parts (area 2 x 4 pi minus caps) */
            double zz = 2 * urand() - 1, a = 2 * M_PI * urand(), q = sqrt(1 - zz * zz);
            x = (urand() < 0.5 ? -1.6 : 1.6) + zz;
            y = q * cos(a);
            z = q * sin(a);
            if (fabs(x) < 1.6 && y * y + z * z < 0.09)
                continue;       /* inside the neck */
        } else {                /* neck outside the spheres */
            double a = 2 * M_PI * urand();
            x = 3.2 * urand() - 1.6;
            y = 0.3 * cos(a);
            z = 0.3 * sin(a);
            if ((x + 1.6) * (x + 1.6) + 0.09 < 1 || (x - 1.6) * (x - 1.6) + 0.09 < 1)
                continue;
        }
        p[3 * k] = x;
        p[3 * k + 1] = y;
        p[3 * k + 2] = z;
        k++;
    }
}

/* The star-shapedness test of clouds without normals decides the same way
 * at any density: every shipped grain, sampled uniformly at 800 and 20000
 * points, is star-shaped (0 %); the dumbbell is refused before any fit,
 * at 1000 and 20000 points (measured 20-60 % of its points see a second
 * layer; the limit is 1 %). */
static void test_points_star_density(void)
{
    const int ns[2] = {800, 20000};
    double *p = malloc(3 * 20000 * sizeof *p);
    for (int g = 0; g < NGRAINS; g++) {
        sh_shape *s = load(grains[g], 14);
        if (!s)
            continue;
        sh_eval_ws *ws = sh_eval_ws_alloc(s->N);
        for (int k = 0; k < 2; k++) {
            /* directions uniform on the sphere, so denser where the
             * surface is near the centre: not uniform by area, harder */
            for (int i = 0; i < ns[k]; i++) {
                double th = acos(2 * urand() - 1), ph = 2 * M_PI * urand();
                sh_surf_point sp;
                sh_shape_eval(s, 0, th, ph, 0, &sp, ws);
                memcpy(p + 3 * i, sp.x, sizeof sp.x);
            }
            sh_shape *f = NULL;
            sh_fit_diag d;
            sh_status st;
            sh_fit_opts o;
            sh_fit_opts_default(&o);
            o.N = 8;
            CHECK(sh_fit_points(ns[k], p, NULL, &o, &f, &d, &st) == SH_OK, "grain %d, %d "
                  "points: %s", g, ns[k], st.msg);
            CHECK(d.nonstar == 0, "grain %d, %d points: nonstar %g", g, ns[k], d.nonstar);
            sh_shape_free(f);
        }
        sh_eval_ws_free(ws);
        sh_shape_free(s);
    }
    const int nd[2] = {1000, 20000};
    for (int k = 0; k < 2; k++) {
        dumbbell(nd[k], p);
        sh_shape *f = NULL;
        sh_fit_diag d;
        sh_status st;
        CHECK(sh_fit_points(nd[k], p, NULL, NULL, &f, &d, &st) == SH_EINVAL && !f,
              "dumbbell of %d points not refused", nd[k]);
        CHECK(strstr(st.msg, "not star-shaped about its mean point") != NULL, "%s", st.msg);
        CHECK(d.nonstar > 0.2, "dumbbell nonstar %g", d.nonstar);
        sh_shape_free(f);
    }
    free(p);
}

int main(void)
{
    sh_init();
    RUN(test_round_trip);
    RUN(test_quadrature_exact);
    RUN(test_tikhonov);
    RUN(test_mesh_fit);
    RUN(test_mesh_files);
    RUN(test_nonstar_refused);
    RUN(test_open_mesh);
    RUN(test_mesh_cleanup);
    RUN(test_points);
    RUN(test_points_star_density);
    CHECK_EXIT();
}
