/* DDA checkpoints: the whole mutable state, bit-exact, in a small HDF5 file
 * (format "shdda-checkpoint", version 2; docs/FORMATS.md). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <hdf5.h>
#include "dda_internal.h"
#include "h5util.h"

static int put(hid_t f, const char *name, hid_t type, int rank, const hsize_t *dims, const void *data)
{
    hid_t sp = H5Screate_simple(rank, dims, NULL);
    hid_t d = H5Dcreate2(f, name, type, sp, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    int rc = (d < 0 || H5Dwrite(d, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) < 0) ? -1 : 0;
    if (d >= 0) H5Dclose(d);
    H5Sclose(sp);
    return rc;
}

static int get(hid_t f, const char *name, hid_t type, hsize_t n, void *data)
{
    hid_t d = H5Dopen2(f, name, H5P_DEFAULT);
    if (d < 0)
        return -1;
    hid_t sp = H5Dget_space(d);
    hssize_t cnt = H5Sget_simple_extent_npoints(sp);
    int rc = ((hsize_t)cnt != n || H5Dread(d, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) < 0) ? -1 : 0;
    H5Sclose(sp);
    H5Dclose(d);
    return rc;
}

int sh_dda_checkpoint_write(const char *path, const sh_dda_model *m,
                            const sh_dda_state *s, sh_status *st)
{
    sh_init();
    char tmp[4096];
    if (snprintf(tmp, sizeof tmp, "%s.tmp.%ld", path, (long)getpid()) >= (int)sizeof tmp)
        return sh_status_set(st, SH_EUSAGE, "%s: path too long", path);
    hid_t f = H5Fcreate(tmp, H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    if (f < 0)
        return sh_status_set(st, SH_EIO, "%s: cannot create checkpoint", path);
    int rc = 0;
    hsize_t one = 1, nb = (hsize_t)m->nb;
    hsize_t d3[2] = {nb, 3}, d4[2] = {nb, 4};
    long meta[5] = {s->step, m->nb, s->ncache, s->nseed, 4};
    hsize_t three = 5;
    rc |= put(f, "meta", H5T_NATIVE_LONG, 1, &three, meta);
    if (s->nseed > 0) {
        /* the narrow phase's warm seeds: (a, b, chart_a, chart_b) ints and
         * (ta, pa, tb, pb) doubles per seed */
        hsize_t n4[2] = {(hsize_t)s->nseed, 4};
        int *iv = malloc(4 * sizeof(int) * s->nseed);
        double *dv = malloc(4 * sizeof(double) * s->nseed);
        if (!iv || !dv)
            rc = -1;
        else {
            for (int k = 0; k < s->nseed; k++) {
                const sh_pair_warm *w = &s->seed[k];
                iv[4 * k] = s->seed_ab[2 * k];
                iv[4 * k + 1] = s->seed_ab[2 * k + 1];
                iv[4 * k + 2] = w->chart_a;
                iv[4 * k + 3] = w->chart_b;
                dv[4 * k] = w->ta;
                dv[4 * k + 1] = w->pa;
                dv[4 * k + 2] = w->tb;
                dv[4 * k + 3] = w->pb;
            }
            rc |= put(f, "seed_ints", H5T_NATIVE_INT, 2, n4, iv);
            rc |= put(f, "seed_params", H5T_NATIVE_DOUBLE, 2, n4, dv);
        }
        free(iv);
        free(dv);
    }
    rc |= put(f, "time", H5T_NATIVE_DOUBLE, 1, &one, &s->time);
    rc |= put(f, "pos", H5T_NATIVE_DOUBLE, 2, d3, s->pos);
    rc |= put(f, "quat", H5T_NATIVE_DOUBLE, 2, d4, s->q);
    rc |= put(f, "vel", H5T_NATIVE_DOUBLE, 2, d3, s->vel);
    rc |= put(f, "omega", H5T_NATIVE_DOUBLE, 2, d3, s->omega);
    rc |= put(f, "acc", H5T_NATIVE_DOUBLE, 2, d3, s->acc);
    rc |= put(f, "alpha", H5T_NATIVE_DOUBLE, 2, d3, s->alpha);
    hsize_t w5 = 5;
    double work[5] = {s->work.kinetic, s->work.potential, s->work.friction_work, s->work.wall_work,
                      s->work.contact_work};
    rc |= put(f, "work", H5T_NATIVE_DOUBLE, 1, &w5, work);
    if (s->ncache > 0) {
        /* cache as (a, b) ints and 9 doubles per entry */
        hsize_t nc2[2] = {(hsize_t)s->ncache, 2}, nc9[2] = {(hsize_t)s->ncache, 9};
        int *ab = malloc(2 * sizeof(int) * s->ncache);
        double *v = malloc(9 * sizeof(double) * s->ncache);
        if (!ab || !v)
            rc = -1;
        else {
            for (int k = 0; k < s->ncache; k++) {
                ab[2 * k] = s->cache[k].a;
                ab[2 * k + 1] = s->cache[k].b;
                memcpy(v + 9 * k, s->cache[k].mid, 3 * sizeof(double));
                memcpy(v + 9 * k + 3, s->cache[k].n, 3 * sizeof(double));
                memcpy(v + 9 * k + 6, s->cache[k].p, 3 * sizeof(double));
            }
            rc |= put(f, "cache_pairs", H5T_NATIVE_INT, 2, nc2, ab);
            rc |= put(f, "cache_values", H5T_NATIVE_DOUBLE, 2, nc9, v);
        }
        free(ab);
        free(v);
    }
    hid_t sp = H5Screate(H5S_SCALAR);
    hid_t ty = H5Tcopy(H5T_C_S1);
    const char *fmt = "shdda-checkpoint";
    H5Tset_size(ty, strlen(fmt));
    hid_t a = H5Acreate2(f, "format", ty, sp, H5P_DEFAULT, H5P_DEFAULT);
    if (a < 0 || H5Awrite(a, ty, fmt) < 0) rc = -1;
    if (a >= 0) H5Aclose(a);
    H5Tclose(ty);
    H5Sclose(sp);
    if (h5u_write_int_attr(f, "format_version", 2) < 0) rc = -1;
    if (H5Fclose(f) < 0) rc = -1;
    if (rc || rename(tmp, path)) {
        remove(tmp);
        return sh_status_set(st, SH_EIO, "%s: cannot write checkpoint", path);
    }
    return SH_OK;
}

