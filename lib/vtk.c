/* VTK XML PolyData (.vtp) and collection (.pvd) writers (shdda/vtk.h). */
#include <errno.h>
#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include "shdda/vtk.h"

static int bad_name(const char *s)
{
    if (!s || !*s)
        return 1;
    for (; *s; s++)
        if (strchr("<>&\"", *s) || (unsigned char)*s < 0x20)
            return 1;
    return 0;
}

/* Open a temporary file next to path. */
static FILE *open_tmp(const char *path, char **tmp, sh_status *st, int *rc)
{
    static unsigned counter = 0;
    size_t tl = strlen(path) + 64;
    *tmp = malloc(tl);
    if (!*tmp) {
        *rc = sh_status_set(st, SH_ENOMEM, "out of memory");
        return NULL;
    }
    unsigned c;
    #pragma omp atomic capture
    c = counter++;
    snprintf(*tmp, tl, "%s.tmp.%ld.%u", path, (long)getpid(), c);
    FILE *f = fopen(*tmp, "wx");
    if (!f) {
        *rc = sh_status_set(st, SH_EIO, "%s: cannot create: %s", path,
                            strerror(errno));
        free(*tmp);
        *tmp = NULL;
    }
    return f;
}

static int finish(FILE *f, char *tmp, const char *path, sh_status *st)
{
    int bad = ferror(f);
    int e = errno;
    if (fclose(f) != 0 && !bad) {
        bad = 1;
        e = errno;
    }
    if (bad) {
        unlink(tmp);
        free(tmp);
        return sh_status_set(st, SH_EIO, "%s: write error: %s", path,
                             strerror(e));
    }
    if (rename(tmp, path) != 0) {
        e = errno;
        unlink(tmp);
        free(tmp);
        return sh_status_set(st, SH_EIO, "%s: cannot rename into place: %s",
                             path, strerror(e));
    }
    free(tmp);
    sh_status_clear(st);
    return SH_OK;
}

static int check_arrays(const char *path, const char *kind, int n,
                        const sh_vtk_array *a, size_t ntup, sh_status *st)
{
    if (n < 0 || (n > 0 && !a))
        return sh_status_set(st, SH_EUSAGE, "%s: bad %s data list", path, kind);
    for (int i = 0; i < n; i++) {
        if (bad_name(a[i].name))
            return sh_status_set(st, SH_EUSAGE,
                                 "%s: %s array %d: bad name '%s'", path, kind,
                                 i, a[i].name ? a[i].name : "(null)");
        if (a[i].ncomp < 1 || a[i].ncomp > 16 ||
            (a[i].type != SH_VTK_FLOAT64 && a[i].type != SH_VTK_INT32) ||
            (ntup > 0 && !a[i].data))
            return sh_status_set(st, SH_EUSAGE,
                                 "%s: %s array '%s': bad type/components", path,
                                 kind, a[i].name);
        if (a[i].type == SH_VTK_FLOAT64) {
            const double *d = a[i].data;
            for (size_t k = 0; k < ntup * (size_t)a[i].ncomp; k++)
                if (!isfinite(d[k]))
                    return sh_status_set(st, SH_EINVAL,
                                         "%s: %s array '%s': tuple %zu: "
                                         "value %g",
                                         path, kind, a[i].name,
                                         k / (size_t)a[i].ncomp, d[k]);
        }
    }
    return SH_OK;
}

static void put_array_values(FILE *f, const sh_vtk_array *a, size_t ntup)
{
    size_t m = ntup * (size_t)a->ncomp;
    size_t per_line = (size_t)a->ncomp * (a->ncomp >= 12 ? 1 : 12 / a->ncomp);
    for (size_t k = 0; k < m; k++) {
        if (a->type == SH_VTK_FLOAT64)
            fprintf(f, "%.10g", ((const double *)a->data)[k]);
        else
            fprintf(f, "%" PRId32, ((const int32_t *)a->data)[k]);
        fputc((k + 1) % per_line == 0 || k + 1 == m ? '\n' : ' ', f);
    }
}

static void put_data(FILE *f, const char *tag, int n, const sh_vtk_array *a,
                     size_t ntup)
{
    fprintf(f, "      <%s>\n", tag);
    for (int i = 0; i < n; i++) {
        fprintf(f,
                "        <DataArray type=\"%s\" Name=\"%s\" "
                "NumberOfComponents=\"%d\" format=\"ascii\">\n",
                a[i].type == SH_VTK_FLOAT64 ? "Float64" : "Int32", a[i].name,
                a[i].ncomp);
        put_array_values(f, &a[i], ntup);
        fputs("        </DataArray>\n", f);
    }
    fprintf(f, "      </%s>\n", tag);
}

/* Int64 array: v[0..n-1], or (v NULL) the sequence first, first + 1, ... */
static void put_i64(FILE *f, const char *name, size_t n, const int64_t *v,
                    int64_t first)
{
    fprintf(f,
            "        <DataArray type=\"Int64\" Name=\"%s\" format=\"ascii\">\n",
            name);
    for (size_t i = 0; i < n; i++)
        fprintf(f, "%" PRId64 "%c", v ? v[i] : first + (int64_t)i,
                (i + 1) % 16 == 0 || i + 1 == n ? '\n' : ' ');
    fputs("        </DataArray>\n", f);
}

