/* Internal to lib/project.c and lib/proj_cells.c: the basin check's cell
 * test.  Body frame, lengths in the shape's units, (theta, phi) in radians. */
#ifndef SHDDA_PROJ_INTERNAL_H
#define SHDDA_PROJ_INTERNAL_H

/* The per-cell fields the test reads (rows of the index's block-ordered
 * table and of the workspace's gathered copy): unit normal n, tangents
 * x_t, x_p at the cell's vertex, the sampled range [nlo, nhi] of the normal
 * part of the tangent-plane remainder, its tangential bound rts, the
 * remainder bound r2s, and the tangents' metric E, F, G with 1/E, 1/G and
 * 1/det (0, 0 and NaN where degenerate). */
enum { BCF_N = 0, BCF_XT = 3, BCF_XP = 6, BCF_NLO = 9, BCF_NHI, BCF_RTS, BCF_R2S, BCF_E, BCF_F,
       BCF_G, BCF_IE, BCF_IG, BCF_IDET, BCF_NF };

/* n cells, gathered as rows of `stride` doubles: rows 0-2 the vertex x, y,
 * z, rows 3 + BCF_* the fields.  For query p and bound be (> 0 where it
 * matters): live[m] = 1 if the cell (half-widths ht, hp in theta, phi) may
 * hold a surface point closer to p than be by both the ball bound and the
 * normal/tangential bound, and lb[m] its ball bound (the distance of the
 * tangent parallelogram less r2s). */
void sh_proj_cells_test(int n, const double *pk, int stride, const double p[3], double be,
                        double ht, double hp, long long *live, double *lb);

#endif
