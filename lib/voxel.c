/* lib/voxel.c -- voxel images: raw / HDF5 / multi-page TIFF readers, a
 * TIFF writer, segmentation (threshold, connected components, specks,
 * internal voids, splitting of touching grains) and one closed surface per
 * grain by marching tetrahedra (see shdda/fit.h, docs/FIT.md). */
#include <errno.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>
#include <hdf5.h>
#include <zlib.h>
#include "shdda/fit.h"

sh_volume *sh_volume_alloc(int nx, int ny, int nz)
{
    if (nx < 1 || ny < 1 || nz < 1)
        return NULL;
    sh_volume *v = calloc(1, sizeof *v);
    if (!v)
        return NULL;
    v->nx = nx;
    v->ny = ny;
    v->nz = nz;
    for (int e = 0; e < 3; e++)
        v->spacing[e] = 1;
    v->val = calloc((size_t)nx * ny * nz, sizeof *v->val);
    if (!v->val) {
        free(v);
        return NULL;
    }
    return v;
}

void sh_volume_free(sh_volume *v)
{
    if (!v)
        return;
    free(v->val);
    free(v);
}

static const char *vox_names[] = {"uint8", "uint16", "int16", "uint32",
                                  "int32", "float32", "float64"};
static const int vox_size[] = {1, 2, 2, 4, 4, 4, 8};

int sh_vox_type_id(const char *name)
{
    for (int i = 0; i < 7; i++)
        if (name && strcmp(name, vox_names[i]) == 0)
            return i;
    return -1;
}

static double decode(const unsigned char *p, int type, int be)
{
    unsigned char b[8];
    int n = vox_size[type];
    for (int i = 0; i < n; i++)
        b[i] = be ? p[n - 1 - i] : p[i];
    switch (type) {
    case SH_VOX_U8: return b[0];
    case SH_VOX_U16: { uint16_t v; memcpy(&v, b, 2); return v; }
    case SH_VOX_I16: { int16_t v; memcpy(&v, b, 2); return v; }
    case SH_VOX_U32: { uint32_t v; memcpy(&v, b, 4); return v; }
    case SH_VOX_I32: { int32_t v; memcpy(&v, b, 4); return v; }
    case SH_VOX_F32: { float v; memcpy(&v, b, 4); return v; }
    default: { double v; memcpy(&v, b, 8); return v; }
    }
}

int sh_volume_read_raw(const char *path, const int dims[3], int type,
                       int big_endian, long header, sh_volume **out,
                       sh_status *st)
{
    *out = NULL;
    if (type < 0 || type > SH_VOX_F64)
        return sh_status_set(st, SH_EUSAGE, "unknown voxel type %d", type);
    if (dims[0] < 1 || dims[1] < 1 || dims[2] < 1)
        return sh_status_set(st, SH_EUSAGE, "dimensions %d x %d x %d",
                             dims[0], dims[1], dims[2]);
    struct stat sb;
    if (stat(path, &sb) != 0)
        return sh_status_set(st, SH_EIO, "%s: cannot open: %s", path, strerror(errno));
    size_t nvox = (size_t)dims[0] * dims[1] * dims[2];
    size_t need = (size_t)header + nvox * vox_size[type];
    if ((size_t)sb.st_size != need)
        return sh_status_set(st, SH_EFORMAT, "%s: size %lld bytes, but %d x "
                             "%d x %d %s voxels%s need %zu", path,
                             (long long)sb.st_size, dims[0], dims[1], dims[2],
                             vox_names[type], header ? " + header" : "", need);
    FILE *f = fopen(path, "rb");
    if (!f)
        return sh_status_set(st, SH_EIO, "%s: cannot open: %s", path, strerror(errno));
    sh_volume *v = sh_volume_alloc(dims[0], dims[1], dims[2]);
    unsigned char *buf = malloc(1 << 16);
    if (!v || !buf) {
        fclose(f);
        sh_volume_free(v);
        free(buf);
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    }
    int rc = SH_OK;
    if (fseek(f, header, SEEK_SET) != 0)
        rc = sh_status_set(st, SH_EIO, "%s: seek failed", path);
    size_t per = (1 << 16) / vox_size[type], done = 0;
    while (rc == SH_OK && done < nvox) {
        size_t k = nvox - done < per ? nvox - done : per;
        if (fread(buf, vox_size[type], k, f) != k) {
            rc = sh_status_set(st, SH_EIO, "%s: read error", path);
            break;
        }
        for (size_t i = 0; i < k; i++) {
            double x = decode(buf + i * vox_size[type], type, big_endian);
            if (!isfinite(x)) {
                rc = sh_status_set(st, SH_EINVAL, "%s: voxel %zu is not "
                                   "finite", path, done + i);
                break;
            }
            v->val[done + i] = (float)x;
        }
        done += k;
    }
    fclose(f);
    free(buf);
    if (rc) {
        sh_volume_free(v);
        return rc;
    }
    *out = v;
    sh_status_clear(st);
    return SH_OK;
}

typedef struct find3 { char name[256]; int count; } find3;
static herr_t visit3(hid_t o, const char *name, const H5O_info_t *info,
                     void *data)
{
    find3 *f = data;
    if (info->type != H5O_TYPE_DATASET)
        return 0;
    hid_t d = H5Dopen2(o, name, H5P_DEFAULT);
    if (d < 0)
        return 0;
    hid_t s = H5Dget_space(d);
    if (H5Sget_simple_extent_ndims(s) == 3) {
        if (f->count++ == 0)
            snprintf(f->name, sizeof f->name, "%s", name);
    }
    H5Sclose(s);
    H5Dclose(d);
    return 0;
}

int sh_volume_read_h5(const char *path, const char *dataset,
                      sh_volume **out, sh_status *st)
{
    sh_init();
    *out = NULL;
    if (access(path, R_OK) != 0)
        return sh_status_set(st, SH_EIO, "%s: cannot open: %s", path, strerror(errno));
    if (H5Fis_hdf5(path) <= 0)
        return sh_status_set(st, SH_EFORMAT, "%s: not an HDF5 file", path);
    hid_t f = H5Fopen(path, H5F_ACC_RDONLY, H5P_DEFAULT);
    if (f < 0)
        return sh_status_set(st, SH_EFORMAT, "%s: cannot open as HDF5", path);
    find3 fd = {"", 0};
    if (!dataset) {
        H5Ovisit(f, H5_INDEX_NAME, H5_ITER_NATIVE, visit3, &fd);
        if (fd.count != 1) {
            H5Fclose(f);
            return sh_status_set(st, SH_EFORMAT, "%s: %d rank-3 datasets; "
                                 "name one with --dataset", path, fd.count);
        }
        dataset = fd.name;
    }
    hid_t d = H5Dopen2(f, dataset, H5P_DEFAULT);
    if (d < 0) {
        H5Fclose(f);
        return sh_status_set(st, SH_EFORMAT, "%s: no dataset '%s'", path, dataset);
    }
    hid_t s = H5Dget_space(d);
    hsize_t dims[3];
    int rank = H5Sget_simple_extent_ndims(s);
    int rc = SH_OK;
    sh_volume *v = NULL;
    hid_t ty = H5Dget_type(d);
    H5T_class_t cl = H5Tget_class(ty);
    H5Tclose(ty);
    if (rank != 3) {
        rc = sh_status_set(st, SH_EFORMAT, "%s: dataset '%s' has rank %d, "
                           "expected 3 (z, y, x)", path, dataset, rank);
    } else if (cl != H5T_INTEGER && cl != H5T_FLOAT) {
        rc = sh_status_set(st, SH_EFORMAT, "%s: dataset '%s' is not numeric",
                           path, dataset);
    } else {
        H5Sget_simple_extent_dims(s, dims, NULL);
        if (dims[0] > 100000 || dims[1] > 100000 || dims[2] > 100000 ||
            !(v = sh_volume_alloc((int)dims[2], (int)dims[1], (int)dims[0])))
            rc = sh_status_set(st, SH_ENOMEM, "%s: cannot hold %llu x %llu x "
                               "%llu voxels", path, (unsigned long long)dims[2],
                               (unsigned long long)dims[1], (unsigned long long)dims[0]);
        else if (H5Dread(d, H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, v->val) < 0)
            rc = sh_status_set(st, SH_EFORMAT, "%s: cannot read '%s'", path, dataset);
        else
            for (size_t i = 0; i < (size_t)v->nx * v->ny * v->nz; i++)
                if (!isfinite(v->val[i])) {
                    rc = sh_status_set(st, SH_EINVAL, "%s: '%s': voxel %zu is "
                                       "not finite", path, dataset, i);
                    break;
                }
    }
    H5Sclose(s);
    H5Dclose(d);
    H5Fclose(f);
    if (rc) {
        sh_volume_free(v);
        return rc;
    }
    *out = v;
    sh_status_clear(st);
    return SH_OK;
}

