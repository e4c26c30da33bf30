/* sh-pack -- build a scene: scale, orient and place grains from shape files,
 * add walls and materials, set the run settings, write an shdda scene file
 * (docs/FORMATS.md section 3). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "cli.h"
#include "shdda/scene.h"
#include "shdda/genshape.h"
#include "shdda/fit.h"
#include <limits.h>
#include <unistd.h>

enum {
    OPT_SHAPE = CLI_OPT_TOOL, OPT_SCENE, OPT_UNIT, OPT_ESD, OPT_SIZES,
    OPT_UNIFORM, OPT_LOGNORMAL, OPT_SIEVE, OPT_ORIENT, OPT_POSITIONS,
    OPT_LATTICE, OPT_RSA, OPT_BOX, OPT_CYL, OPT_FRACTION, OPT_JITTER, OPT_GAP,
    OPT_MAXATT, OPT_WALLBOX, OPT_OPENTOP, OPT_HOURGLASS, OPT_PLANE,
    OPT_WALLVEL, OPT_MATERIAL, OPT_WALLMAT, OPT_VELOCITY, OPT_GRAVITY, OPT_DT,
    OPT_STEPS, OPT_OUTEVERY, OPT_CKEVERY, OPT_DCONTACT, OPT_DOVERLAP,
    OPT_SOLVER, OPT_NEWMARK, OPT_FIXED, OPT_GENERATE, OPT_LIKE, OPT_GENDEG, OPT_WALLMESH,
    OPT_FLIPMESH, OPT_MESHIO
};

#define MAXW 32

typedef struct wall_req {
    int kind;           /* 0 box, 1 hourglass, 2 plane, 3 mesh */
    const char *path;   /* mesh */
    int flip;           /* mesh: reverse the triangles */
    double v[6];
    int open_top;
    int has_vel;
    double vel[3];
} wall_req;

typedef struct pack_opts {
    const char *shape_names[64];
    int n_names;
    const char *scene_in;
    sh_pack_opts po;
    int place_set;
    const char *positions;
    const char *sieve;
    double sizes[1024];
    int n_sizes;
    wall_req walls[MAXW];
    int n_walls;
    sh_material mat, wmat;
    int wmat_set;
    double vel[3];
    int fixed;
    sh_run run;
    long n_generate;            /* --generate K */
    const char *like[256];      /* --like FILE.dat (anm) */
    int n_like;
    int gen_degree;             /* radial degree of generated grains */
    int meshio;                 /* --meshio: every mesh through the helper */
} pack_opts;

static const char usage[] =
"Usage: sh-pack SHAPES.h5... -o SCENE.h5 [--box LX,LY,LZ [-n N | --fraction F]]\n"
"               [--positions FILE.tsv] [size, orientation, wall, run options]\n";