int sh_vtk_write_polydata(const char *path, const sh_vtk_polydata *p,
                          sh_status *st)
{
    if (!path || !*path || !p)
        return sh_status_set(st, SH_EUSAGE,
                             "sh_vtk_write_polydata: NULL argument");
    size_t np = p->n_points, npoly = p->n_polys;
    if ((np && !p->points) || (npoly && (!p->offsets || !p->conn)))
        return sh_status_set(st, SH_EUSAGE, "%s: NULL points or cells", path);
    for (size_t i = 0; i < 3 * np; i++)
        if (!isfinite(p->points[i]))
            return sh_status_set(st, SH_EINVAL, "%s: point %zu: coordinate %g",
                                 path, i / 3, p->points[i]);
    int64_t prev = 0;
    for (size_t i = 0; i < npoly; i++) {
        if (p->offsets[i] < prev + 3)
            return sh_status_set(st, SH_EINVAL,
                                 "%s: polygon %zu has %" PRId64
                                 " vertices (offsets must grow by >= 3)",
                                 path, i, p->offsets[i] - prev);
        for (int64_t k = prev; k < p->offsets[i]; k++)
            if (p->conn[k] < 0 || (size_t)p->conn[k] >= np)
                return sh_status_set(st, SH_EINVAL,
                                     "%s: polygon %zu: point index %" PRId64
                                     " outside 0..%zu",
                                     path, i, p->conn[k], np ? np - 1 : 0);
        prev = p->offsets[i];
    }
    size_t nverts = p->verts ? np : 0;
    int rc = check_arrays(path, "point", p->n_point_data, p->point_data, np,
                          st);
    if (rc == SH_OK)
        rc = check_arrays(path, "cell", p->n_cell_data, p->cell_data,
                          nverts + npoly, st);
    if (rc != SH_OK)
        return rc;
    char *tmp;
    FILE *f = open_tmp(path, &tmp, st, &rc);
    if (!f)
        return rc;
    fputs("<?xml version=\"1.0\"?>\n"
          "<VTKFile type=\"PolyData\" version=\"1.0\" "
          "byte_order=\"LittleEndian\" header_type=\"UInt64\">\n"
          "  <PolyData>\n", f);
    fprintf(f,
            "    <Piece NumberOfPoints=\"%zu\" NumberOfVerts=\"%zu\" "
            "NumberOfLines=\"0\" NumberOfStrips=\"0\" NumberOfPolys=\"%zu\">\n",
            np, nverts, npoly);
    put_data(f, "PointData", p->n_point_data, p->point_data, np);
    put_data(f, "CellData", p->n_cell_data, p->cell_data, nverts + npoly);
    fputs("      <Points>\n", f);
    const sh_vtk_array pts = {"Points", SH_VTK_FLOAT64, 3, p->points};
    fputs("        <DataArray type=\"Float64\" Name=\"Points\" "
          "NumberOfComponents=\"3\" format=\"ascii\">\n", f);
    put_array_values(f, &pts, np);
    fputs("        </DataArray>\n      </Points>\n", f);
    fputs("      <Verts>\n", f);
    put_i64(f, "connectivity", nverts, NULL, 0);   /* vertex i: point i */
    put_i64(f, "offsets", nverts, NULL, 1);
    fputs("      </Verts>\n", f);
    fputs("      <Polys>\n", f);
    put_i64(f, "connectivity", npoly ? (size_t)p->offsets[npoly - 1] : 0,
            p->conn, 0);
    put_i64(f, "offsets", npoly, p->offsets, 0);
    fputs("      </Polys>\n    </Piece>\n  </PolyData>\n</VTKFile>\n", f);
    return finish(f, tmp, path, st);
}

static void xml_attr(FILE *f, const char *s)
{
    for (; *s; s++) {
        switch (*s) {
        case '<': fputs("&lt;", f); break;
        case '>': fputs("&gt;", f); break;
        case '&': fputs("&amp;", f); break;
        case '"': fputs("&quot;", f); break;
        default: fputc(*s, f);
        }
    }
}

int sh_vtk_write_pvd(const char *path, size_t n, const sh_vtk_pvd_entry *e,
                     sh_status *st)
{
    if (!path || !*path || (n && !e))
        return sh_status_set(st, SH_EUSAGE, "sh_vtk_write_pvd: NULL argument");
    for (size_t i = 0; i < n; i++) {
        if (!isfinite(e[i].time))
            return sh_status_set(st, SH_EINVAL, "%s: entry %zu: time %g", path,
                                 i, e[i].time);
        if (!e[i].file || !*e[i].file || e[i].part < 0)
            return sh_status_set(st, SH_EUSAGE,
                                 "%s: entry %zu: no file name or bad part",
                                 path, i);
    }
    int rc;
    char *tmp;
    FILE *f = open_tmp(path, &tmp, st, &rc);
    if (!f)
        return rc;
    fputs("<?xml version=\"1.0\"?>\n"
          "<VTKFile type=\"Collection\" version=\"1.0\" "
          "byte_order=\"LittleEndian\" header_type=\"UInt64\">\n"
          "  <Collection>\n", f);
    for (size_t i = 0; i < n; i++) {
        fprintf(f, "    <DataSet timestep=\"%.12g\" group=\"\" part=\"%d\"",
                e[i].time, e[i].part);
        if (e[i].name) {
            fputs(" name=\"", f);
            xml_attr(f, e[i].name);
            fputc('"', f);
        }
        fputs(" file=\"", f);
        xml_attr(f, e[i].file);
        fputs("\"/>\n", f);
    }
    fputs("  </Collection>\n</VTKFile>\n", f);
    return finish(f, tmp, path, st);
}