/* ---- TIFF ---------------------------------------------------------------*/

static uint32_t tget(const unsigned char *p, int n, int be)
{
    uint32_t v = 0;
    for (int i = 0; i < n; i++)
        v |= (uint32_t)p[be ? n - 1 - i : i] << (8 * i);
    return v;
}

/* value i of an IFD entry (types 3 SHORT, 4 LONG) */
static int tiff_vals(const unsigned char *buf, size_t len, const unsigned char *ent,
                     int be, uint32_t *out, uint32_t max, uint32_t *count)
{
    uint32_t type = tget(ent + 2, 2, be), cnt = tget(ent + 4, 4, be);
    int sz = type == 3 ? 2 : type == 4 ? 4 : type == 1 ? 1 : 0;
    if (!sz)
        return -1;
    const unsigned char *p = ent + 8;
    if ((uint64_t)sz * cnt > 4) {
        uint32_t off = tget(ent + 8, 4, be);
        if ((uint64_t)off + (uint64_t)sz * cnt > len)
            return -1;
        p = buf + off;
    }
    *count = cnt;
    for (uint32_t i = 0; i < cnt && i < max; i++)
        out[i] = tget(p + (size_t)i * sz, sz, be);
    return 0;
}

/* ---- TIFF chunk decoders (strips or tiles) -------------------------------
 * Each returns the number of bytes written to out (at most cap), or -1 on
 * corrupt data. */

/* PackBits (compression 32773) */
static long unpackbits(const unsigned char *in, size_t n, unsigned char *out,
                       size_t cap)
{
    size_t i = 0, o = 0;
    while (i < n && o < cap) {
        int c = (signed char)in[i++];
        if (c >= 0) {
            size_t k = (size_t)c + 1;
            if (i + k > n || o + k > cap)
                return -1;
            memcpy(out + o, in + i, k);
            i += k;
            o += k;
        } else if (c != -128) {
            size_t k = (size_t)(1 - c);
            if (i >= n || o + k > cap)
                return -1;
            memset(out + o, in[i++], k);
            o += k;
        }
    }
    return (long)o;
}

/* LZW (compression 5), TIFF 6.0 flavour: MSB-first codes of 9-12 bits,
 * Clear 256, EOI 257, early change (the width grows one code early). */
static long unlzw(const unsigned char *in, size_t n, unsigned char *out,
                  size_t cap)
{
    enum { MAXC = 4096 };
    static __thread unsigned short prefix[MAXC];
    static __thread unsigned char suffix[MAXC], first[MAXC];
    static __thread unsigned short length[MAXC];
    for (int i = 0; i < 256; i++) {
        prefix[i] = 0xffff;
        suffix[i] = first[i] = (unsigned char)i;
        length[i] = 1;
    }
    size_t o = 0, bitpos = 0, nbits = 8 * n;
    int width = 9, next = 258, old = -1;
    while (bitpos + (size_t)width <= nbits) {
        int code = 0;
        for (int b = 0; b < width; b++, bitpos++)
            code = code << 1 | (in[bitpos >> 3] >> (7 - (bitpos & 7)) & 1);
        if (code == 257)
            break;
        if (code == 256) {
            width = 9;
            next = 258;
            old = -1;
            continue;
        }
        int emit;
        if (code < next && (code < 256 || code >= 258))
            emit = code;
        else if (code == next && old >= 0)
            emit = -1;               /* KwKwK: old's string + its first */
        else
            return -1;
        if (old >= 0 && next < MAXC) {
            prefix[next] = (unsigned short)old;
            first[next] = first[old];
            suffix[next] = emit >= 0 ? first[emit] : first[old];
            length[next] = (unsigned short)(length[old] + 1);
            next++;
        }
        int c = emit >= 0 ? emit : next - 1;
        size_t L = length[c];
        if (o + L > cap)
            return -1;
        for (size_t k = L; k-- > 0;) {
            out[o + k] = suffix[c];
            c = prefix[c];
        }
        o += L;
        old = emit >= 0 ? emit : next - 1;
        if (next + 1 >= (1 << width) && width < 12)
            width++;
    }
    return (long)o;
}

/* Deflate (compression 8 and 32946), zlib stream */
static long uninflate(const unsigned char *in, size_t n, unsigned char *out,
                      size_t cap)
{
    z_stream z;
    memset(&z, 0, sizeof z);
    if (inflateInit(&z) != Z_OK)
        return -1;
    z.next_in = (unsigned char *)in;
    z.avail_in = (uInt)n;
    z.next_out = out;
    z.avail_out = (uInt)cap;
    int r = inflate(&z, Z_FINISH);
    long got = (long)(cap - z.avail_out);
    inflateEnd(&z);
    return r == Z_STREAM_END || r == Z_OK || r == Z_BUF_ERROR ? got : -1;
}