static const char help[] =
"Build an shdda scene (docs/FORMATS.md, section 3) from shape files: embed\n"
"the shapes, add grains sized, oriented and placed without overlap, walls,\n"
"materials and the run settings.  All scene quantities are SI (m, kg, s).\n"
"\n"
"Shapes:\n"
"      --shape NAME        use only the shape NAME (repeatable; default: all\n"
"                          shapes of the input files, used in turn/at random)\n"
"      --scene FILE        start from an existing scene and add to it\n"
"      --generate K        add K random real-like shapes (shdda/genshape.h):\n"
"                          each degree's amplitude drawn from the --like\n"
"                          grains' log-spectrum statistics (mean and\n"
"                          covariance), random phases, certified\n"
"                          star-shaped; named gen-SEED-k, packed like the\n"
"                          other shapes (same --seed: same shapes at any\n"
"                          --threads)\n"
"      --like FILE.dat     a real grain (VCCTL anm radial expansion) whose\n"
"                          descriptors --generate follows (repeatable)\n"
"      --generate-degree N radial degree of the generated grains (shape\n"
"                          degree N+1; default 14)\n"
"Sizes (each grain's scale maps shape units to metres):\n"
"      --unit-sphere [R]   farthest surface point at R m (default 1) from the\n"
"                          centroid: the paper's Sec. 5.1 rule (default)\n"
"      --esd D             equivalent-sphere diameter D m\n"
"      --sizes D1,D2,...   diameters used in turn\n"
"      --uniform DMIN,DMAX diameters uniform in [DMIN, DMAX]\n"
"      --lognormal MEDIAN,SIGMA[,DMIN,DMAX]\n"
"                          ln d normal (median, sigma of ln d), truncated\n"
"      --sieve FILE        sieve curve: lines 'size_m passing_fraction'\n"
"                          (by mass, ascending); sizes drawn by number so\n"
"                          that the mass distribution follows the curve\n"
"Orientation:\n"
"      --orient random|identity   uniform on SO(3) (default) or identity\n"
"Placement:\n"
"      --positions FILE    explicit grains, one per line (TSV/whitespace):\n"
"                          x y z [qw qx qy qz [vx vy vz [wx wy wz]]] or\n"
"                          x y z vx vy vz\n"
"                          ('#' comments); an ESD column is not read\n"
"      --box LX,LY,LZ[,CX,CY,CZ]   region to fill (centred, default origin)\n"
"      --cylinder R,H[,CX,CY,Z0]   region: cylinder, axis +z, bottom at Z0\n"
"  -n, --count N           number of grains\n"
"      --fraction F        or: add grains until solid fraction F\n"
"      --rsa               random sequential addition (default)\n"
"      --lattice           rectangular lattice (spacing from N or F), random\n"
"                          orientations verified per node, optional jitter\n"
"      --jitter J          lattice jitter, fraction of the spacing (0..0.5)\n"
"      --gap G             minimum clearance between grains/walls, m (0)\n"
"      --max-attempts N    RSA: failed attempts per grain before giving up\n"
"                          (default 20000)\n"
"      --velocity VX,VY,VZ initial velocity of the new grains, m/s\n"
"      --fixed             the new grains are fixed (infinite mass)\n"
"Materials:\n"
"      --material NAME,DENSITY,MU,COHESION   grains' material (default\n"
"                          sand,2650,0.5,0: kg/m^3, -, Pa)\n"
"      --wall-material NAME,DENSITY,MU,COHESION   walls' (default: grains')\n"
"Walls (one-sided, normals towards the grains):\n"
"      --wall-box LX,LY,LZ[,CX,CY,CZ]   box of 6 rectangles (5 with\n"
"      --open-top)         no lid on the last --wall-box\n"
"      --hourglass TOP,BOTTOM,HEIGHT[,X,Y,Z0]  the paper's frustum, axis +z,\n"
"                          bottom square at Z0, open top and bottom\n"
"      --plane PX,PY,PZ,NX,NY,NZ  plane through P, grains on the N side\n"
"      --wall-mesh FILE    triangle mesh (STL, PLY, OBJ, OFF natively; any\n"
"                          other format meshio reads through\n"
"                          python/sh_mesh_helper.py), one triangle wall\n"
"                          each, normals by the right-hand rule towards the\n"
"                          grains; coordinates in m\n"
"      --flip-mesh         reverse the last --wall-mesh's triangles\n"
"      --meshio            read every --wall-mesh through the meshio helper\n"
"      --wall-velocity VX,VY,VZ   prescribed velocity of the last wall\n"
"Run settings (a scene without them has no /run group):\n"
"      --dt DT --steps N   time step (s) and number of steps\n"
"      --gravity GX,GY,GZ  gravity, m/s^2 (default: none)\n"
"      --output-every N, --checkpoint-every N, --d-contact D, --d-overlap D\n"
"      --solver cone|pgs|apgd|paper, --newmark GAMMA,BETA (default 1,0.5)\n"
"\n"
"Overlap tests (docs/FORMATS.md 3.6): grain pairs whose bounding spheres\n"
"meet are decided by inner balls, support-function separating planes and\n"
"inner radial bounds, else by the exact SH surface test of sh-contact\n"
"(sh_pair_closest); walls and the region by a conservative cover test\n"
"(never accepts a grain touching a wall; resolution 1-3 % of its size).\n"
"--lattice reaches 30 % solid fraction (random orientations, each node\n"
"tries up to 60, skipped nodes 200 more); --rsa jams near 27 % for\n"
"elongated sand grains.  Unless -q, prints the number of grains placed,\n"
"the solid fraction and the number of exact pair tests.  A target that\n"
"cannot be met, overlapping explicit grains, grains outside the walls or\n"
"bad sizes: exit 1, no output file.\n";

static const struct option pack_long[] = {
    {"shape", required_argument, NULL, OPT_SHAPE},
    {"scene", required_argument, NULL, OPT_SCENE},
    {"generate", required_argument, NULL, OPT_GENERATE},
    {"like", required_argument, NULL, OPT_LIKE},
    {"generate-degree", required_argument, NULL, OPT_GENDEG},
    {"unit-sphere", optional_argument, NULL, OPT_UNIT},
    {"esd", required_argument, NULL, OPT_ESD},
    {"sizes", required_argument, NULL, OPT_SIZES},
    {"uniform", required_argument, NULL, OPT_UNIFORM},
    {"lognormal", required_argument, NULL, OPT_LOGNORMAL},
    {"sieve", required_argument, NULL, OPT_SIEVE},
    {"orient", required_argument, NULL, OPT_ORIENT},
    {"positions", required_argument, NULL, OPT_POSITIONS},
    {"lattice", no_argument, NULL, OPT_LATTICE},
    {"rsa", no_argument, NULL, OPT_RSA},
    {"box", required_argument, NULL, OPT_BOX},
    {"cylinder", required_argument, NULL, OPT_CYL},
    {"count", required_argument, NULL, 'n'},
    {"fraction", required_argument, NULL, OPT_FRACTION},
    {"jitter", required_argument, NULL, OPT_JITTER},
    {"gap", required_argument, NULL, OPT_GAP},
    {"max-attempts", required_argument, NULL, OPT_MAXATT},
    {"wall-box", required_argument, NULL, OPT_WALLBOX},
    {"open-top", no_argument, NULL, OPT_OPENTOP},
    {"hourglass", required_argument, NULL, OPT_HOURGLASS},
    {"plane", required_argument, NULL, OPT_PLANE},
    {"wall-mesh", required_argument, NULL, OPT_WALLMESH},
    {"flip-mesh", no_argument, NULL, OPT_FLIPMESH},
    {"meshio", no_argument, NULL, OPT_MESHIO},
    {"wall-velocity", required_argument, NULL, OPT_WALLVEL},
    {"material", required_argument, NULL, OPT_MATERIAL},
    {"wall-material", required_argument, NULL, OPT_WALLMAT},
    {"velocity", required_argument, NULL, OPT_VELOCITY},
    {"fixed", no_argument, NULL, OPT_FIXED},
    {"gravity", required_argument, NULL, OPT_GRAVITY},
    {"dt", required_argument, NULL, OPT_DT},
    {"steps", required_argument, NULL, OPT_STEPS},
    {"output-every", required_argument, NULL, OPT_OUTEVERY},
    {"checkpoint-every", required_argument, NULL, OPT_CKEVERY},
    {"d-contact", required_argument, NULL, OPT_DCONTACT},
    {"d-overlap", required_argument, NULL, OPT_DOVERLAP},
    {"solver", required_argument, NULL, OPT_SOLVER},
    {"newmark", required_argument, NULL, OPT_NEWMARK},
    {NULL, 0, NULL, 0},
};