int sh_dda_checkpoint_read(const char *path, const sh_dda_model *m, sh_dda_state *s,
                           sh_status *st)
{
    sh_init();
    hid_t f = H5Fopen(path, H5F_ACC_RDONLY, H5P_DEFAULT);
    if (f < 0)
        return sh_status_set(st, SH_EFORMAT, "%s: not a readable HDF5 checkpoint", path);
    long meta[5];
    int rc = get(f, "meta", H5T_NATIVE_LONG, 5, meta);
    if (rc || meta[1] != m->nb || meta[2] < 0 || meta[2] > m->max_contacts || meta[3] < 0 ||
        meta[3] > m->max_contacts || meta[4] != 4) {
        H5Fclose(f);
        if (!rc && meta[1] == m->nb && meta[4] != 4)
            return sh_status_set(st, SH_EFORMAT,
                                 "%s: checkpoint format version 1 (before the warm seeds of 2026-12-19): "
                                 "rerun from the start", path);
        return sh_status_set(st, SH_EFORMAT,
                             "%s: checkpoint does not match this scene (%ld bodies, scene %d)",
                             path, rc ? -1L : meta[1], m->nb);
    }
    hsize_t nb = (hsize_t)m->nb;
    double work[5];
    rc |= get(f, "time", H5T_NATIVE_DOUBLE, 1, &s->time);
    rc |= get(f, "pos", H5T_NATIVE_DOUBLE, 3 * nb, s->pos);
    rc |= get(f, "quat", H5T_NATIVE_DOUBLE, 4 * nb, s->q);
    rc |= get(f, "vel", H5T_NATIVE_DOUBLE, 3 * nb, s->vel);
    rc |= get(f, "omega", H5T_NATIVE_DOUBLE, 3 * nb, s->omega);
    rc |= get(f, "acc", H5T_NATIVE_DOUBLE, 3 * nb, s->acc);
    rc |= get(f, "alpha", H5T_NATIVE_DOUBLE, 3 * nb, s->alpha);
    rc |= get(f, "work", H5T_NATIVE_DOUBLE, 5, work);
    s->ncache = (int)meta[2];
    s->nseed = (int)meta[3];
    if (!rc && s->nseed > 0) {
        int *iv = malloc(4 * sizeof(int) * s->nseed);
        double *dv = malloc(4 * sizeof(double) * s->nseed);
        if (!iv || !dv ||
            get(f, "seed_ints", H5T_NATIVE_INT, 4 * (hsize_t)s->nseed, iv) ||
            get(f, "seed_params", H5T_NATIVE_DOUBLE, 4 * (hsize_t)s->nseed, dv))
            rc = -1;
        else
            for (int k = 0; k < s->nseed; k++) {
                s->seed_ab[2 * k] = iv[4 * k];
                s->seed_ab[2 * k + 1] = iv[4 * k + 1];
                s->seed[k] = (sh_pair_warm){.chart_a = iv[4 * k + 2], .chart_b = iv[4 * k + 3],
                                            .ta = dv[4 * k], .pa = dv[4 * k + 1],
                                            .tb = dv[4 * k + 2], .pb = dv[4 * k + 3]};
                /* the seeds index bodies and must be in (a, b) order */
                if (iv[4 * k] < 0 || iv[4 * k] >= m->nb || iv[4 * k + 1] < 0 || iv[4 * k + 1] >= m->nb ||
                    (k > 0 && (iv[4 * k] < iv[4 * k - 4] ||
                               (iv[4 * k] == iv[4 * k - 4] && iv[4 * k + 1] < iv[4 * k - 3]))))
                    rc = -1;
            }
        free(iv);
        free(dv);
    }
    if (!rc && s->ncache > 0) {
        int *ab = malloc(2 * sizeof(int) * s->ncache);
        double *v = malloc(9 * sizeof(double) * s->ncache);
        if (!ab || !v ||
            get(f, "cache_pairs", H5T_NATIVE_INT, 2 * (hsize_t)s->ncache, ab) ||
            get(f, "cache_values", H5T_NATIVE_DOUBLE, 9 * (hsize_t)s->ncache, v))
            rc = -1;
        else
            for (int k = 0; k < s->ncache; k++) {
                s->cache[k].a = ab[2 * k];
                s->cache[k].b = ab[2 * k + 1];
                memcpy(s->cache[k].mid, v + 9 * k, 3 * sizeof(double));
                memcpy(s->cache[k].n, v + 9 * k + 3, 3 * sizeof(double));
                memcpy(s->cache[k].p, v + 9 * k + 6, 3 * sizeof(double));
            }
        free(ab);
        free(v);
    }
    H5Fclose(f);
    if (rc)
        return sh_status_set(st, SH_EFORMAT, "%s: damaged or incomplete checkpoint", path);
    s->step = meta[0];
    s->work.kinetic = s->work.potential = 0;
    s->work.friction_work = work[2];
    s->work.wall_work = work[3];
    s->work.contact_work = work[4];
    for (hsize_t i = 0; i < 3 * nb; i++)
        if (!isfinite(s->pos[i]) || !isfinite(s->vel[i]))
            return sh_status_set(st, SH_EINVAL, "%s: checkpoint holds non-finite values", path);
    return SH_OK;
}