int sh_volume_read_tiff(const char *path, sh_volume **out, sh_status *st)
{
    *out = NULL;
    FILE *f = fopen(path, "rb");
    if (!f)
        return sh_status_set(st, SH_EIO, "%s: cannot open: %s", path, strerror(errno));
    fseek(f, 0, SEEK_END);
    long flen = ftell(f);
    fseek(f, 0, SEEK_SET);
    if (flen < 8) {
        fclose(f);
        return sh_status_set(st, SH_EFORMAT, "%s: not a TIFF file (too short)", path);
    }
    unsigned char *buf = malloc((size_t)flen);
    if (!buf || fread(buf, 1, (size_t)flen, f) != (size_t)flen) {
        fclose(f);
        free(buf);
        return sh_status_set(st, SH_EIO, "%s: read error", path);
    }
    fclose(f);
    size_t len = (size_t)flen;
    int be;
    if (buf[0] == 'I' && buf[1] == 'I')
        be = 0;
    else if (buf[0] == 'M' && buf[1] == 'M')
        be = 1;
    else {
        free(buf);
        return sh_status_set(st, SH_EFORMAT, "%s: not a TIFF file", path);
    }
    if (tget(buf + 2, 2, be) != 42) {
        free(buf);
        return sh_status_set(st, SH_EFORMAT, "%s: not a classic TIFF file "
                             "(BigTIFF is not supported)", path);
    }
    uint32_t ifd = tget(buf + 4, 4, be);
    int W = -1, H = -1, pages = 0, cap = 0, rc = SH_OK;
    float *val = NULL;
    while (ifd && rc == SH_OK) {
        if ((uint64_t)ifd + 2 > len) {
            rc = sh_status_set(st, SH_EFORMAT, "%s: IFD offset %u beyond the end", path, ifd);
            break;
        }
        uint32_t ne = tget(buf + ifd, 2, be);
        if ((uint64_t)ifd + 2 + 12ull * ne + 4 > len) {
            rc = sh_status_set(st, SH_EFORMAT, "%s: truncated IFD", path);
            break;
        }
        uint32_t w = 0, h = 0, bps = 1, comp = 1, spp = 1, rps = 0xffffffff, fmt = 1;
        uint32_t tw = 0, tl = 0, pred = 1, planar = 1;
        uint32_t *so = NULL, *sbc = NULL, nso = 0, nsbc = 0;
        int tiled = 0;
        for (uint32_t e = 0; e < ne; e++) {
            const unsigned char *ent = buf + ifd + 2 + 12 * e;
            uint32_t tag = tget(ent, 2, be), tmp[4], cnt = 0;
            switch (tag) {
            case 256: if (!tiff_vals(buf, len, ent, be, tmp, 1, &cnt)) w = tmp[0]; break;
            case 257: if (!tiff_vals(buf, len, ent, be, tmp, 1, &cnt)) h = tmp[0]; break;
            case 258: if (!tiff_vals(buf, len, ent, be, tmp, 1, &cnt)) bps = tmp[0]; break;
            case 259: if (!tiff_vals(buf, len, ent, be, tmp, 1, &cnt)) comp = tmp[0]; break;
            case 277: if (!tiff_vals(buf, len, ent, be, tmp, 1, &cnt)) spp = tmp[0]; break;
            case 278: if (!tiff_vals(buf, len, ent, be, tmp, 1, &cnt)) rps = tmp[0]; break;
            case 339: if (!tiff_vals(buf, len, ent, be, tmp, 1, &cnt)) fmt = tmp[0]; break;
            case 284: if (!tiff_vals(buf, len, ent, be, tmp, 1, &cnt)) planar = tmp[0]; break;
            case 317: if (!tiff_vals(buf, len, ent, be, tmp, 1, &cnt)) pred = tmp[0]; break;
            case 322: if (!tiff_vals(buf, len, ent, be, tmp, 1, &cnt)) tw = tmp[0]; tiled = 1; break;
            case 323: if (!tiff_vals(buf, len, ent, be, tmp, 1, &cnt)) tl = tmp[0]; tiled = 1; break;
            case 273: case 279: case 324: case 325: {
                uint32_t c = tget(ent + 4, 4, be);
                if ((uint64_t)c > len / 2)   /* each value takes >= 2 bytes */
                    break;
                uint32_t *arr = malloc((c ? c : 1) * sizeof *arr);
                if (!arr || tiff_vals(buf, len, ent, be, arr, c, &cnt)) {
                    free(arr);
                    break;
                }
                if (tag == 273 || tag == 324) { free(so); so = arr; nso = c; }
                else { free(sbc); sbc = arr; nsbc = c; }
                break;
            }
            }
        }
        const char *why = NULL;
        if (comp != 1 && comp != 5 && comp != 8 && comp != 32946 && comp != 32773)
            why = "unsupported compression (none, LZW, Deflate and PackBits are read)";
        else if (spp != 1) why = "not a grey image (samples per pixel != 1)";
        else if (planar != 1 && planar != 2) why = "bad planar configuration";
        else if (pred != 1 && pred != 2) why = "unsupported predictor (only horizontal differencing)";
        else if (pred == 2 && fmt == 3) why = "horizontal predictor on float samples";
        else if (tiled && (!tw || !tl || tw > 65536 || tl > 65536)) why = "bad tile size";
        else if (w > (1u << 20) || h > (1u << 20) || (uint64_t)w * h > (1ull << 31))
            why = "page larger than 2^31 pixels";
        else if (bps != 8 && bps != 16 && bps != 32) why = "bits per sample not 8, 16 or 32";
        else if (fmt == 3 && bps != 32) why = "float samples must be 32-bit";
        else if (!w || !h || !so || !sbc || nso != nsbc) why = "missing size or strip tags";
        else if (W >= 0 && ((int)w != W || (int)h != H)) why = "pages of different sizes";
        if (!why) {
            /* no supported coding expands more than ~2700:1 (LZW's longest
             * string per 12-bit code; Deflate ~1032:1), so a page claiming
             * more pixels than that is corrupt (checked before allocating) */
            uint64_t coded = 0;
            for (uint32_t s = 0; s < nsbc; s++)
                coded += sbc[s];
            if ((uint64_t)w * h * (bps / 8) > 4096 * coded + 65536)
                why = "more pixels than its data can hold";
        }
        if (why) {
            rc = sh_status_set(st, SH_EFORMAT, "%s: page %d: %s", path, pages + 1, why);
        } else {
            W = (int)w;
            H = (int)h;
            if (pages == cap) {
                /* first guess: as many pages as this page's bytes fit in
                 * the file (not more than 64), then doubling */
                int guess = (int)(len / ((size_t)W * H * (bps / 8) + 1)) + 1;
                cap = cap ? 2 * cap : guess < 64 ? guess : 64;
                float *nv = realloc(val, (size_t)cap * W * H * sizeof *nv);
                if (!nv) {
                    rc = sh_status_set(st, SH_ENOMEM, "out of memory");
                    goto page_done;
                }
                val = nv;
            }
            float *pg = val + (size_t)pages * W * H;
            const size_t bpp = bps / 8, need = (size_t)W * H;
            /* chunk geometry: strips are W x rps, tiles tw x tl (padded) */
            const uint32_t cw = tiled ? tw : w;
            const uint32_t ch = tiled ? tl : (rps && rps < h ? rps : h);
            const uint32_t across = (w + cw - 1) / cw, down = (h + ch - 1) / ch;
            const size_t csize = (size_t)cw * ch * bpp;
            size_t got = 0;
            unsigned char *chunk = comp == 1 ? NULL : malloc(csize ? csize : 1);
            if (comp != 1 && !chunk) {
                rc = sh_status_set(st, SH_ENOMEM, "out of memory");
                goto page_done;
            }
            if ((uint64_t)across * down > nso)
                rc = sh_status_set(st, SH_EFORMAT, "%s: page %d: %u %s for %u",
                                   path, pages + 1, nso, tiled ? "tiles" : "strips",
                                   across * down);

            for (uint32_t s = 0; rc == SH_OK && s < across * down; s++) {
                if ((uint64_t)so[s] + sbc[s] > len) {
                    rc = sh_status_set(st, SH_EFORMAT, "%s: page %d: %s beyond "
                                       "the end of the file", path, pages + 1,
                                       tiled ? "tile" : "strip");
                    break;
                }
                const uint32_t x0 = (s % across) * cw, y0 = (s / across) * ch;
                const uint32_t rows = y0 + ch <= h ? ch : h - y0;
                /* a strip holds only its rows; a tile always tw x tl */
                const size_t want = tiled ? csize : (size_t)cw * rows * bpp;
                const unsigned char *src = buf + so[s];
                long n = (long)sbc[s];
                if (comp == 5)
                    n = unlzw(src, sbc[s], chunk, want);
                else if (comp == 8 || comp == 32946)
                    n = uninflate(src, sbc[s], chunk, want);
                else if (comp == 32773)
                    n = unpackbits(src, sbc[s], chunk, want);
                if (comp != 1)
                    src = chunk;
                if (n < 0 || (size_t)n < want) {
                    rc = sh_status_set(st, SH_EFORMAT, "%s: page %d: %s %u is "
                                       "corrupt or short (%ld of %zu bytes)", path,
                                       pages + 1, tiled ? "tile" : "strip", s + 1,
                                       n < 0 ? 0L : n, want);
                    break;
                }
                if (pred == 2) {
                    /* horizontal differencing, per row of the chunk; the
                     * chunk's bytes are copied first when uncompressed */
                    if (comp == 1) {
                        if (!chunk && !(chunk = malloc(csize ? csize : 1))) {
                            rc = sh_status_set(st, SH_ENOMEM, "out of memory");
                            break;
                        }
                        memcpy(chunk, src, want);
                        src = chunk;
                    }
                    for (uint32_t r = 0; r < rows; r++) {
                        unsigned char *row = chunk + (size_t)r * cw * bpp;
                        uint32_t prev = tget(row, (int)bpp, be);
                        for (uint32_t i = 1; i < cw; i++) {
                            uint32_t cur = tget(row + i * bpp, (int)bpp, be) + prev;
                            if (bpp == 1) cur &= 0xff;
                            else if (bpp == 2) cur &= 0xffff;
                            for (size_t k = 0; k < bpp; k++)
                                row[i * bpp + k] = (unsigned char)(be ? cur >> (8 * (bpp - 1 - k))
                                                                      : cur >> (8 * k));
                            prev = cur;
                        }
                    }
                }
                for (uint32_t r = 0; r < rows; r++)
                    for (uint32_t i = 0; i < cw && x0 + i < w; i++) {
                        uint32_t raw = tget(src + ((size_t)r * cw + i) * bpp, (int)bpp, be);
                        double x;
                        if (fmt == 3) {
                            float fl;
                            memcpy(&fl, &raw, 4);
                            x = fl;
                        } else if (fmt == 2)
                            x = bps == 8 ? (int8_t)raw : bps == 16 ? (int16_t)raw : (int32_t)raw;
                        else
                            x = raw;
                        pg[(size_t)(y0 + r) * W + x0 + i] = (float)x;
                        got++;
                    }
            }
            free(chunk);
            if (rc == SH_OK && got < need)
                rc = sh_status_set(st, SH_EFORMAT, "%s: page %d: %zu of %zu "
                                   "pixels present", path, pages + 1, got, need);
            pages++;
        }
page_done:
        free(so);
        free(sbc);
        ifd = tget(buf + ifd + 2 + 12 * ne, 4, be);
        if (pages > 100000)
            break;
    }
    free(buf);
    if (rc == SH_OK && pages == 0)
        rc = sh_status_set(st, SH_EFORMAT, "%s: no image page", path);
    if (rc) {
        free(val);
        return rc;
    }
    sh_volume *v = calloc(1, sizeof *v);
    if (!v) {
        free(val);
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    }
    v->nx = W;
    v->ny = H;
    v->nz = pages;
    for (int e = 0; e < 3; e++)
        v->spacing[e] = 1;
    v->val = val;
    *out = v;
    sh_status_clear(st);
    return SH_OK;
}