/* comma-separated numbers: between nmin and nmax of them */
static int parse_list(const cli_common *c, const char *opt, const char *arg,
                      int nmin, int nmax, double *out, int *n_out)
{
    char buf[4096];
    if (strlen(arg) >= sizeof buf)
        return cli_usage_error(c, "%s: argument too long", opt);
    snprintf(buf, sizeof buf, "%s", arg);
    int n = 0;
    char *save = NULL;
    for (char *tok = strtok_r(buf, ",", &save); tok;
         tok = strtok_r(NULL, ",", &save)) {
        if (n >= nmax)
            return cli_usage_error(c, "%s: at most %d numbers (%s)", opt, nmax,
                                   arg);
        int rc = cli_parse_double(c, opt, tok, -1e300, 1e300, &out[n++]);
        if (rc)
            return rc;
    }
    if (n < nmin)
        return cli_usage_error(c, "%s: expected %d%s comma-separated numbers "
                               "(%s)", opt, nmin, nmax > nmin ? " or more" : "",
                               arg);
    if (n_out)
        *n_out = n;
    return 0;
}

static int parse_material(const cli_common *c, const char *opt,
                          const char *arg, sh_material *m)
{
    const char *comma = strchr(arg, ',');
    if (!comma || comma == arg || (size_t)(comma - arg) >= sizeof m->name)
        return cli_usage_error(c, "%s: expected NAME,DENSITY,MU,COHESION (%s)",
                               opt, arg);
    double v[3];
    int rc = parse_list(c, opt, comma + 1, 3, 3, v, NULL);
    if (rc)
        return rc;
    memset(m, 0, sizeof *m);
    snprintf(m->name, sizeof m->name, "%.*s", (int)(comma - arg), arg);
    m->density = v[0];
    m->mu = v[1];
    m->cohesion = v[2];
    return 0;
}