static void put16(FILE *f, unsigned v) { fputc(v & 255, f); fputc(v >> 8 & 255, f); }
static void put32(FILE *f, uint32_t v) { put16(f, v & 0xffff); put16(f, v >> 16); }

int sh_volume_write_tiff(const char *path, const sh_volume *v, int bits,
                         sh_status *st)
{
    if (bits != 8 && bits != 16)
        return sh_status_set(st, SH_EUSAGE, "TIFF writer: %d bits (8 or 16)", bits);
    char tmp[4096];
    snprintf(tmp, sizeof tmp, "%s.tmp.%ld", path, (long)getpid());
    FILE *f = fopen(tmp, "wb");
    if (!f)
        return sh_status_set(st, SH_EIO, "%s: cannot create: %s", path, strerror(errno));
    size_t page = (size_t)v->nx * v->ny * (bits / 8);
    const int ne = 9;
    size_t ifdsz = 2 + 12 * ne + 4;
    fputs("II", f);
    put16(f, 42);
    put32(f, 8);
    uint32_t off = 8;
    for (int z = 0; z < v->nz; z++) {
        uint32_t data = off + (uint32_t)ifdsz;
        uint32_t next = z + 1 < v->nz ? data + (uint32_t)page : 0;
        put16(f, ne);
        const uint32_t tags[9][3] = {
            {256, 4, (uint32_t)v->nx}, {257, 4, (uint32_t)v->ny}, {258, 3, (uint32_t)bits},
            {259, 3, 1}, {262, 3, 1}, {273, 4, data}, {277, 3, 1},
            {278, 4, (uint32_t)v->ny}, {279, 4, (uint32_t)page}};
        for (int e = 0; e < ne; e++) {
            put16(f, tags[e][0]);
            put16(f, tags[e][1]);
            put32(f, 1);
            if (tags[e][1] == 3) {
                put16(f, tags[e][2]);
                put16(f, 0);
            } else
                put32(f, tags[e][2]);
        }
        put32(f, next);
        const float *p = v->val + (size_t)z * v->nx * v->ny;
        for (size_t i = 0; i < (size_t)v->nx * v->ny; i++) {
            double x = p[i];
            double mx = bits == 8 ? 255 : 65535;
            x = x < 0 ? 0 : x > mx ? mx : x;
            unsigned u = (unsigned)lround(x);
            if (bits == 8)
                fputc((int)u, f);
            else
                put16(f, u);
        }
        off = data + (uint32_t)page;
    }
    int bad = ferror(f) != 0;
    if (fclose(f) != 0)
        bad = 1;
    if (bad || rename(tmp, path) != 0) {
        unlink(tmp);
        return sh_status_set(st, SH_EIO, "%s: write error", path);
    }
    sh_status_clear(st);
    return SH_OK;
}

/* ---- segmentation ------------------------------------------------------------*/

void sh_voxel_opts_default(sh_voxel_opts *o)
{
    memset(o, 0, sizeof *o);
    o->threshold = NAN;
    o->connectivity = 6;
    o->all = 0;
    o->min_fraction = 0.01;
    o->min_voxels = 8;
    o->fill_voids = 1;
    o->split = 1;
    o->split_ratio = 0.5;
    o->sigma = -1;
    o->grey_volume = 1;
}

/* neighbour offsets for connectivity 6/18/26 */
static int neigh(int conn, int d[26][3])
{
    int n = 0;
    for (int z = -1; z <= 1; z++)
        for (int y = -1; y <= 1; y++)
            for (int x = -1; x <= 1; x++) {
                int s = abs(x) + abs(y) + abs(z);
                if (s == 0 || (conn == 6 && s > 1) || (conn == 18 && s > 2))
                    continue;
                d[n][0] = x;
                d[n][1] = y;
                d[n][2] = z;
                n++;
            }
    return n;
}

/* Label the voxels with mask[i] == want, conn-connected.  lab[i] = 1..n, 0
 * elsewhere; sizes[l] (malloc'ed, index 0 unused).  Returns n or -1. */
static int label(const unsigned char *mask, unsigned char want, int nx, int ny,
                 int nz, int conn, int *lab, long long **sizes, int *touch)
{
    int d[26][3], nn = neigh(conn, d);
    size_t N = (size_t)nx * ny * nz;
    int *queue = malloc(N * sizeof *queue);
    long long *sz = malloc(1024 * sizeof *sz);
    int cap = 1024, n = 0;
    if (!queue || !sz) {
        free(queue);
        free(sz);
        return -1;
    }
    memset(lab, 0, N * sizeof *lab);
    for (size_t s = 0; s < N; s++) {
        if (mask[s] != want || lab[s])
            continue;
        if (++n >= cap) {
            cap *= 2;
            long long *ns = realloc(sz, (size_t)cap * sizeof *ns);
            int *nt = touch ? NULL : NULL;
            (void)nt;
            if (!ns) {
                free(queue);
                free(sz);
                return -1;
            }
            sz = ns;
        }
        sz[n] = 0;
        size_t qh = 0, qt = 0;
        queue[qt++] = (int)s;
        lab[s] = n;
        while (qh < qt) {
            size_t p = (size_t)queue[qh++];
            sz[n]++;
            int x = (int)(p % nx), y = (int)(p / nx % ny), z = (int)(p / ((size_t)nx * ny));
            for (int k = 0; k < nn; k++) {
                int a = x + d[k][0], b = y + d[k][1], c = z + d[k][2];
                if (a < 0 || b < 0 || c < 0 || a >= nx || b >= ny || c >= nz)
                    continue;
                size_t q = ((size_t)c * ny + b) * nx + a;
                if (mask[q] == want && !lab[q]) {
                    lab[q] = n;
                    queue[qt++] = (int)q;
                }
            }
        }
    }
    free(queue);
    *sizes = sz;
    return n;
}

static double otsu(const float *v, size_t n, float lo, float hi)
{
    enum { NB = 256 };
    double hist[NB] = {0};
    for (size_t i = 0; i < n; i++) {
        int b = (int)((v[i] - lo) / (hi - lo) * (NB - 1) + 0.5);
        hist[b < 0 ? 0 : b >= NB ? NB - 1 : b]++;
    }
    double sum = 0, sumB = 0, wB = 0, best = -1;
    int bt = NB / 2;
    for (int i = 0; i < NB; i++)
        sum += i * hist[i];
    for (int i = 0; i < NB; i++) {
        wB += hist[i];
        if (wB == 0)
            continue;
        double wF = (double)n - wB;
        if (wF == 0)
            break;
        sumB += i * hist[i];
        double mB = sumB / wB, mF = (sum - sumB) / wF;
        double bv = wB * wF * (mB - mF) * (mB - mF);
        if (bv > best) {
            best = bv;
            bt = i;
        }
    }
    return lo + (bt + 0.5) / (NB - 1) * (hi - lo);
}

/* m (fx*fy*fz) := 1 where a voxel lies within Chebyshev distance r of a
 * voxel with src != 0 (separable max filter along x, y, z). */
static int dilate(const unsigned char *src, int fx, int fy, int fz, int r,
                  unsigned char *m)
{
    size_t N = (size_t)fx * fy * fz;
    unsigned char *t = malloc(N);
    if (!t)
        return -1;
    memcpy(m, src, N);
    const int dim[3] = {fx, fy, fz};
    const size_t str[3] = {1, (size_t)fx, (size_t)fx * fy};
    for (int a = 0; a < 3; a++) {
        memcpy(t, m, N);
        for (size_t i = 0; i < N; i++) {
            int c = (int)(i / str[a] % (size_t)dim[a]);
            unsigned char v = 0;
            for (int d = -r; d <= r && !v; d++)
                if (c + d >= 0 && c + d < dim[a])
                    v = t[(size_t)((ptrdiff_t)i + (ptrdiff_t)d * (ptrdiff_t)str[a])];
            m[i] = v;
        }
    }
    free(t);
    return 0;
}

/* k-th smallest of a[0..n-1] (Hoare's selection; a is reordered) */
static float select_k(float *a, size_t n, size_t k)
{
    size_t l = 0, r = n - 1;
    while (l < r) {
        float p = a[l + (r - l) / 2];
        size_t i = l, j = r;
        while (i <= j) {
            while (a[i] < p) i++;
            while (a[j] > p) j--;
            if (i <= j) {
                float t = a[i];
                a[i] = a[j];
                a[j] = t;
                i++;
                if (j == 0)
                    break;
                j--;
            }
        }
        if (k <= j)
            r = j;
        else if (k >= i)
            l = i;
        else
            break;
    }
    return a[k];
}

/* Background and grain plateau levels of a grey image: the median value
 * of the voxels farther than PL_R = 3 voxels (Chebyshev) from every
 * foreground voxel, and the mean of the foreground voxels farther than
 * PL_RI = 2 (1 if fewer than 64 such voxels) from every background voxel.
 * Away from the boundary the scanner's blur has no effect; the background
 * median is unbiased for symmetric noise and ignores a minority of odd
 * voxels (a zero frame, the outside of a circular field of view); the
 * interior is smaller and has no such outliers, so its mean (half the
 * variance of a median) is used.  Class means, medians or modes over all voxels are biased by the
 * partial-volume voxels between the plateaus (small grains) or by flat
 * noise.  NAN when a class has no such voxel. */
static int plateau_levels(const float *v, const unsigned char *fg, int nx,
                          int ny, int nz, double *bg_level, double *fg_level)
{
    enum { PL_R = 3, PL_RI = 2 };
    size_t N = (size_t)nx * ny * nz;
    unsigned char *near_fg = malloc(N), *bgm = malloc(N), *near_bg = malloc(N);
    float *buf = malloc(N * sizeof *buf);
    int rc = -1;
    if (!near_fg || !bgm || !near_bg || !buf)
        goto out;
    for (size_t i = 0; i < N; i++)
        bgm[i] = !fg[i];
    if (dilate(fg, nx, ny, nz, PL_R, near_fg) || dilate(bgm, nx, ny, nz, PL_RI, near_bg))
        goto out;
    size_t nb = 0, nf = 0;
    for (size_t i = 0; i < N; i++)
        if (!near_fg[i])
            buf[nb++] = v[i];
    *bg_level = nb ? select_k(buf, nb, nb / 2) : NAN;
    for (size_t i = 0; i < N; i++)
        if (!near_bg[i])
            buf[nf++] = v[i];
    if (nf < 64) {
        /* a thin grain: the voxels one step from the background */
        nf = 0;
        if (dilate(bgm, nx, ny, nz, 1, near_bg))
            goto out;
        for (size_t i = 0; i < N; i++)
            if (!near_bg[i])
                buf[nf++] = v[i];
    }
    double sf = 0;
    for (size_t i = 0; i < nf; i++)
        sf += buf[i];
    *fg_level = nf ? sf / (double)nf : NAN;
    rc = 0;
out:
    free(near_fg);
    free(bgm);
    free(near_bg);
    free(buf);
    return rc;
}

/* Secant iterations on the monotone enclosed volume V(iso) (inside is
 * f > iso, so V falls as iso rises) for the level whose marching-tets
 * surface encloses target (index units^3), starting at the surface *m made
 * at iso0 and a second level iso0 + step; iso stays in [ilo, ihi].  *m is
 * replaced by the best surface. */
static int iso_for_volume(const float *f, int fx, int fy, int fz,
                          double target, double iso0, double step,
                          double ilo, double ihi, sh_mesh **m, double *iso_out,
                          sh_status *st)
{
    double V, V0;
    sh_mesh_props(*m, &V, NULL, NULL);
    V0 = V;
    double iso1 = iso0 + step;
    *iso_out = iso0;
    for (int it = 0; it < 8 && fabs(V / target - 1) > 1e-4; it++) {
        sh_mesh *m2 = sh_mesh_alloc((*m)->nv, (*m)->nt);
        if (!m2)
            return sh_status_set(st, SH_ENOMEM, "out of memory");
        int rc = sh_marching_tets(f, fx, fy, fz, iso1, m2, st);
        if (rc) {
            sh_mesh_free(m2);
            return rc;
        }
        double V1;
        sh_mesh_props(m2, &V1, NULL, NULL);
        if (m2->nt == 0 || !(iso1 > ilo && iso1 < ihi)) {
            sh_mesh_free(m2);
            break;
        }
        sh_mesh_free(*m);
        *m = m2;
        V = V1;
        *iso_out = iso1;
        double iso2 = V1 != V0 ? iso1 + (target - V1) * (iso1 - iso0) / (V1 - V0)
                               : iso1;
        iso0 = iso1;
        V0 = V1;
        double a = ilo + 0.05 * (ihi - ilo), b = ihi - 0.05 * (ihi - ilo);
        if (iso2 < a) iso2 = a;
        if (iso2 > b) iso2 = b;
        if (iso2 == iso1)
            break;
        iso1 = iso2;
    }
    return SH_OK;
}

/* 3-4-5 chamfer distance inside mask (box of size bx*by*bz), in units of
 * 1/3 voxel; 0 outside. */
static void chamfer(const unsigned char *m, int bx, int by, int bz, int *dt)
{
    size_t N = (size_t)bx * by * bz;
    const int BIG = 1 << 28;
    for (size_t i = 0; i < N; i++)
        dt[i] = m[i] ? BIG : 0;
    for (int pass = 0; pass < 2; pass++) {
        int s = pass ? -1 : 1;
        int z0 = pass ? bz - 1 : 0, y0 = pass ? by - 1 : 0, x0 = pass ? bx - 1 : 0;
        for (int z = z0; z >= 0 && z < bz; z += s)
            for (int y = y0; y >= 0 && y < by; y += s)
                for (int x = x0; x >= 0 && x < bx; x += s) {
                    size_t p = ((size_t)z * by + y) * bx + x;
                    if (!dt[p])
                        continue;
                    int best = dt[p];
                    /* half neighbourhood already visited in this pass */
                    for (int dz = -1; dz <= 0; dz++)
                        for (int dy = -1; dy <= 1; dy++)
                            for (int dx = -1; dx <= 1; dx++) {
                                if (dz == 0 && (dy > 0 || (dy == 0 && dx >= 0)))
                                    continue;
                                int a = x + s * dx, b = y + s * dy, c = z + s * dz;
                                int w = abs(dx) + abs(dy) + abs(dz);
                                int cost = w == 1 ? 3 : w == 2 ? 4 : 5;
                                int v;
                                if (a < 0 || b < 0 || c < 0 || a >= bx || b >= by || c >= bz)
                                    v = 0;
                                else
                                    v = dt[((size_t)c * by + b) * bx + a];
                                if (v + cost < best)
                                    best = v + cost;
                            }
                    dt[p] = best;
                }
    }
}