static int handle(cli_common *c, int id, const char *arg, void *ctx)
{
    pack_opts *o = ctx;
    double v[8];
    int n, rc;
    long l;
    switch (id) {
    case OPT_SHAPE:
        if (o->n_names >= 64)
            return cli_usage_error(c, "--shape: at most 64");
        o->shape_names[o->n_names++] = arg;
        return 0;
    case OPT_SCENE:
        o->scene_in = arg;
        return 0;
    case OPT_GENERATE:
        if ((rc = cli_parse_long(c, "--generate", arg, 1, 100000, &l)))
            return rc;
        o->n_generate = l;
        return 0;
    case OPT_LIKE:
        if (o->n_like >= 256)
            return cli_usage_error(c, "--like: at most 256");
        o->like[o->n_like++] = arg;
        return 0;
    case OPT_GENDEG:
        if ((rc = cli_parse_long(c, "--generate-degree", arg, 2, 99, &l)))
            return rc;
        o->gen_degree = (int)l;
        return 0;
    case OPT_UNIT:
        o->po.size = SH_SIZE_UNIT_SPHERE;
        if (arg)
            return cli_parse_double(c, "--unit-sphere", arg, -1e300, 1e300,
                                    &o->po.unit_radius);
        return 0;
    case OPT_ESD:
        o->po.size = SH_SIZE_ESD;
        return cli_parse_double(c, "--esd", arg, -1e300, 1e300, &o->po.d);
    case OPT_SIZES:
        o->po.size = SH_SIZE_LIST;
        if ((rc = parse_list(c, "--sizes", arg, 1, 1024, o->sizes, &n)))
            return rc;
        o->n_sizes = n;
        return 0;
    case OPT_UNIFORM:
        o->po.size = SH_SIZE_UNIFORM;
        if ((rc = parse_list(c, "--uniform", arg, 2, 2, v, NULL)))
            return rc;
        o->po.d_min = v[0];
        o->po.d_max = v[1];
        return 0;
    case OPT_LOGNORMAL:
        o->po.size = SH_SIZE_LOGNORMAL;
        if ((rc = parse_list(c, "--lognormal", arg, 2, 4, v, &n)))
            return rc;
        if (n == 3)
            return cli_usage_error(c, "--lognormal: MEDIAN,SIGMA or "
                                   "MEDIAN,SIGMA,DMIN,DMAX (%s)", arg);
        if (!(v[0] > 0))
            return cli_usage_error(c, "--lognormal: median %g is not "
                                   "positive", v[0]);
        o->po.ln_mu = log(v[0]);
        o->po.ln_sigma = v[1];
        o->po.d_min = n == 4 ? v[2] : 0;
        o->po.d_max = n == 4 ? v[3] : 0;
        return 0;
    case OPT_SIEVE:
        o->po.size = SH_SIZE_SIEVE;
        o->sieve = arg;
        return 0;
    case OPT_ORIENT:
        if (strcmp(arg, "random") == 0)
            o->po.random_orientation = 1;
        else if (strcmp(arg, "identity") == 0)
            o->po.random_orientation = 0;
        else
            return cli_usage_error(c, "--orient: random or identity (%s)", arg);
        return 0;
    case OPT_POSITIONS:
        o->positions = arg;
        o->po.place = SH_PACK_EXPLICIT;
        o->place_set = 1;
        return 0;
    case OPT_LATTICE:
        o->po.place = SH_PACK_LATTICE;
        o->place_set = 1;
        return 0;
    case OPT_RSA:
        o->po.place = SH_PACK_RSA;
        o->place_set = 1;
        return 0;
    case OPT_BOX:
        if ((rc = parse_list(c, "--box", arg, 3, 6, v, &n)))
            return rc;
        if (n != 3 && n != 6)
            return cli_usage_error(c, "--box: LX,LY,LZ or LX,LY,LZ,CX,CY,CZ");
        o->po.region.kind = SH_REGION_BOX;
        for (int d = 0; d < 3; d++) {
            double cc = n == 6 ? v[3 + d] : 0;
            o->po.region.lo[d] = cc - v[d] / 2;
            o->po.region.hi[d] = cc + v[d] / 2;
        }
        return 0;
    case OPT_CYL:
        if ((rc = parse_list(c, "--cylinder", arg, 2, 5, v, &n)))
            return rc;
        if (n != 2 && n != 5)
            return cli_usage_error(c, "--cylinder: R,H or R,H,CX,CY,Z0");
        o->po.region.kind = SH_REGION_CYLINDER;
        o->po.region.radius = v[0];
        o->po.region.height = v[1];
        for (int d = 0; d < 3; d++)
            o->po.region.centre[d] = n == 5 ? v[2 + d] : 0;
        return 0;
    case 'n':
        if ((rc = cli_parse_long(c, "-n", arg, 1, 100000000L, &l)))
            return rc;
        o->po.n = l;
        return 0;
    case OPT_FRACTION:
        return cli_parse_double(c, "--fraction", arg, 1e-9, 0.99,
                                &o->po.target_fraction);
    case OPT_JITTER:
        return cli_parse_double(c, "--jitter", arg, 0, 0.5, &o->po.jitter);
    case OPT_GAP:
        return cli_parse_double(c, "--gap", arg, 0, 1e300, &o->po.gap);
    case OPT_MAXATT:
        if ((rc = cli_parse_long(c, "--max-attempts", arg, 1, 1000000000L, &l)))
            return rc;
        o->po.max_attempts = l;
        return 0;
    case OPT_WALLBOX:
    case OPT_HOURGLASS:
    case OPT_PLANE: {
        if (o->n_walls >= MAXW)
            return cli_usage_error(c, "at most %d walls", MAXW);
        wall_req *w = &o->walls[o->n_walls];
        memset(w, 0, sizeof *w);
        if (id == OPT_WALLBOX) {
            if ((rc = parse_list(c, "--wall-box", arg, 3, 6, w->v, &n)))
                return rc;
            if (n != 3 && n != 6)
                return cli_usage_error(c, "--wall-box: LX,LY,LZ or "
                                       "LX,LY,LZ,CX,CY,CZ");
            w->kind = 0;
        } else if (id == OPT_HOURGLASS) {
            if ((rc = parse_list(c, "--hourglass", arg, 3, 6, w->v, &n)))
                return rc;
            if (n != 3 && n != 6)
                return cli_usage_error(c, "--hourglass: TOP,BOTTOM,HEIGHT or "
                                       "TOP,BOTTOM,HEIGHT,X,Y,Z0");
            w->kind = 1;
        } else {
            if ((rc = parse_list(c, "--plane", arg, 6, 6, w->v, NULL)))
                return rc;
            w->kind = 2;
        }
        o->n_walls++;
        return 0;
    }
    case OPT_WALLMESH:
        if (o->n_walls >= MAXW)
            return cli_usage_error(c, "at most %d walls", MAXW);
        memset(&o->walls[o->n_walls], 0, sizeof o->walls[0]);
        o->walls[o->n_walls].kind = 3;
        o->walls[o->n_walls].path = arg;
        o->n_walls++;
        return 0;
    case OPT_FLIPMESH:
        for (int i = o->n_walls - 1; i >= 0; i--)
            if (o->walls[i].kind == 3) {
                o->walls[i].flip = 1;
                return 0;
            }
        return cli_usage_error(c, "--flip-mesh: no --wall-mesh before it");
    case OPT_MESHIO:
        o->meshio = 1;
        return 0;
    case OPT_OPENTOP:
        for (int i = o->n_walls - 1; i >= 0; i--)
            if (o->walls[i].kind == 0) {
                o->walls[i].open_top = 1;
                return 0;
            }
        return cli_usage_error(c, "--open-top: no --wall-box before it");
    case OPT_WALLVEL:
        if (o->n_walls == 0)
            return cli_usage_error(c, "--wall-velocity: no wall before it");
        if ((rc = parse_list(c, "--wall-velocity", arg, 3, 3,
                             o->walls[o->n_walls - 1].vel, NULL)))
            return rc;
        o->walls[o->n_walls - 1].has_vel = 1;
        return 0;
    case OPT_MATERIAL:
        return parse_material(c, "--material", arg, &o->mat);
    case OPT_WALLMAT:
        o->wmat_set = 1;
        return parse_material(c, "--wall-material", arg, &o->wmat);
    case OPT_VELOCITY:
        return parse_list(c, "--velocity", arg, 3, 3, o->vel, NULL);
    case OPT_FIXED:
        o->fixed = 1;
        return 0;
    case OPT_GRAVITY:
        o->run.present = 1;
        o->run.has_gravity = 1;
        return parse_list(c, "--gravity", arg, 3, 3, o->run.gravity, NULL);
    case OPT_DT:
        o->run.present = 1;
        return cli_parse_double(c, "--dt", arg, 1e-300, 1e300, &o->run.dt);
    case OPT_STEPS:
        o->run.present = 1;
        if ((rc = cli_parse_long(c, "--steps", arg, 0, 1000000000000L, &l)))
            return rc;
        o->run.n_steps = l;
        return 0;
    case OPT_OUTEVERY:
    case OPT_CKEVERY:
        o->run.present = 1;
        if ((rc = cli_parse_long(c, id == OPT_OUTEVERY ? "--output-every"
                                                        : "--checkpoint-every",
                                 arg, 1, 1000000000000L, &l)))
            return rc;
        if (id == OPT_OUTEVERY)
            o->run.output_every = l;
        else
            o->run.checkpoint_every = l;
        return 0;
    case OPT_DCONTACT:
        o->run.present = 1;
        return cli_parse_double(c, "--d-contact", arg, 1e-300, 1e300,
                                &o->run.d_contact);
    case OPT_DOVERLAP:
        o->run.present = 1;
        return cli_parse_double(c, "--d-overlap", arg, 1e-300, 1e300,
                                &o->run.d_overlap);
    case OPT_SOLVER:
        o->run.present = 1;
        if (strcmp(arg, "cone") && strcmp(arg, "paper") && strcmp(arg, "pgs") &&
            strcmp(arg, "apgd"))
            return cli_usage_error(c, "--solver: cone, pgs, apgd or paper (%s)", arg);
        snprintf(o->run.solver, sizeof o->run.solver, "%s", arg);
        return 0;
    case OPT_NEWMARK:
        o->run.present = 1;
        if ((rc = parse_list(c, "--newmark", arg, 2, 2, v, NULL)))
            return rc;
        o->run.newmark_gamma = v[0];
        o->run.newmark_beta = v[1];
        return 0;
    }
    return cli_usage_error(c, "unknown option");
}