typedef struct grain {
    int box[6];             /* x0 x1 y0 y1 z0 z1 inclusive, image indices */
    unsigned char *mask;    /* box-sized */
    long long voxels;
    int voids;
    long long void_voxels;
    int touches;
    int split_from;
} grain;

/* Split a grain mask by marker watershed on the chamfer distance: seeds are
 * the components of dt > ratio * max.  Returns the number of parts (1: not
 * split) and fills part[] (box-sized, 0 outside, 1..k). */
static int split_mask(const unsigned char *m, int bx, int by, int bz,
                      double ratio, int *part)
{
    size_t N = (size_t)bx * by * bz;
    int *dt = malloc(N * sizeof *dt);
    unsigned char *seed = malloc(N);
    long long *sz = NULL;
    if (!dt || !seed) {
        free(dt);
        free(seed);
        return 1;
    }
    chamfer(m, bx, by, bz, dt);
    int mx = 0;
    for (size_t i = 0; i < N; i++)
        if (dt[i] > mx)
            mx = dt[i];
    for (size_t i = 0; i < N; i++)
        seed[i] = dt[i] > ratio * mx;
    int ns = label(seed, 1, bx, by, bz, 26, part, &sz, NULL);
    int keep = 0;
    if (ns > 1) {
        /* significant seeds: at least 2 % of the largest seed */
        long long big = 0;
        for (int l = 1; l <= ns; l++)
            if (sz[l] > big)
                big = sz[l];
        int *newl = calloc((size_t)ns + 1, sizeof *newl);
        if (newl) {
            for (int l = 1; l <= ns; l++)
                if (sz[l] * 50 >= big)
                    newl[l] = ++keep;
            for (size_t i = 0; i < N; i++)
                part[i] = part[i] ? newl[part[i]] : 0;
            free(newl);
        }
    }
    free(sz);
    if (keep < 2) {
        free(dt);
        free(seed);
        return 1;
    }
    /* priority flood from the seeds, highest distance first (bucket queue) */
    int nbk = mx + 1;
    int *head = malloc((size_t)nbk * sizeof *head), *nxt = malloc(N * sizeof *nxt);
    if (!head || !nxt) {
        free(head);
        free(nxt);
        free(dt);
        free(seed);
        return 1;
    }
    for (int b = 0; b < nbk; b++)
        head[b] = -1;
    for (size_t i = 0; i < N; i++)
        if (part[i]) {
            nxt[i] = head[dt[i]];
            head[dt[i]] = (int)i;
        }
    int d[26][3], nn = neigh(26, d);
    for (int b = nbk - 1; b >= 0; b--) {
        while (head[b] >= 0) {
            int p = head[b];
            head[b] = nxt[p];
            int x = p % bx, y = p / bx % by, z = p / (bx * by);
            for (int k = 0; k < nn; k++) {
                int a = x + d[k][0], bb = y + d[k][1], c = z + d[k][2];
                if (a < 0 || bb < 0 || c < 0 || a >= bx || bb >= by || c >= bz)
                    continue;
                int q = (c * by + bb) * bx + a;
                if (m[q] && !part[q]) {
                    part[q] = part[p];
                    int bq = dt[q] < b ? dt[q] : b;
                    nxt[q] = head[bq];
                    head[bq] = q;
                }
            }
        }
    }
    free(head);
    free(nxt);
    free(dt);
    free(seed);
    return keep;
}

/* Fill background components of the box mask that do not touch the box
 * border (connectivity complementary to conn). */
static void fill_voids(unsigned char *m, int bx, int by, int bz, int conn,
                       int *voids, long long *vvox)
{
    size_t N = (size_t)bx * by * bz;
    int *lab = malloc(N * sizeof *lab);
    long long *sz = NULL;
    *voids = 0;
    *vvox = 0;
    if (!lab)
        return;
    int bconn = conn == 6 ? 26 : 6;
    int n = label(m, 0, bx, by, bz, bconn, lab, &sz, NULL);
    if (n > 0) {
        char *border = calloc((size_t)n + 1, 1);
        if (border) {
            for (int z = 0; z < bz; z++)
                for (int y = 0; y < by; y++)
                    for (int x = 0; x < bx; x++)
                        if (x == 0 || y == 0 || z == 0 || x == bx - 1 || y == by - 1 || z == bz - 1) {
                            int l = lab[((size_t)z * by + y) * bx + x];
                            if (l)
                                border[l] = 1;
                        }
            for (int l = 1; l <= n; l++)
                if (!border[l]) {
                    (*voids)++;
                    *vvox += sz[l];
                }
            for (size_t i = 0; i < N; i++)
                if (lab[i] && !border[lab[i]])
                    m[i] = 1;
            free(border);
        }
    }
    free(sz);
    free(lab);
}

/* separable Gaussian, sigma in voxels, in place on a float box */
static int gauss_blur(float *f, int bx, int by, int bz, double sigma)
{
    if (!(sigma > 0))
        return 0;
    int R = (int)ceil(3 * sigma);
    double *k = malloc((2 * (size_t)R + 1) * sizeof *k);
    int L = bx > by ? bx : by;
    if (bz > L) L = bz;
    float *line = malloc((size_t)L * sizeof *line);
    if (!k || !line) {
        free(k);
        free(line);
        return -1;
    }
    double s = 0;
    for (int i = -R; i <= R; i++)
        s += k[i + R] = exp(-0.5 * i * i / (sigma * sigma));
    for (int i = 0; i <= 2 * R; i++)
        k[i] /= s;
    size_t st[3] = {1, (size_t)bx, (size_t)bx * by};
    int dim[3] = {bx, by, bz};
    for (int ax = 0; ax < 3; ax++) {
        int a1 = (ax + 1) % 3, a2 = (ax + 2) % 3;
        for (int u = 0; u < dim[a1]; u++)
            for (int w = 0; w < dim[a2]; w++) {
                size_t b = u * st[a1] + w * st[a2];
                for (int i = 0; i < dim[ax]; i++)
                    line[i] = f[b + i * st[ax]];
                for (int i = 0; i < dim[ax]; i++) {
                    double acc = 0;
                    for (int j = -R; j <= R; j++) {
                        int q = i + j;
                        if (q >= 0 && q < dim[ax]) /* zero outside the box */
                            acc += k[j + R] * line[q];
                    }
                    f[b + i * st[ax]] = (float)acc;
                }
            }
    }
    free(k);
    free(line);
    return 0;
}

int sh_voxel_surfaces(const sh_volume *v, const sh_voxel_opts *opt,
                      sh_mesh ***meshes_out, sh_fit_diag **diags_out, int *n_out,
                      sh_voxel_report *rep_out, sh_status *st)
{
    sh_voxel_opts o;
    sh_voxel_report rep;
    memset(&rep, 0, sizeof rep);
    if (opt)
        o = *opt;
    else
        sh_voxel_opts_default(&o);
    *meshes_out = NULL;
    *diags_out = NULL;
    *n_out = 0;
    if (o.connectivity != 6 && o.connectivity != 18 && o.connectivity != 26)
        return sh_status_set(st, SH_EUSAGE, "connectivity %d (6, 18 or 26)",
                             o.connectivity);
    const int nx = v->nx, ny = v->ny, nz = v->nz;
    const size_t N = (size_t)nx * ny * nz;
    float lo = v->val[0], hi = v->val[0];
    for (size_t i = 0; i < N; i++) {
        lo = fminf(lo, v->val[i]);
        hi = fmaxf(hi, v->val[i]);
    }
    {
        /* at most two distinct values: a binary image */
        float a = v->val[0], b = a;
        int nd = 1;
        for (size_t i = 0; i < N && nd <= 2; i++)
            if (v->val[i] != a && (nd == 1 || v->val[i] != b)) {
                if (nd == 1)
                    b = v->val[i];
                nd++;
            }
        rep.binary = nd <= 2;
    }
    double thr = o.threshold;
    if (isnan(thr)) {
        if (lo == hi)
            thr = INFINITY;
        else if (rep.binary)
            thr = 0.5 * ((double)lo + hi);
        else
            thr = otsu(v->val, N, lo, hi);
    }
    rep.threshold = thr;
    double sigma = o.sigma >= 0 ? o.sigma : rep.binary ? 1.0 : 0.0;
    unsigned char *fg = malloc(N);
    int *lab = malloc(N * sizeof *lab);
    long long *sz = NULL;
    grain *gr = NULL;
    int ng = 0, gcap = 0, rc = SH_OK;
    sh_mesh **meshes = NULL;
    sh_fit_diag *diags = NULL;
    if (!fg || !lab) {
        rc = sh_status_set(st, SH_ENOMEM, "out of memory (%d x %d x %d image)", nx, ny, nz);
        goto done;
    }
    for (size_t i = 0; i < N; i++) {
        fg[i] = v->val[i] >= thr;
        rep.foreground += fg[i];
    }
    if (!rep.binary && rep.foreground > 0 && o.grey_volume &&
        plateau_levels(v->val, fg, nx, ny, nz, &rep.bg_level, &rep.fg_level)) {
        rc = sh_status_set(st, SH_ENOMEM, "out of memory");
        goto done;
    }
    if (rep.foreground == 0) {
        rc = sh_status_set(st, SH_EINVAL, "empty image: no voxel >= threshold "
                           "%g (values in [%g, %g], %d x %d x %d voxels)", thr,
                           (double)lo, (double)hi, nx, ny, nz);
        goto done;
    }
    int nc = label(fg, 1, nx, ny, nz, o.connectivity, lab, &sz, NULL);
    if (nc < 0) {
        rc = sh_status_set(st, SH_ENOMEM, "out of memory");
        goto done;
    }
    rep.components = nc;
    long long big = 0;
    int bigl = 0;
    for (int l = 1; l <= nc; l++)
        if (sz[l] > big) {
            big = sz[l];
            bigl = l;
        }
    /* component boxes */
    int (*box)[6] = malloc(((size_t)nc + 1) * sizeof *box);
    if (!box) {
        rc = sh_status_set(st, SH_ENOMEM, "out of memory");
        goto done;
    }
    for (int l = 1; l <= nc; l++) {
        box[l][0] = box[l][2] = box[l][4] = 1 << 30;
        box[l][1] = box[l][3] = box[l][5] = -1;
    }
    for (int z = 0; z < nz; z++)
        for (int y = 0; y < ny; y++)
            for (int x = 0; x < nx; x++) {
                int l = lab[((size_t)z * ny + y) * nx + x];
                if (!l)
                    continue;
                int *b = box[l];
                if (x < b[0]) b[0] = x;
                if (x > b[1]) b[1] = x;
                if (y < b[2]) b[2] = y;
                if (y > b[3]) b[3] = y;
                if (z < b[4]) b[4] = z;
                if (z > b[5]) b[5] = z;
            }
    long long minv = (long long)ceil(o.min_fraction * (double)big);
    if (minv < o.min_voxels)
        minv = o.min_voxels;
    int dropped_other = 0;
    long long dropped_other_vox = 0;
    for (int l = 1; l <= nc; l++) {
        if (sz[l] < minv && l != bigl) {
            rep.specks++;
            rep.speck_voxels += sz[l];
            continue;
        }
        if (!o.all && l != bigl) {
            dropped_other++;
            dropped_other_vox += sz[l];
            continue;
        }
        int *b = box[l];
        int bx = b[1] - b[0] + 1, by = b[3] - b[2] + 1, bz = b[5] - b[4] + 1;
        unsigned char *m = calloc((size_t)bx * by * bz, 1);
        if (!m) {
            rc = sh_status_set(st, SH_ENOMEM, "out of memory");
            free(box);
            goto done;
        }
        for (int z = 0; z < bz; z++)
            for (int y = 0; y < by; y++)
                for (int x = 0; x < bx; x++)
                    m[((size_t)z * by + y) * bx + x] =
                        lab[((size_t)(z + b[4]) * ny + y + b[2]) * nx + x + b[0]] == l;
        int voids = 0;
        long long vvox = 0;
        if (o.fill_voids)
            fill_voids(m, bx, by, bz, o.connectivity, &voids, &vvox);
        int parts = 1;
        int *part = NULL;
        if (o.split) {
            part = malloc((size_t)bx * by * bz * sizeof *part);
            if (part)
                parts = split_mask(m, bx, by, bz, o.split_ratio, part);
        }
        if (parts > 1)
            rep.splits++;
        for (int p = 1; p <= parts; p++) {
            if (ng == gcap) {
                gcap = gcap ? 2 * gcap : 8;
                grain *ngr = realloc(gr, (size_t)gcap * sizeof *ngr);
                if (!ngr) {
                    free(m);
                    free(part);
                    free(box);
                    rc = sh_status_set(st, SH_ENOMEM, "out of memory");
                    goto done;
                }
                gr = ngr;
            }
            grain *g = &gr[ng];
            memset(g, 0, sizeof *g);
            memcpy(g->box, b, sizeof g->box);
            if (parts == 1) {
                g->mask = m;
                m = NULL;
            } else {
                g->mask = malloc((size_t)bx * by * bz);
                if (!g->mask) {
                    free(m);
                    free(part);
                    free(box);
                    rc = sh_status_set(st, SH_ENOMEM, "out of memory");
                    goto done;
                }
                for (size_t i = 0; i < (size_t)bx * by * bz; i++)
                    g->mask[i] = part[i] == p;
                g->split_from = parts;
            }
            for (size_t i = 0; i < (size_t)bx * by * bz; i++)
                g->voxels += g->mask[i];
            g->voids = p == 1 ? voids : 0;
            g->void_voxels = p == 1 ? vvox : 0;
            g->touches = b[0] == 0 || b[2] == 0 || b[4] == 0 || b[1] == nx - 1 ||
                         b[3] == ny - 1 || b[5] == nz - 1;
            ng++;
            if (!o.all && parts > 1) {
                /* single-grain mode: the largest part only */
            }
        }
        free(m);
        free(part);
    }
    free(box);
    if (!o.all && ng > 1) {
        /* keep the largest part of a split component */
        int bi = 0;
        for (int i = 1; i < ng; i++)
            if (gr[i].voxels > gr[bi].voxels)
                bi = i;
        for (int i = 0; i < ng; i++)
            if (i != bi) {
                dropped_other++;
                dropped_other_vox += gr[i].voxels;
                free(gr[i].mask);
            }
        gr[0] = gr[bi];
        ng = 1;
    }
    rep.grains = ng;
    meshes = calloc((size_t)ng, sizeof *meshes);
    diags = calloc((size_t)ng, sizeof *diags);
    if (!meshes || !diags) {
        rc = sh_status_set(st, SH_ENOMEM, "out of memory");
        goto done;
    }
    for (int gi = 0; gi < ng; gi++) {
        grain *g = &gr[gi];
        int bx = g->box[1] - g->box[0] + 1, by = g->box[3] - g->box[2] + 1,
            bz = g->box[5] - g->box[4] + 1;
        int P = 2 + (int)ceil(3 * sigma);
        int fx = bx + 2 * P, fy = by + 2 * P, fz = bz + 2 * P;
        float *f = malloc((size_t)fx * fy * fz * sizeof *f);
        if (!f) {
            rc = sh_status_set(st, SH_ENOMEM, "out of memory");
            goto done;
        }
        double iso;
        if (rep.binary || sigma > 0) {
            for (size_t i = 0; i < (size_t)fx * fy * fz; i++)
                f[i] = 0;
            for (int z = 0; z < bz; z++)
                for (int y = 0; y < by; y++)
                    for (int x = 0; x < bx; x++)
                        f[((size_t)(z + P) * fy + y + P) * fx + x + P] =
                            g->mask[((size_t)z * by + y) * bx + x];
            iso = 0.5;
        } else {
            /* grey: the image values near this grain, a value below the
             * threshold elsewhere (other grains, outside the image), the
             * maximum in filled voids */
            float low = (float)fmin(lo, thr - 1.0), top = hi;
            if (!(low < thr))
                low = (float)(thr - fabs(thr) - 1);
            for (int z = 0; z < fz; z++)
                for (int y = 0; y < fy; y++)
                    for (int x = 0; x < fx; x++) {
                        int bxx = x - P, byy = y - P, bzz = z - P;
                        int ix = bxx + g->box[0], iy = byy + g->box[2], iz = bzz + g->box[4];
                        float val = low;
                        if (ix >= 0 && iy >= 0 && iz >= 0 && ix < nx && iy < ny && iz < nz) {
                            size_t q = ((size_t)iz * ny + iy) * nx + ix;
                            int inbox = bxx >= 0 && byy >= 0 && bzz >= 0 && bxx < bx && byy < by && bzz < bz;
                            int mine = inbox && g->mask[((size_t)bzz * by + byy) * bx + bxx];
                            if (mine)
                                val = fg[q] ? v->val[q] : top;
                            else if (!fg[q])
                                val = v->val[q];
                        }
                        f[((size_t)z * fy + y) * fx + x] = val;
                    }
            /* the one-voxel frame must be outside for a closed surface */
            for (int z = 0; z < fz; z++)
                for (int y = 0; y < fy; y++)
                    for (int x = 0; x < fx; x++)
                        if (!x || !y || !z || x == fx - 1 || y == fy - 1 || z == fz - 1)
                            f[((size_t)z * fy + y) * fx + x] = low;
            iso = thr;
        }
        if (gauss_blur(f, fx, fy, fz, sigma)) {
            free(f);
            rc = sh_status_set(st, SH_ENOMEM, "out of memory");
            goto done;
        }
        sh_mesh *m = sh_mesh_alloc(1 << 12, 1 << 13);
        if (!m) {
            free(f);
            rc = sh_status_set(st, SH_ENOMEM, "out of memory");
            goto done;
        }
        rc = sh_marching_tets(f, fx, fy, fz, iso, m, st);
        if (rc == SH_OK && m->nt > 0 && (rep.binary || sigma > 0) && sigma > 0) {
            /* Smoothing moves the 0.5 level inward where the surface is
             * convex (by ~ sigma^2 x mean curvature).  Choose the level
             * whose surface encloses the voxel volume instead (the voxel
             * count is an unbiased volume estimate). */
            double used;
            rc = iso_for_volume(f, fx, fy, fz, (double)g->voxels, iso, -0.05,
                                0.05, 0.95, &m, &used, st);
        } else if (rc == SH_OK && m->nt > 0 && o.grey_volume &&
                   rep.fg_level > rep.bg_level && rep.bg_level < thr &&
                   rep.fg_level > thr) {
            /* Grey image: the scanner's blur preserves the integral of the
             * image, so the partial-volume sum over the grain's
             * neighbourhood, sum (I - bg) / (fg - bg), is an unbiased
             * volume estimate, while the threshold level of a blurred image
             * is shrunk at convex parts (~ sigma_PSF^2 H).  Choose the
             * level that encloses that volume.  Neighbourhood: the grain's
             * voxels dilated by PV_R voxels (blur up to sigma_PSF ~ 1
             * voxel is held); filled voids count as solid. */
            enum { PV_R = 3 };
            size_t FN = (size_t)fx * fy * fz;
            unsigned char *gm = calloc(FN, 1), *nb = malloc(FN);
            if (!gm || !nb) {
                free(gm);
                free(nb);
                free(f);
                sh_mesh_free(m);
                rc = sh_status_set(st, SH_ENOMEM, "out of memory");
                goto done;
            }
            for (int z = 0; z < bz; z++)
                for (int y = 0; y < by; y++)
                    for (int x = 0; x < bx; x++)
                        gm[((size_t)(z + P) * fy + y + P) * fx + x + P] =
                            g->mask[((size_t)z * by + y) * bx + x];
            double pv = 0, bgl = rep.bg_level, span = rep.fg_level - rep.bg_level;
            if (dilate(gm, fx, fy, fz, PV_R, nb) == 0) {
                for (size_t i = 0; i < FN; i++) {
                    if (!nb[i])
                        continue;
                    int x = (int)(i % (size_t)fx), y = (int)(i / (size_t)fx % (size_t)fy),
                        z = (int)(i / ((size_t)fx * fy));
                    int ix = x - P + g->box[0], iy = y - P + g->box[2], iz = z - P + g->box[4];
                    double val;
                    if (ix < 0 || iy < 0 || iz < 0 || ix >= nx || iy >= ny || iz >= nz)
                        val = bgl;               /* outside the image */
                    else {
                        size_t q = ((size_t)iz * ny + iy) * nx + ix;
                        if (gm[i] && !fg[q])
                            val = bgl + span;    /* filled void */
                        else if (!gm[i] && fg[q])
                            val = bgl;           /* another grain */
                        else
                            val = v->val[q];
                    }
                    pv += (val - bgl) / span;
                }
                double used;
                if (pv > 0)
                    rc = iso_for_volume(f, fx, fy, fz, pv, iso,
                                        0.05 * (bgl - iso), bgl,
                                        rep.fg_level, &m, &used, st);
            }
            free(gm);
            free(nb);
        }
        free(f);
        if (rc == SH_OK && m->nt == 0)
            rc = sh_status_set(st, SH_EINVAL, "grain %d (%lld voxels) vanished "
                               "under smoothing (sigma %g voxels)", gi + 1,
                               g->voxels, sigma);
        if (rc) {
            sh_mesh_free(m);
            goto done;
        }
        for (int i = 0; i < m->nv; i++) {
            double *p = m->v + 3 * (size_t)i;
            p[0] = v->origin[0] + (p[0] - P + g->box[0]) * v->spacing[0];
            p[1] = v->origin[1] + (p[1] - P + g->box[2]) * v->spacing[1];
            p[2] = v->origin[2] + (p[2] - P + g->box[4]) * v->spacing[2];
        }
        meshes[gi] = m;
        sh_fit_diag *d = &diags[gi];
        snprintf(d->input_kind, sizeof d->input_kind, "voxels");
        d->voxels = g->voxels;
        d->voids = g->voids;
        d->void_voxels = g->void_voxels;
        d->touches_border = g->touches;
        d->split_from = g->split_from;
        if ((rc = sh_mesh_clean(m, &d->mesh, st)))
            goto done;
    }
    /* specks and other dropped pieces are reported on every grain's diag */
    for (int gi = 0; gi < ng; gi++) {
        diags[gi].specks = rep.specks + dropped_other;
        diags[gi].speck_voxels = rep.speck_voxels + dropped_other_vox;
    }
    *meshes_out = meshes;
    *diags_out = diags;
    *n_out = ng;
    meshes = NULL;
    diags = NULL;
    sh_status_clear(st);
done:
    if (meshes)
        for (int i = 0; i < ng; i++)
            sh_mesh_free(meshes[i]);
    free(meshes);
    free(diags);
    for (int i = 0; i < ng; i++)
        free(gr[i].mask);
    free(gr);
    free(fg);
    free(lab);
    free(sz);
    if (rep_out)
        *rep_out = rep;
    return rc;
}