/* numbers of a whitespace-separated text table: rows of ncol_min..ncol_max
 * columns; *data malloc'ed (ncol_max per row, missing = NAN) */
static int read_table(const cli_common *c, const char *path, int cmin,
                      int cmax, const int *allowed, double **data, long *rows)
{
    FILE *f = fopen(path, "r");
    if (!f)
        return cli_error(c, path, "cannot open (%m)");
    char line[4096];
    long n = 0, cap = 64, ln = 0;
    double *d = malloc(sizeof(double) * (size_t)cap * cmax);
    int rc = 0;
    while (d && fgets(line, sizeof line, f)) {
        ln++;
        char *h = strchr(line, '#');
        if (h)
            *h = 0;
        double v[32];
        int k = 0;
        char *p = line, *end;
        for (;;) {
            while (*p == ' ' || *p == '\t' || *p == '\r' || *p == '\n' ||
                   *p == ',')
                p++;
            if (!*p)
                break;
            if (k >= cmax || k >= 32) {
                k = 99;
                break;
            }
            v[k] = strtod(p, &end);
            if (end == p || !isfinite(v[k])) {
                rc = cli_error(c, path, "line %ld: not a finite number (%.20s)",
                               ln, p);
                goto done;
            }
            k++;
            p = end;
        }
        if (k == 0)
            continue;
        int ok = k >= cmin && k <= cmax;
        for (int a = 0; ok && allowed && allowed[a]; a++)
            ;
        if (ok && allowed) {
            ok = 0;
            for (int a = 0; allowed[a]; a++)
                if (allowed[a] == k)
                    ok = 1;
        }
        if (!ok) {
            rc = cli_error(c, path, "line %ld: %d columns, expected %d..%d", ln,
                           k, cmin, cmax);
            goto done;
        }
        if (n >= cap) {
            cap *= 2;
            double *nd = realloc(d, sizeof(double) * (size_t)cap * cmax);
            if (!nd) {
                free(d);
                d = NULL;
                break;
            }
            d = nd;
        }
        for (int j = 0; j < cmax; j++)
            d[n * cmax + j] = j < k ? v[j] : NAN;
        n++;
    }
    if (!d) {
        rc = cli_error(c, path, "out of memory");
        goto done;
    }
    if (n == 0)
        rc = cli_error(c, path, "no data lines");
done:
    fclose(f);
    if (rc) {
        free(d);
        return rc;
    }
    *data = d;
    *rows = n;
    return 0;
}


int main(int argc, char **argv)
{
    pack_opts o;
    memset(&o, 0, sizeof o);
    sh_pack_opts_default(&o.po);
    o.po.place = -1;
    snprintf(o.mat.name, sizeof o.mat.name, "sand");
    o.mat.density = 2650;
    o.mat.mu = 0.5;
    sh_run_default(&o.run);
    cli_tool tool = {"sh-pack", usage, help, "n:", pack_long, handle, &o};
    cli_common c;
    int first, rc = CLI_EXIT_OK;
    sh_status st;
    sh_scene *sc = NULL;
    double *tab = NULL, *sieve = NULL;
    int *ids = NULL;
    char *inputs = NULL, *hist = NULL;

    sh_status_clear(&st);
    cli_parse(argc, argv, &tool, &c, &first);
    o.po.seed = c.seed_set ? (uint64_t)c.seed : 1;
    o.po.nthreads = c.threads;
    if (!c.output) {
        rc = cli_usage_error(&c, "no output file (-o SCENE.h5)");
        goto done;
    }
    if (first >= argc && !o.scene_in && o.n_generate == 0) {
        rc = cli_usage_error(&c, "no shape file");
        goto done;
    }
    if ((o.n_generate > 0) != (o.n_like > 0)) {
        rc = cli_usage_error(&c, o.n_like ? "--like needs --generate K"
                                          : "--generate needs --like FILE");
        goto done;
    }
    if (o.gen_degree == 0)
        o.gen_degree = 14;
    if (o.place_set == 0)
        o.po.place = o.po.region.kind != SH_REGION_NONE ? SH_PACK_RSA : -1;
    if (o.po.place < 0 && (o.po.n > 0 || o.po.target_fraction > 0)) {
        rc = cli_usage_error(&c, "-n/--fraction need a region (--box or "
                             "--cylinder)");
        goto done;
    }
    if ((o.po.place == SH_PACK_RSA || o.po.place == SH_PACK_LATTICE) &&
        o.po.region.kind == SH_REGION_NONE) {
        rc = cli_usage_error(&c, "--rsa/--lattice need a region (--box or "
                             "--cylinder)");
        goto done;
    }
    if ((o.po.place == SH_PACK_RSA || o.po.place == SH_PACK_LATTICE) &&
        o.po.n == 0 && o.po.target_fraction == 0) {
        rc = cli_usage_error(&c, "give the number of grains (-n) or a solid "
                             "fraction (--fraction)");
        goto done;
    }
    if ((rc = cli_check_output(&c, c.output)))
        goto done;
    /* scene */
    if (o.scene_in) {
        if ((rc = cli_check_input(&c, o.scene_in)))
            goto done;
        if (sh_scene_read(o.scene_in, &sc, &st)) {
            rc = cli_status(&c, o.scene_in, &st);
            goto done;
        }
        if (sc->history)
            hist = strdup(sc->history);
    } else if (!(sc = sh_scene_alloc())) {
        rc = cli_error(&c, NULL, "out of memory");
        goto done;
    }
    size_t il = 1;
    for (int i = first; i < argc; i++)
        il += strlen(argv[i]) + 1;
    if (o.scene_in)
        il += strlen(o.scene_in) + 1;
    inputs = calloc(il, 1);
    if (o.scene_in)
        strcat(inputs, o.scene_in);
    int first_new_shape = sc->n_shapes;
    for (int i = first; i < argc; i++) {
        sh_shape **shp = NULL;
        int ns = 0;
        if (inputs[0])
            strcat(inputs, " ");
        strcat(inputs, argv[i]);
        if ((rc = cli_check_input(&c, argv[i])))
            goto done;
        if (sh_h5_read_shapes(argv[i], &shp, &ns, &st)) {
            rc = cli_status(&c, argv[i], &st);
            goto done;
        }
        for (int k = 0; k < ns && !rc; k++)
            if (sh_scene_add_shape(sc, shp[k], NULL, &st))
                rc = cli_status(&c, argv[i], &st);
        sh_h5_free_shapes(shp, ns);
        if (rc)
            goto done;
    }
    /* random real-like shapes */
    if (o.n_generate > 0) {
        sh_anm **src = calloc((size_t)o.n_like, sizeof *src);
        sh_genshape_model *gm = NULL;
        sh_shape **gs = calloc((size_t)o.n_generate, sizeof *gs);
        if (!src || !gs) {
            free(src);
            free(gs);
            rc = cli_error(&c, NULL, "out of memory");
            goto done;
        }
        for (int i = 0; i < o.n_like && !rc; i++) {
            if ((rc = cli_check_input(&c, o.like[i])))
                break;
            if (sh_anm_read(o.like[i], o.gen_degree, &src[i], &st))
                rc = cli_status(&c, o.like[i], &st);
        }
        if (!rc && sh_genshape_model_from_anm(o.n_like,
                                              (const sh_anm *const *)src,
                                              o.gen_degree, &gm, &st))
            rc = cli_status(&c, o.like[0], &st);
        long rejected = 0;
        if (!rc) {
            int err = 0;
            long bad = -1;
            sh_status first_st;
            sh_status_clear(&first_st);
#pragma omp parallel for schedule(dynamic, 1) reduction(+ : rejected)
            for (long k = 0; k < o.n_generate; k++) {
                sh_status s1;
                int tries = 1;
                if (sh_genshape_shape(gm, o.po.seed, k, &gs[k], &tries, &s1)) {
#pragma omp critical
                    {
                        if (!err || k < bad) {
                            err = 1;
                            bad = k;
                            first_st = s1;
                        }
                    }
                }
                rejected += tries - 1;
            }
            if (err)
                rc = cli_status(&c, "--generate", &first_st);
        }
        for (long k = 0; k < o.n_generate && !rc; k++)
            if (sh_scene_add_shape(sc, gs[k], NULL, &st))
                rc = cli_status(&c, "--generate", &st);
        if (!rc && c.verbose)
            fprintf(stderr, "sh-pack: generated %ld shapes like %d grains "
                    "(degree %d), %ld non-star draws redrawn\n",
                    o.n_generate, o.n_like, o.gen_degree + 1, rejected);
        for (long k = 0; k < o.n_generate; k++)
            sh_shape_free(gs[k]);
        free(gs);
        for (int i = 0; i < o.n_like; i++)
            sh_anm_free(src[i]);
        free(src);
        sh_genshape_model_free(gm);
        if (rc)
            goto done;
        size_t need = strlen(inputs) + 1;
        for (int i = 0; i < o.n_like; i++)
            need += strlen(o.like[i]) + 1;
        char *ni = realloc(inputs, need);
        if (!ni) {
            rc = cli_error(&c, NULL, "out of memory");
            goto done;
        }
        inputs = ni;
        for (int i = 0; i < o.n_like; i++) {
            if (inputs[0])
                strcat(inputs, " ");
            strcat(inputs, o.like[i]);
        }
    }
    /* which shapes */
    ids = malloc(sizeof(int) * ((size_t)sc->n_shapes + 1));
    int n_ids = 0;
    if (o.n_names > 0) {
        for (int i = 0; i < o.n_names; i++) {
            int k = sh_scene_find_shape(sc, o.shape_names[i]);
            if (k < 0) {
                fprintf(stderr, "sh-pack: --shape %s: no shape of that name "
                        "in the inputs (", o.shape_names[i]);
                for (int j = 0; j < sc->n_shapes && j < 8; j++)
                    fprintf(stderr, "%s%s", j ? ", " : "", sc->shapes[j]->name);
                fprintf(stderr, "%s)\n", sc->n_shapes > 8 ? ", ..." : "");
                rc = CLI_EXIT_DATA;
                goto done;
            }
            ids[n_ids++] = k;
        }
    } else {
        for (int i = first_new_shape; i < sc->n_shapes; i++)
            ids[n_ids++] = i;
        if (n_ids == 0)
            for (int i = 0; i < sc->n_shapes; i++)
                ids[n_ids++] = i;
    }
    /* materials */
    int mat = sh_scene_find_material(sc, o.mat.name), wmat;
    if (mat < 0 && sh_scene_add_material(sc, &o.mat, &mat, &st)) {
        rc = cli_status(&c, "--material", &st);
        goto done;
    }
    wmat = mat;
    if (o.wmat_set) {
        wmat = sh_scene_find_material(sc, o.wmat.name);
        if (wmat < 0 && sh_scene_add_material(sc, &o.wmat, &wmat, &st)) {
            rc = cli_status(&c, "--wall-material", &st);
            goto done;
        }
    }
    /* walls */
    for (int i = 0; i < o.n_walls; i++) {
        wall_req *w = &o.walls[i];
        int r;
        if (w->kind == 0) {
            double cc[3] = {w->v[3], w->v[4], w->v[5]};
            r = sh_scene_add_box(sc, cc, w->v, w->open_top, wmat, &st);
        } else if (w->kind == 1) {
            double base[3] = {w->v[3], w->v[4], w->v[5]};
            r = sh_scene_add_hourglass(sc, base, w->v[0], w->v[1], w->v[2],
                                       wmat, &st);
        } else if (w->kind == 2) {
            r = sh_scene_add_plane(sc, w->v, w->v + 3, wmat, &st);
        } else {
            if ((rc = cli_check_input(&c, w->path)))
                goto done;
            sh_mesh *m = NULL;
            char *helper = cli_find_mesh_helper();
            r = sh_mesh_read(w->path, !o.meshio, NULL, helper, &m, &st);
            free(helper);
            if (r) {
                rc = cli_status(&c, w->path, &st);
                goto done;
            }
            char desc[160];
            const char *bn = strrchr(w->path, '/');
            snprintf(desc, sizeof desc, "mesh %.100s, %d triangles%s",
                     bn ? bn + 1 : w->path, m->nt, w->flip ? ", flipped" : "");
            int skipped = 0;
            r = sh_scene_add_mesh(sc, m->nv, m->v, m->nt, m->t, w->flip, wmat,
                                  desc, &skipped, &st);
            sh_mesh_free(m);
            if (r) {
                rc = cli_status(&c, w->path, &st);
                goto done;
            }
            if (skipped)
                cli_verbose(&c, 1, "%s: %d zero-area triangles skipped",
                            w->path, skipped);
        }
        if (!r && w->has_vel)
            r = sh_scene_set_group_velocity(sc, sc->n_groups - 1, w->vel, &st);
        if (r) {
            rc = cli_status(&c, w->kind == 0 ? "--wall-box"
                                : w->kind == 1 ? "--hourglass" : "--plane",
                            &st);
            goto done;
        }
    }
    /* run settings */
    if (o.run.present) {
        if (!o.scene_in || !sc->run.present) {
            if (isnan(o.run.dt) || o.run.n_steps < 0) {
                rc = cli_usage_error(&c, "run settings need --dt and --steps");
                goto done;
            }
            sc->run = o.run;
        } else {
            /* override what was given */
            sh_run *r = &sc->run;
            if (!isnan(o.run.dt))
                r->dt = o.run.dt;
            if (o.run.n_steps >= 0)
                r->n_steps = o.run.n_steps;
            if (o.run.has_gravity) {
                r->has_gravity = 1;
                memcpy(r->gravity, o.run.gravity, sizeof r->gravity);
            }
            if (o.run.output_every > 0)
                r->output_every = o.run.output_every;
            if (o.run.checkpoint_every > 0)
                r->checkpoint_every = o.run.checkpoint_every;
            if (!isnan(o.run.d_contact))
                r->d_contact = o.run.d_contact;
            if (!isnan(o.run.d_overlap))
                r->d_overlap = o.run.d_overlap;
            snprintf(r->solver, sizeof r->solver, "%s", o.run.solver);
            r->newmark_gamma = o.run.newmark_gamma;
            r->newmark_beta = o.run.newmark_beta;
        }
    }
    /* grains */
    o.po.material = mat;
    o.po.d_list = o.sizes;
    o.po.n_list = o.n_sizes;
    if (o.sieve) {
        long nr;
        if ((rc = read_table(&c, o.sieve, 2, 2, NULL, &sieve, &nr)))
            goto done;
        double *sd = malloc(sizeof(double) * (size_t)nr * 2);
        for (long i = 0; i < nr; i++) {
            sd[i] = sieve[2 * i];
            sd[nr + i] = sieve[2 * i + 1];
        }
        free(sieve);
        sieve = sd;
        o.po.n_sieve = (int)nr;
        o.po.sieve_d = sieve;
        o.po.sieve_p = sieve + nr;
    }
    sh_pack_report rep;
    memset(&rep, 0, sizeof rep);
    int nb0 = sc->n_bodies;
    if (o.po.place == SH_PACK_EXPLICIT) {
        long nr;
        static const int allowed[] = {3, 6, 7, 10, 13, 0};
        if ((rc = read_table(&c, o.positions, 3, 13, allowed, &tab, &nr)))
            goto done;
        double *x = malloc(sizeof(double) * 3 * (size_t)nr),
               *q = malloc(sizeof(double) * 4 * (size_t)nr);
        /* 6-column rows (x y z vx vy vz): move v to columns 7..9 */
        for (long i = 0; i < nr; i++) {
            double *t = tab + 13 * i;
            if (!isnan(t[5]) && isnan(t[6])) {
                for (int d = 0; d < 3; d++) {
                    t[7 + d] = t[3 + d];
                    t[3 + d] = NAN;
                }
            }
        }
        int have_q = !isnan(tab[3]);
        for (long i = 0; i < nr; i++) {
            memcpy(x + 3 * i, tab + 13 * i, 3 * sizeof(double));
            if (have_q != !isnan(tab[13 * i + 3])) {
                free(x);
                free(q);
                rc = cli_error(&c, o.positions, "line %ld: give orientations "
                               "for all grains or for none", i + 1);
                goto done;
            }
            if (have_q)
                memcpy(q + 4 * i, tab + 13 * i + 3, 4 * sizeof(double));
        }
        o.po.n_explicit = nr;
        o.po.x_explicit = x;
        o.po.q_explicit = have_q ? q : NULL;
        int r = sh_pack(sc, ids, n_ids, &o.po, &rep, &st);
        free(x);
        free(q);
        if (r) {
            rc = cli_status(&c, o.positions, &st);
            goto done;
        }
        for (long i = 0; i < nr; i++) {
            sh_body *b = &sc->bodies[nb0 + i];
            for (int d = 0; d < 3; d++) {
                double vv = tab[13 * i + 7 + d], ww = tab[13 * i + 10 + d];
                b->vel[d] = isnan(vv) ? o.vel[d] : vv;
                b->omega[d] = isnan(ww) ? 0 : ww;
            }
        }
    } else if (o.po.place >= 0) {
        if (sh_pack(sc, ids, n_ids, &o.po, &rep, &st)) {
            rc = cli_status(&c, NULL, &st);
            goto done;
        }
        for (int i = nb0; i < sc->n_bodies; i++)
            memcpy(sc->bodies[i].vel, o.vel, sizeof o.vel);
    }
    for (int i = nb0; i < sc->n_bodies; i++)
        if (o.fixed) {
            sh_body *b = &sc->bodies[i];
            b->motion = SH_MOTION_FIXED;
            memset(b->vel, 0, sizeof b->vel);
            memset(b->omega, 0, sizeof b->omega);
        } else if (o.vel[0] || o.vel[1] || o.vel[2]) {
            /* velocities given: nothing else to do */
        }
    if (o.po.region.kind != SH_REGION_NONE)
        sc->region = o.po.region;
    {
        sh_provenance prov = {c.command_line, inputs, hist};
        if (sh_scene_write(c.output, sc, &prov, &st)) {
            rc = cli_status(&c, c.output, &st);
            goto done;
        }
    }
    if (!c.quiet) {
        double vs = sh_scene_solids_volume(sc), vr = sh_region_volume(&sc->region);
        printf("%s: %d bodies (%d new), %d shapes, %d materials, %d walls",
               c.output, sc->n_bodies, sc->n_bodies - nb0, sc->n_shapes,
               sc->n_materials, sc->n_walls);
        if (vr > 0)
            printf(", solid fraction %.4f", vs / vr);
        if (rep.attempts)
            printf(", %ld attempts", rep.attempts);
        if (rep.exact_tests)
            printf(", %ld exact pair tests", rep.exact_tests);
        printf("\n");
    }
done:
    free(tab);
    free(sieve);
    free(ids);
    free(inputs);
    free(hist);
    sh_scene_free(sc);
    cli_free(&c);
    return rc;
}
