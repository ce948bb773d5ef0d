/* kbt's simulator core: see ksim.h for what it computes and why.
 *
 * The controller (sensing, messages, gradients, density, moving averages,
 * food, motion) follows kbt/sim/_kernels.py, the pymunk engine's numba
 * kernels, step for step; the event draws use the same counter-based hash,
 * so a robot's probm draws and message receptions are the same functions
 * of (run key, step, robot) in both engines.
 */
#include "ksim.h"

#include <math.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>

#include "bt.h"
#include "krng.h"

#if defined(__FAST_MATH__)
#error "ksim.c must be built without -ffast-math (results must be IEEE-deterministic)"
#endif

/* ------------------------------------------------------------------ */
/* Physics                                                             */

#if defined(__GNUC__)
#define HOT static inline __attribute__((always_inline))
#define COLD static __attribute__((noinline, cold)) /* out of the way of its hot caller */
#else
#define HOT static inline
#define COLD static
#endif
/* A hint to fetch memory soon needed (no effect on any result) */
#if defined(__GNUC__)
#define PREFETCH(p) __builtin_prefetch(p)
#else
#define PREFETCH(p) ((void)0)
#endif
/* Chipmunk's cpfmax/cpfmin (plain comparisons: no libm call) */
#define MAX(a, b) ((a) > (b) ? (a) : (b))
#define MIN(a, b) ((a) < (b) ? (a) : (b))
/* MAX(a, b) without a branch where SSE2's maxsd computes it: maxsd a, b is a > b ? a : b, b for
 * equal operands (+0 and -0 alike) and unordered ones, exactly the macro's result.  (Compilers
 * branch on MAX(x, 0.0), and whether an impulse is clamped is a coin toss in a crowd.) */
#if defined(__SSE2__) && !defined(KSIM_SCALAR)
#include <emmintrin.h>
HOT double max_sd(double a, double b)
{
    return _mm_cvtsd_f64(_mm_max_sd(_mm_set_sd(a), _mm_set_sd(b)));
}
/* sqrt without libm's errno test: SSE2's sqrtsd is IEEE's correctly rounded square root, as
 * sqrt() is (and libm's is this instruction, for the nonnegative arguments it gets here). */
HOT double sqrt_sd(double x)
{
    return _mm_cvtsd_f64(_mm_sqrt_sd(_mm_setzero_pd(), _mm_set_sd(x)));
}
#else
#define max_sd MAX
#define sqrt_sd sqrt
#endif

#define CACHE_SLOTS 12  /* remembered contacts per robot (partners above it, walls) */
#define PERSIST 3       /* Chipmunk's collisionPersistence */
#define WALL(k) (-1 - (k))

/* A robot's remembered contacts: which pair and when (searched at every contact), and apart
 * from them the impulses (read and written once a contact). */
typedef struct {
    int other;  /* robot index > owner, or WALL(k); INT32_MIN: empty */
    int stamp;  /* last step it touched */
} cache_t;

typedef struct {
    double jn, jt;
} impulse_t;

/* Pairs of doubles (x, y lanes), for the solver: GCC's and Clang's vector extension, whose
 * lane-wise + - * are the scalar IEEE operations (no fusing under -ffp-contract=off), so a
 * vector expression gives exactly the bits of the two scalar ones it stands for.  Aligned
 * to 8 only: loads and stores through a v2d pointer may be unaligned. */
#if defined(__GNUC__) && !defined(KSIM_SCALAR)
#define KSIM_V2D 1
typedef double v2d __attribute__((vector_size(16), aligned(8)));
#define SPLAT(x) ((v2d){(x), (x)})
#endif
/* Two contacts of a wave solved together, one in each lane (solve2 below); -DKSIM_NO_PAIRS
 * solves one contact at a time (tests/test_csim_layout.py compares the two). */
#if defined(KSIM_V2D) && !defined(KSIM_NO_PAIRS) && !defined(KSIM_NO_WAVES)
#define KSIM_PAIRS 1
#endif
/* In crowds, four contacts sharing no robot solved together in AVX's 256-bit lanes (solve4
 * below), where the processor has AVX2 (asked at run time: the core is built for plain x86-64);
 * -DKSIM_NO_QUADS solves them in pairs (tests/test_csim_layout.py compares the two). */
#if defined(KSIM_PAIRS) && !defined(KSIM_NO_QUADS) && defined(__x86_64__) && defined(__GNUC__)
#define KSIM_QUADS 1
#include <immintrin.h>
#include <limits.h>
#endif

/* A contact as the solver reads it.  The contact points are not kept: robot a's is n r (robot
 * and wall contacts alike), robot b's -n r (a wall's is never used: walls do not move). */
typedef struct {
    double nx, ny, nmass, tmass, bias, jbias, jn, jt; /* friction: the arena's mu_rr, or mu_rw (walls) */
    double bounce; /* restitution: the separating normal velocity the solver aims at */
    int a, b;      /* b < 0: wall -1-b */
} contact_t;

/* The rest of a contact (its cache slot and whether it is warm started), apart from the
 * solver's array so that the iterations stream less memory. */
typedef struct {
    impulse_t *slot;
    int warm; /* apply the cached impulse before iterating */
} contact_aux_t;

/* The contacts' candidates: a Verlet list.  All pairs i < j within RC (2 r + SKIN) of each
 * other at the positions x0, y0 of its build; while no robot has moved more than LIM from
 * its x0, y0, every pair closer than 2 r (a contact) is in the list (the triangle inequality,
 * with LIM < SKIN / 2 for room to spare over the rounding of the tests), so collide() tests
 * the list's pairs at each step instead of walking cells.  The list is built with a uniform
 * grid of cells at least RC wide, a border of empty cells around it (no bounds tests), each
 * cell listing its robots; head[] holds -1 but for the cells robots are in.
 *
 * The touch cells (cell, gx, gy: a diameter wide, those of kbt's reference walk) only order
 * a robot's contacts: the walk visited the 3 x 3 touch cells around a robot's row by row and
 * each cell's robots highest index first, that is its partners by touch cell (row-major)
 * ascending, then index descending, and collide() sorts them so. */
#define SKIN_RADII 1.0 /* SKIN in robot radii */
typedef struct {
    int gx, gy;   /* the touch cells: gx x gy */
    double cell;
    int bgx, bgy, pitch; /* the list's build grid: bgx x bgy cells inside, rows of pitch = bgx + 2 */
    double bcell, rc2, lim2;
    int *head, *next, *cell_of;
    int valid, oom;          /* valid: the list is of x0, y0; oom: it could not grow (a run fails) */
    int n_pairs, cap_pairs;  /* the list: pairs (pi[k], pj[k]), pi ascending */
    int *pi, *pj, *hit;      /* hit: collide()'s scratch, the pairs touching, then a sentinel */
    int *wall;               /* collide()'s scratch: the robots not clearly inside, then a sentinel */
    double *x0, *y0;
} grid_t;

/* The message grid: robots sorted by cell, so that a row of cells is one contiguous run: cell c
 * holds idx[start[c] .. start[c+1]), at px, py; robot i is at place pos[i].  A counting sort
 * at the first step, then each robot that changed cells moved across the cells between (the
 * order within a cell is free: a sender's candidates are the same set in any order).  The
 * reference build (KSIM_NO_LIST) sorts at every step. */
typedef struct {
    int gx, gy, flat; /* flat: few robots for the cells, all in one run (sorting would cost more) */
    int sorted;       /* start, idx, pos and cell_of are of a sort (the last step's positions) */
    double cell;
    int *start, *idx, *pos, *cell_of, *sel; /* sel, sd2: a sender's candidates in range (scratch) */
    double *px, *py, *sd2;
} sgrid_t;

typedef struct {
    double vx, vy, vbx, vby, w, wb; /* pairs for the solver: (vx, vy), (vbx, vby), (w, wb) */
} body_t;

#ifdef KSIM_PAIRS
/* Two contacts of one wave (no robot in common) as solve2 reads them: each field a pair of
 * lanes, contact 0's and contact 1's.  a, br, bw: the bodies of robot a, and the bodies robot
 * b's velocities are read from and written to (a wall's: ZERO_BODY and SCRATCH_BODY); a
 * lane without a contact is all zeros on DUMMY_BODY, and stays so. */
typedef struct {
    v2d nx, ny, nmass, tmass, bias, jbias, jn, jt, bounce, mu;
    int a[2], br[2], bw[2], k[2]; /* bodies as byte offsets into s->v; k: the contact's place in s->contacts, -1 for none */
} pair_t;
#endif
#ifdef KSIM_QUADS
/* Four contacts sharing no robot as solve4 reads them: pair_t with four lanes (arrays of
 * doubles, not vectors: code outside solve4 is built without AVX).  384 bytes, kept at
 * multiples of 64 bytes (s->quads), so that no 32-byte field straddles two cache lines. */
typedef struct {
    double nx[4], ny[4], nmass[4], tmass[4], bias[4], jbias[4], jn[4], jt[4], bounce[4], mu[4];
    int a[4], br[4], bw[4], k[4];
} quad_t;
#define QUADS_AT(mem) ((quad_t *)(((uintptr_t)(mem) + 63) & ~(uintptr_t)63))
#endif
/* Bodies after the robots' (s->v has n + 3): always zero, written by walls, the empty lanes'. */
#define ZERO_BODY(n) (n)
#define SCRATCH_BODY(n) ((n) + 1)
#define DUMMY_BODY(n) ((n) + 2)

struct ksim_arena {
    int n, stamp, iters, n_contacts, cap_contacts;
    int oom; /* the contacts could not grow (a run fails) */
    int64_t contact_steps; /* contacts solved, summed over steps */
    double hw, hh, r, dt, slop, bias_coef, mu_rr, mu_rw, i_inv, inertia, damp, prev_dt;
    double restitution, rest_threshold;
    double *x, *y, *a, *fx, *fy, *t;
    body_t *v; /* velocities and the bias (position-correction) velocities, together for the solver */
    /* rebuilt at every step: contacts (cells a diameter wide) and messages (P_CELL, a message range) */
    grid_t touch;
    sgrid_t msg;
    cache_t *cache;
    impulse_t *imp;
    contact_t *contacts;
    contact_aux_t *aux;
    int *ab; /* each contact's robots a, b (contact_t's), two ints a contact: what reorder() reads */
    int *order; /* reorder(): the order the contacts are solved in (indices into s->contacts) */
    int *wave_of, *wave_start, *last_wave; /* reorder()'s scratch */
#ifdef KSIM_PAIRS
    pair_t *pairs; /* the contacts two by two (phys_step()) */
    int paired;    /* 0: solve one by one in s->order */
#endif
#ifdef KSIM_QUADS
    int has_avx2;       /* the processor runs solve4 */
    int mark_stamp;     /* group4()'s last group number */
    int *mark;          /* group4(): each robot's latest group number */
    quad_t *quads;      /* the contacts four by four, in crowds (phys_step()): quads_mem aligned to 64 */
    void *quads_mem;
    int64_t quad_contacts; /* contacts solved in quads, summed over steps (tests: the path is taken) */
#endif
};

static void grid_free(grid_t *g)
{
    free(g->head);
    free(g->next);
    free(g->cell_of);
    free(g->pi);
    free(g->pj);
    free(g->hit);
    free(g->wall);
    free(g->x0);
    free(g->y0);
}

/* touch: the touch cells' width; r: the robots' radius */
static int grid_init(grid_t *g, double touch, double r, double hw, double hh, int n)
{
    int i, ncell;
    double skin = SKIN_RADII * r, rc = 2.0 * r + skin, lim = 0.45 * skin;
    g->cell = touch;
    g->gx = (int)ceil(2.0 * hw / touch) + 1;
    g->gy = (int)ceil(2.0 * hh / touch) + 1;
    g->rc2 = rc * rc;
    g->lim2 = lim * lim;
    /* build cells at least RC wide, and no more than about 4M of them */
    g->bcell = rc * 1.0001;
    if (g->bcell < sqrt(4.0 * hw * hh / 4e6)) {
        g->bcell = sqrt(4.0 * hw * hh / 4e6);
    }
#ifdef KSIM_NO_LIST
    g->bcell = touch; /* the reference build: collide() walks the touch cells */
#endif
    g->bgx = (int)ceil(2.0 * hw / g->bcell) + 1;
    g->bgy = (int)ceil(2.0 * hh / g->bcell) + 1;
    g->pitch = g->bgx + 2;
    ncell = g->pitch * (g->bgy + 2);
    g->valid = 0;
    g->oom = 0;
    g->n_pairs = 0;
    g->cap_pairs = 4 * n + 16;
    g->head = malloc(sizeof(int) * (size_t)ncell);
    g->next = malloc(sizeof(int) * ((size_t)n + 1));
    g->cell_of = malloc(sizeof(int) * ((size_t)n + 1));
    g->pi = malloc(sizeof(int) * ((size_t)g->cap_pairs + 1));
    g->pj = malloc(sizeof(int) * ((size_t)g->cap_pairs + 1));
    g->hit = malloc(sizeof(int) * ((size_t)g->cap_pairs + 1));
    g->wall = malloc(sizeof(int) * ((size_t)n + 1));
    g->x0 = calloc((size_t)n + 1, sizeof(double)); /* (not a build's yet: valid is 0) */
    g->y0 = calloc((size_t)n + 1, sizeof(double));
    if (!g->head || !g->next || !g->cell_of || !g->pi || !g->pj || !g->hit || !g->wall || !g->x0 || !g->y0) {
        return 1;
    }
    for (i = 0; i < ncell; i++) {
        g->head[i] = -1;
    }
    for (i = 0; i < n; i++) {
        g->cell_of[i] = 0; /* a border cell */
    }
    g->pi[0] = n; /* an empty list's sentinel */
    return 0;
}

static void sgrid_free(sgrid_t *g)
{
    free(g->start);
    free(g->idx);
    free(g->pos);
    free(g->cell_of);
    free(g->px);
    free(g->py);
    free(g->sel);
    free(g->sd2);
}

static int sgrid_init(sgrid_t *g, double cell, double hw, double hh, int n)
{
    g->cell = cell;
    g->gx = (int)ceil(2.0 * hw / cell) + 1;
    g->gy = (int)ceil(2.0 * hh / cell) + 1;
    g->start = malloc(sizeof(int) * ((size_t)g->gx * g->gy + 1));
    g->idx = malloc(sizeof(int) * ((size_t)n + 1));
    g->pos = malloc(sizeof(int) * ((size_t)n + 1));
    g->sorted = 0;
    g->cell_of = malloc(sizeof(int) * ((size_t)n + 1));
    g->px = malloc(sizeof(double) * ((size_t)n + 1));
    g->py = malloc(sizeof(double) * ((size_t)n + 1));
    g->sel = malloc(sizeof(int) * ((size_t)n + 1));
    g->sd2 = malloc(sizeof(double) * ((size_t)n + 1));
    g->flat = (double)n * n <= 5.0 * g->gx * g->gy; /* about where a sender's scan of all costs the sort */
    if (g->px && g->py) { /* place n: read by scan_row's last pair, never counted */
        g->px[n] = g->py[n] = 0.0;
    }
    return !g->start || !g->idx || !g->pos || !g->cell_of || !g->px || !g->py || !g->sel || !g->sd2;
}

static void arena_free(ksim_arena *s)
{
    if (!s) {
        return;
    }
    free(s->x);
    free(s->v);
    grid_free(&s->touch);
    sgrid_free(&s->msg);
    free(s->cache);
    free(s->imp);
    free(s->contacts);
    free(s->aux);
    free(s->ab);
    free(s->order);
    free(s->wave_of);
    free(s->wave_start);
    free(s->last_wave);
#ifdef KSIM_PAIRS
    free(s->pairs);
#endif
#ifdef KSIM_QUADS
    free(s->mark);
    free(s->quads_mem);
#endif
    free(s);
}

static ksim_arena *arena_new(const double *P, int n)
{
    ksim_arena *s = calloc(1, sizeof *s);
    int i, bad;
    double touch_cell;
    if (!s) {
        return NULL;
    }
    s->n = n;
    s->hw = P[P_HALF_W];
    s->hh = P[P_HALF_H];
    s->r = P[P_RADIUS];
    s->dt = P[P_DT];
    s->slop = P[P_SLOP];
    s->bias_coef = P[P_BIAS_COEF];
    s->iters = (int)P[P_ITERS];
    s->mu_rr = P[P_MU_RR];
    s->mu_rw = P[P_MU_RW];
    s->inertia = P[P_INERTIA];
    s->i_inv = 1.0 / P[P_INERTIA];
    s->damp = P[P_DAMP];
    s->restitution = P[P_RESTITUTION];
    s->rest_threshold = P[P_REST_THRESHOLD];
    /* contact cells at least a diameter wide, and no more than about 4M of them */
    touch_cell = 2.0 * s->r * 1.0001;
    if (touch_cell < sqrt(4.0 * s->hw * s->hh / 4e6)) {
        touch_cell = sqrt(4.0 * s->hw * s->hh / 4e6);
    }
    bad = grid_init(&s->touch, touch_cell, s->r, s->hw, s->hh, n);
    bad |= sgrid_init(&s->msg, P[P_CELL], s->hw, s->hh, n);
    s->x = calloc((size_t)6 * n + 1, sizeof(double));
    s->v = calloc((size_t)n + 3, sizeof(body_t));
    s->cache = malloc(sizeof(cache_t) * (size_t)CACHE_SLOTS * (n + 1));
    s->imp = calloc((size_t)CACHE_SLOTS * (n + 1), sizeof(impulse_t));
    s->cap_contacts = 4 * n + 16;
    s->contacts = malloc(sizeof(contact_t) * (size_t)s->cap_contacts);
    s->aux = malloc(sizeof(contact_aux_t) * (size_t)s->cap_contacts);
    s->ab = malloc(sizeof(int) * 2 * (size_t)s->cap_contacts);
    s->order = malloc(sizeof(int) * (size_t)s->cap_contacts);
    s->wave_of = malloc(sizeof(int) * (size_t)s->cap_contacts);
    s->wave_start = malloc(sizeof(int) * ((size_t)s->cap_contacts + 2));
    s->last_wave = calloc((size_t)n + 1, sizeof(int));
#ifdef KSIM_PAIRS
    s->pairs = malloc(sizeof(pair_t) * (size_t)s->cap_contacts);
    bad |= !s->pairs;
#endif
#ifdef KSIM_QUADS
    __builtin_cpu_init();
    s->has_avx2 = __builtin_cpu_supports("avx2") ? 1 : 0;
    s->mark = calloc((size_t)n + 1, sizeof(int));
    s->quads_mem = malloc(sizeof(quad_t) * (size_t)s->cap_contacts + 64);
    s->quads = QUADS_AT(s->quads_mem);
    bad |= !s->mark || !s->quads_mem;
#endif
    if (bad || !s->x || !s->v || !s->cache || !s->imp || !s->contacts || !s->aux || !s->ab || !s->order ||
        !s->wave_of || !s->wave_start || !s->last_wave) {
        arena_free(s);
        return NULL;
    }
    s->y = s->x + n;
    s->a = s->y + n;
    s->fx = s->a + n;
    s->fy = s->fx + n;
    s->t = s->fy + n;
    for (i = 0; i < CACHE_SLOTS * n; i++) {
        s->cache[i].other = INT32_MIN;
        s->cache[i].stamp = -1000;
    }
    return s;
}

static int cell_at(double cell, int gx, int gy, double hw, double hh, double x, double y)
{
    /* truncation is floor for the cells inside; below zero both clamp to cell 0 */
#if defined(KSIM_V2D) && defined(__SSE2__)
    /* both quotients in one SSE2 division: lane by lane the same sums and quotients, and
     * cvttpd2dq truncates as the (int) casts' cvttsd2si do (INT_MIN alike out of range) */
    const __m128i q = _mm_cvttpd_epi32(_mm_div_pd(_mm_add_pd(_mm_set_pd(y, x), _mm_set_pd(hh, hw)), _mm_set1_pd(cell)));
    int cx = _mm_cvtsi128_si32(q), cy = _mm_cvtsi128_si32(_mm_shuffle_epi32(q, 1));
#else
    int cx = (int)((x + hw) / cell);
    int cy = (int)((y + hh) / cell);
#endif
    cx = cx < 0 ? 0 : cx >= gx ? gx - 1 : cx;
    cy = cy < 0 ? 0 : cy >= gy ? gy - 1 : cy;
    return cy * gx + cx;
}

#ifndef KSIM_NO_LIST
/* sgrid_fill's move of robot i, at place p, across a cell boundary: it swaps places with robot
 * j at place e (that cell's last or first robot); its new place, e. */
HOT int cross(int *idx, int *pos, double *px, double *py, int i, int p, int e)
{
    const int j = idx[e];
    idx[p] = j;
    pos[j] = p;
    px[p] = px[e]; /* (robot j's, whether written this step or to be) */
    py[p] = py[e];
    idx[e] = i; /* (read as j next when i is its next cell's only robot) */
    return e;
}
#endif

static void sgrid_fill(sgrid_t *g, const ksim_arena *s)
{
    int i, c, n = s->n, ncell = g->gx * g->gy;
    int *start = g->start, *idx = g->idx, *pos = g->pos, *cell_of = g->cell_of;
    double *px = g->px, *py = g->py;
    const double *x = s->x, *y = s->y, cell = g->cell, hw = s->hw, hh = s->hh;
    const int gx = g->gx, gy = g->gy;
    if (g->flat) {
        for (i = 0; i < n; i++) {
            cell_of[i] = 0;
            idx[i] = i;
            px[i] = x[i];
            py[i] = y[i];
        }
        return;
    }
#ifndef KSIM_NO_LIST
    if (g->sorted) {
        /* Each robot that changed cells passed from cell to cell to its new one: moving up from
         * cell c, it swaps places with c's last robot, which then becomes the first of c + 1
         * (c + 1 starts a place earlier); moving down, with c's first (c ends a place later).
         * The other robots stay within their cells' places, their px, py carried along (each
         * robot's written at its place when it is visited).  Should the moves cross more cells
         * than a sort costs (robots far from where they were), the sort instead. */
        int budget = ncell + n;
        for (i = 0; i < n; i++) {
            int a = cell_of[i], p = pos[i];
            c = cell_at(cell, gx, gy, hw, hh, x[i], y[i]);
            if (c == a) {
                px[p] = x[i];
                py[p] = y[i];
                continue;
            }
            budget -= a < c ? c - a : a - c;
            if (budget < 0) {
                break;
            }
            cell_of[i] = c;
            for (; a < c; a++) {
                p = cross(idx, pos, px, py, i, p, --start[a + 1]);
            }
            for (; a > c; a--) {
                p = cross(idx, pos, px, py, i, p, start[a]++);
            }
            pos[i] = p;
            px[p] = x[i];
            py[p] = y[i];
        }
        if (i == n) {
            return;
        }
    }
#endif
    memset(start, 0, sizeof(int) * (size_t)ncell);
    for (i = 0; i < n; i++) {
        c = cell_at(cell, gx, gy, hw, hh, x[i], y[i]);
        cell_of[i] = c;
        start[c]++;
    }
    for (c = 1; c < ncell; c++) { /* start[c]: the end of cell c */
        start[c] += start[c - 1];
    }
    start[ncell] = n;
    /* scatter from the last robot, moving each cell's end down to its start */
    for (i = n - 1; i >= 0; i--) {
        int k = --start[cell_of[i]];
        idx[k] = i;
        pos[i] = k;
        px[k] = x[i];
        py[k] = y[i];
    }
    g->sorted = 1;
}

/* The list grown to twice its room; 1 if memory ran out. */
static int grid_grow(grid_t *g)
{
    size_t cap = 2 * (size_t)g->cap_pairs;
    int *pi, *pj, *hit;
    if (cap > 0x3fffffff) {
        return 1;
    }
    pi = realloc(g->pi, sizeof(int) * (cap + 1));
    if (pi) {
        g->pi = pi;
    }
    pj = realloc(g->pj, sizeof(int) * (cap + 1));
    if (pj) {
        g->pj = pj;
    }
    hit = realloc(g->hit, sizeof(int) * (cap + 1));
    if (hit) {
        g->hit = hit;
    }
    if (!pi || !pj || !hit) {
        return 1;
    }
    g->cap_pairs = (int)cap;
    return 0;
}

/* The contacts' candidates for the current positions: the list, rebuilt if a robot has moved
 * more than LIM since its build (or it has none). */
static void grid_fill(grid_t *g, const ksim_arena *s)
{
    int i, j, c, dx, dy, np, n = s->n, moved = !g->valid;
    const double *x = s->x, *y = s->y;
    i = 0;
#if defined(__SSE2__) && !defined(KSIM_SCALAR)
    { /* two robots a vector, each lane the scalar test below (cmpnle: !(d2 <= lim2), NaN true) */
        const __m128d L = _mm_set1_pd(g->lim2);
        __m128d any = _mm_setzero_pd();
        for (; i + 1 < n; i += 2) {
            const __m128d ddx = _mm_sub_pd(_mm_loadu_pd(x + i), _mm_loadu_pd(g->x0 + i));
            const __m128d ddy = _mm_sub_pd(_mm_loadu_pd(y + i), _mm_loadu_pd(g->y0 + i));
            any = _mm_or_pd(any, _mm_cmpnle_pd(_mm_add_pd(_mm_mul_pd(ddx, ddx), _mm_mul_pd(ddy, ddy)), L));
        }
        moved |= _mm_movemask_pd(any) != 0;
    }
#endif
    for (; i < n; i++) { /* not a branch a robot: a flag (NaN positions count as moved) */
        double ddx = x[i] - g->x0[i], ddy = y[i] - g->y0[i];
        moved |= !(ddx * ddx + ddy * ddy <= g->lim2);
    }
#ifdef KSIM_NO_LIST
    moved = 1;
#endif
    if (!moved || g->oom) {
        return;
    }
    for (i = 0; i < n; i++) { /* empty the cells of the last build */
        g->head[g->cell_of[i]] = -1;
    }
    for (i = 0; i < n; i++) {
        int cx = (int)((x[i] + s->hw) / g->bcell), cy = (int)((y[i] + s->hh) / g->bcell);
        cx = cx < 0 ? 0 : cx >= g->bgx ? g->bgx - 1 : cx;
        cy = cy < 0 ? 0 : cy >= g->bgy ? g->bgy - 1 : cy;
        c = (cy + 1) * g->pitch + cx + 1;
        g->cell_of[i] = c;
        g->next[i] = g->head[c];
        g->head[c] = i;
        g->x0[i] = x[i];
        g->y0[i] = y[i];
    }
#ifdef KSIM_NO_LIST
    (void)j, (void)dx, (void)dy, (void)np;
    return;
#endif
    /* the pairs i < j within RC, i ascending (a cell lists its robots highest index first: the
     * partners above i lead) */
    np = 0;
    {
        /* the grid in locals (the list's stores cannot alias them); each candidate written at
         * np, kept (np advanced) without a branch when within RC: place np <= cap_pairs exists
         * (the arrays have room for the sentinel), and the list grows only for a pair kept there */
        const int *head = g->head, *next = g->next, *cell_of = g->cell_of, pitch = g->pitch;
        const double rc2 = g->rc2;
        int *pi = g->pi, *pj = g->pj, cap = g->cap_pairs;
        for (i = 0; i < n; i++) {
            const double xi = x[i], yi = y[i];
            for (dy = -1; dy <= 1; dy++) {
                const int *row = head + cell_of[i] + dy * pitch;
                for (dx = -1; dx <= 1; dx++) {
                    for (j = row[dx]; j > i; j = next[j]) {
                        const double ddx = x[j] - xi, ddy = y[j] - yi;
                        const int in = ddx * ddx + ddy * ddy < rc2;
                        pi[np] = i;
                        pj[np] = j;
                        if (np == cap && in) {
                            if (grid_grow(g)) {
                                g->oom = 1;
                                g->n_pairs = 0;
                                g->pi[0] = n;
                                return;
                            }
                            pi = g->pi;
                            pj = g->pj;
                            cap = g->cap_pairs;
                        }
                        np += in;
                    }
                }
            }
        }
    }
    g->pi[np] = n; /* the sentinel: a robot after all */
    g->n_pairs = np;
    g->valid = 1;
}

/* Robot j's touch cell, row-major (cell_at's). */
HOT int touch_cell_of(const grid_t *g, const ksim_arena *s, int j)
{
    int cx = (int)((s->x[j] + s->hw) / g->cell), cy = (int)((s->y[j] + s->hh) / g->cell);
    cx = cx < 0 ? 0 : cx >= g->gx ? g->gx - 1 : cx;
    cy = cy < 0 ? 0 : cy >= g->gy ? g->gy - 1 : cy;
    return cy * g->gx + cx;
}

/* Both grids of the current positions. */
static void grid_build(ksim_arena *s)
{
    grid_fill(&s->touch, s);
    sgrid_fill(&s->msg, s);
}

/* The cache slot of pair (i, other), an index into s->cache and s->imp: found (with its
 * impulses), or a fresh one. */
static size_t cache_slot(ksim_arena *s, int i, int other, int *age)
{
    size_t base = (size_t)CACHE_SLOTS * i;
    cache_t *c = s->cache + base;
    int k, victim = 0;
#if defined(__SSE2__) && defined(__GNUC__) && !defined(KSIM_SCALAR)
    {
        /* All slots at once, two a vector (other, stamp, other, stamp), without a branch a slot
         * (where a pair's slot lies is a coin toss to a predictor): slot k matches when
         * c[k].other == other and s->stamp - c[k].stamp <= PERSIST, that is c[k].stamp >
         * s->stamp - PERSIST - 1 (stamps run from -1000 to the step count: no overflow); bit 2k of
         * mask is slot k's, so the first match is the lowest bit. */
        const __m128i O = _mm_set1_epi32(other), T = _mm_set1_epi32(s->stamp - PERSIST - 1);
        unsigned mask = 0;
        for (k = 0; k < CACHE_SLOTS; k += 2) {
            const __m128i v = _mm_loadu_si128((const __m128i *)(c + k));
            const __m128i hit = _mm_and_si128(_mm_cmpeq_epi32(v, O), _mm_srli_epi64(_mm_cmpgt_epi32(v, T), 32));
            mask |= (unsigned)(_mm_movemask_ps(_mm_castsi128_ps(hit)) & 5)
                    << (2 * k);
        }
        if (mask) {
            k = __builtin_ctz(mask) >> 1;
            *age = s->stamp - c[k].stamp;
            return base + k;
        }
        for (k = 1; k < CACHE_SLOTS; k++) { /* the first oldest */
            victim = c[k].stamp < c[victim].stamp ? k : victim;
        }
    }
#else
    for (k = 0; k < CACHE_SLOTS; k++) {
        if (c[k].other == other && s->stamp - c[k].stamp <= PERSIST) {
            *age = s->stamp - c[k].stamp;
            return base + k;
        }
        if (c[k].stamp < c[victim].stamp) {
            victim = k;
        }
    }
#endif
    c[victim].other = other;
    s->imp[base + victim].jn = 0.0;
    s->imp[base + victim].jt = 0.0;
    *age = -1;
    return base + victim;
}

/* Room for twice as many contacts; 1 if memory ran out.  (Each step's contacts are found anew:
 * nothing points into these arrays across steps, and within a step only indices do.) */
COLD int contacts_grow(ksim_arena *s)
{
    size_t cap = 2 * (size_t)s->cap_contacts;
    int bad = 0;
    void *p;
    if (cap > 0x3fffffff) {
        return 1;
    }
#define GROW(field, size)                    \
    p = realloc(s->field, (size));           \
    if (p) {                                 \
        s->field = p;                        \
    }                                        \
    bad |= !p;
    GROW(contacts, sizeof(contact_t) * cap)
    GROW(aux, sizeof(contact_aux_t) * cap)
    GROW(ab, sizeof(int) * 2 * cap)
    GROW(order, sizeof(int) * cap)
    GROW(wave_of, sizeof(int) * cap)
    GROW(wave_start, sizeof(int) * (cap + 2))
#ifdef KSIM_PAIRS
    GROW(pairs, sizeof(pair_t) * cap)
#endif
#ifdef KSIM_QUADS
    GROW(quads_mem, sizeof(quad_t) * cap + 64)
    s->quads = QUADS_AT(s->quads_mem);
#endif
#undef GROW
    if (!bad) {
        s->cap_contacts = (int)cap;
    }
    return bad;
}

/* Room for k more contacts (grown if need be); 0 if memory ran out.  (Discs pressed together:
 * a disc touches at most 6 others only while they do not overlap.) */
HOT int room(ksim_arena *s, int k)
{
    while (s->n_contacts + k > s->cap_contacts) {
        if (contacts_grow(s)) {
            s->oom = 1;
            return 0;
        }
    }
    return 1;
}

/* A contact, where there is room for it (room()). */
/* A new contact of robots a, b (b < 0: wall -1-b) where there is room for it (room()): its
 * place, its cache slot and impulses; its index.  add_contact_math then computes its numbers. */
HOT int add_contact_book(ksim_arena *s, int a, int b)
{
    contact_t *c;
    contact_aux_t *x;
    double age_jn, age_jt;
    int age, ci = s->n_contacts++;
    size_t k;
    impulse_t *slot;
    x = s->aux + ci;
    c = s->contacts + ci;
    s->ab[2 * ci] = a;
    s->ab[2 * ci + 1] = b;
    c->a = a;
    c->b = b;
    k = cache_slot(s, a, b, &age);
    slot = s->imp + k;
    age_jn = slot->jn;
    age_jt = slot->jt;
    /* Chipmunk: a pair touching last step is warm started; one that touched two
     * or three steps ago starts from its old impulses without the warm start. */
    x->warm = age == 1;
    c->jn = age > 0 ? age_jn : 0.0;
    c->jt = age > 0 ? age_jt : 0.0;
    s->cache[k].stamp = s->stamp;
    x->slot = slot;
    c->jbias = 0.0;
    c->bounce = 0.0;
    return ci;
}

/* Prestep: contact c's normal, effective masses along the normal and the tangent, bias velocity
 * (pair_math below computes the same for robot pairs, two at a time). */
HOT void add_contact_math(ksim_arena *s, contact_t *c, double nx, double ny, double r1x, double r1y, double r2x,
                          double r2y, double dist)
{
    const int b = c->b;
    double kn, kt, cr1, cr2, bi_inv;
    c->nx = nx;
    c->ny = ny;
    bi_inv = b >= 0 ? s->i_inv : 0.0;
    cr1 = r1x * ny - r1y * nx;
    cr2 = r2x * ny - r2y * nx;
    kn = 1.0 + s->i_inv * cr1 * cr1 + (b >= 0 ? 1.0 + bi_inv * cr2 * cr2 : 0.0);
    cr1 = r1x * nx + r1y * ny; /* cross(r, perp(n)) = dot(r, n) */
    cr2 = r2x * nx + r2y * ny;
    kt = 1.0 + s->i_inv * cr1 * cr1 + (b >= 0 ? 1.0 + bi_inv * cr2 * cr2 : 0.0);
    c->nmass = 1.0 / kn;
    c->tmass = 1.0 / kt;
    c->bias = -s->bias_coef * MIN(0.0, dist + s->slop) / s->dt;
}

/* A contact, where there is room for it (room()). */
static void add_contact(ksim_arena *s, int a, int b, double nx, double ny, double r1x, double r1y, double r2x,
                        double r2y, double dist)
{
    const int ci = add_contact_book(s, a, b);
    add_contact_math(s, s->contacts + ci, nx, ny, r1x, r1y, r2x, r2y, dist);
}

/* The unit normal from robot a to robot b, (ddx, ddy) = x_b - x_a at distance d; (1, 0) where
 * the two coincide. */
HOT void pair_normal(double ddx, double ddy, double d, double *nx, double *ny)
{
    if (d != 0.0) {
        *nx = ddx * (1.0 / d);
        *ny = ddy * (1.0 / d);
    } else {
        *nx = 1.0;
        *ny = 0.0;
    }
}

/* The numbers of robot pair contact c from (ddx, ddy) = x_b - x_a and its square length d2:
 * touch_pair's normal, then add_contact_math. */
HOT void pair_math1(ksim_arena *s, contact_t *c, double ddx, double ddy, double d2)
{
    double r = s->r, d = sqrt_sd(d2), nx, ny;
    pair_normal(ddx, ddy, d, &nx, &ny);
    add_contact_math(s, c, nx, ny, nx * r, ny * r, -nx * r, -ny * r, d - 2.0 * r);
}

#ifndef KSIM_NO_LIST
/* pair_math1 of the robot pair contacts pend[0 .. np), whose nx, ny, bias hold ddx, ddy, d2
 * (collide's), two at a time where SSE2 is: each lane the scalar operations (sqrtpd, divpd,
 * minpd are sqrtsd, divsd, minsd lane by lane; a select replaces the branch on d != 0), so that
 * the contacts' chains of square roots and divisions overlap instead of queueing. */
static void pair_math(ksim_arena *s, const int *pend, int np)
{
    contact_t *cs = s->contacts;
    int q = 0;
#if defined(__SSE2__) && !defined(KSIM_SCALAR)
    const double r = s->r;
    const __m128d R = _mm_set1_pd(r), R2 = _mm_set1_pd(2.0 * r), I = _mm_set1_pd(s->i_inv), ONE = _mm_set1_pd(1.0);
    const __m128d ZERO = _mm_setzero_pd(), SLOP = _mm_set1_pd(s->slop), NBC = _mm_set1_pd(-s->bias_coef);
    const __m128d DT = _mm_set1_pd(s->dt), SIGN = _mm_set1_pd(-0.0);
    for (; q + 1 < np; q += 2) {
        contact_t *c0 = cs + pend[q], *c1 = cs + pend[q + 1];
        const __m128d ddx = _mm_set_pd(c1->nx, c0->nx), ddy = _mm_set_pd(c1->ny, c0->ny);
        const __m128d d = _mm_sqrt_pd(_mm_set_pd(c1->bias, c0->bias)), inv = _mm_div_pd(ONE, d);
        const __m128d nz = _mm_cmpneq_pd(d, ZERO); /* d != 0.0: the normal, else (1, 0) */
        const __m128d nx = _mm_or_pd(_mm_and_pd(nz, _mm_mul_pd(ddx, inv)), _mm_andnot_pd(nz, ONE));
        const __m128d ny = _mm_and_pd(nz, _mm_mul_pd(ddy, inv));
        const __m128d r1x = _mm_mul_pd(nx, R), r1y = _mm_mul_pd(ny, R);
        const __m128d r2x = _mm_mul_pd(_mm_xor_pd(nx, SIGN), R), r2y = _mm_mul_pd(_mm_xor_pd(ny, SIGN), R);
        const __m128d dist = _mm_sub_pd(d, R2);
        __m128d cr1 = _mm_sub_pd(_mm_mul_pd(r1x, ny), _mm_mul_pd(r1y, nx));
        __m128d cr2 = _mm_sub_pd(_mm_mul_pd(r2x, ny), _mm_mul_pd(r2y, nx));
        const __m128d kn = _mm_add_pd(_mm_add_pd(ONE, _mm_mul_pd(_mm_mul_pd(I, cr1), cr1)),
                                      _mm_add_pd(ONE, _mm_mul_pd(_mm_mul_pd(I, cr2), cr2)));
        __m128d kt, nmass, tmass, bias;
        cr1 = _mm_add_pd(_mm_mul_pd(r1x, nx), _mm_mul_pd(r1y, ny));
        cr2 = _mm_add_pd(_mm_mul_pd(r2x, nx), _mm_mul_pd(r2y, ny));
        kt = _mm_add_pd(_mm_add_pd(ONE, _mm_mul_pd(_mm_mul_pd(I, cr1), cr1)),
                        _mm_add_pd(ONE, _mm_mul_pd(_mm_mul_pd(I, cr2), cr2)));
        nmass = _mm_div_pd(ONE, kn);
        tmass = _mm_div_pd(ONE, kt);
        bias = _mm_div_pd(_mm_mul_pd(NBC, _mm_min_pd(ZERO, _mm_add_pd(dist, SLOP))), DT);
        _mm_storel_pd(&c0->nx, nx);
        _mm_storeh_pd(&c1->nx, nx);
        _mm_storel_pd(&c0->ny, ny);
        _mm_storeh_pd(&c1->ny, ny);
        _mm_storel_pd(&c0->nmass, nmass);
        _mm_storeh_pd(&c1->nmass, nmass);
        _mm_storel_pd(&c0->tmass, tmass);
        _mm_storeh_pd(&c1->tmass, tmass);
        _mm_storel_pd(&c0->bias, bias);
        _mm_storeh_pd(&c1->bias, bias);
    }
#endif
    for (; q < np; q++) {
        contact_t *c = cs + pend[q];
        pair_math1(s, c, c->nx, c->ny, c->bias);
    }
}

#endif

/* The contact of robots i < j, at (ddx, ddy) = x_j - x_i, d2 its square length, touching. */
HOT void touch_pair(ksim_arena *s, int i, int j, double ddx, double ddy, double d2)
{
    double r = s->r, d = sqrt_sd(d2), nx, ny;
    pair_normal(ddx, ddy, d, &nx, &ny);
    add_contact(s, i, j, nx, ny, nx * r, ny * r, -nx * r, -ny * r, d - 2.0 * r);
}

/* Robot i's wall contacts, at (xi, yi): segments (-hw,-hh)-(hw,-hh), (hw,-hh)-(hw,hh),
 * (hw,hh)-(-hw,hh), (-hw,hh)-(-hw,-hh), the exact test (collide() calls it for robots not clearly
 * inside). */
HOT void wall_contacts(ksim_arena *s, int i, double xi, double yi, double r, double hw, double hh)
{
    int k;
    double ddx, ddy, d2, d, nx, ny;
    for (k = 0; k < 4; k++) {
        double ax, ay, bx, by, sx, sy, tt, px, py;
        ax = (k == 0 || k == 3) ? -hw : hw;
        ay = (k == 0 || k == 1) ? -hh : hh;
        bx = (k == 0 || k == 1) ? hw : -hw;
        by = (k == 0 || k == 3) ? -hh : hh;
        sx = bx - ax;
        sy = by - ay;
        tt = (sx * (xi - ax) + sy * (yi - ay)) / (sx * sx + sy * sy);
        tt = tt < 0.0 ? 0.0 : tt > 1.0 ? 1.0 : tt;
        px = ax + sx * tt;
        py = ay + sy * tt;
        ddx = px - xi;
        ddy = py - yi;
        d2 = ddx * ddx + ddy * ddy;
        if (d2 < r * r) {
            d = sqrt(d2);
            if (d != 0.0) {
                nx = ddx * (1.0 / d);
                ny = ddy * (1.0 / d);
            } else { /* the segment's normal, pointing out of the arena */
                nx = sy / sqrt(sx * sx + sy * sy);
                ny = -sx / sqrt(sx * sx + sy * sy);
            }
            if (room(s, 1)) {
                add_contact(s, i, WALL(k), nx, ny, nx * r, ny * r, px, py, d - r);
            }
        }
    }
}

/* Contacts at the current positions: robot i's walls, then its partners above it. */
static void collide(ksim_arena *s)
{
    int i, j, k, h, m;
    double r = s->r, md2 = 4.0 * r * r, xi, yi, ddx, ddy, d2;
    /* the list and positions in locals: add_contact's stores cannot alias them */
    const double *x = s->x, *y = s->y;
    const int *pi = s->touch.pi, *pj = s->touch.pj, np = s->touch.n_pairs;
    int *hit = s->touch.hit, *wl = s->touch.wall;
    int n = s->n, n_pend = 0;
    /* the arena's bounds, and those a robot clearly inside lies within, in locals too */
    const double hw = s->hw, hh = s->hh, in_x = hw - 1.01 * r, in_y = hh - 1.01 * r;
    s->n_contacts = 0;
    /* The list's pairs touching, in its order (i ascending), without a branch a pair; then a
     * sentinel.  The distances are the walk's: the same operations on the same values. */
    m = 0;
    for (k = 0; k < np; k++) {
        ddx = x[pj[k]] - x[pi[k]];
        ddy = y[pj[k]] - y[pi[k]];
        d2 = ddx * ddx + ddy * ddy;
        hit[m] = k;
        m += d2 < md2;
    }
    hit[m] = np; /* pi[np] = n */
#ifdef KSIM_NO_LIST
    for (i = 0; i < n; i++) {
        xi = x[i];
        yi = y[i];
        /* walls: a robot clearly inside touches none */
        if (!(fabs(xi) < in_x && fabs(yi) < in_y)) {
            wall_contacts(s, i, xi, yi, r, hw, hh);
        }
        /* the reference build of tests/test_csim_layout.py: the walk of the 3 x 3 touch cells */
        {
            const int *head = s->touch.head, *next = s->touch.next, pitch = s->touch.pitch;
            int dx, dy;
            for (dy = -1; dy <= 1; dy++) {
                const int *row = head + s->touch.cell_of[i] + dy * pitch;
                for (dx = -1; dx <= 1; dx++) {
                    /* a cell lists its robots highest index first: the partners above i lead */
                    for (j = row[dx]; j > i; j = next[j]) {
                        ddx = x[j] - xi;
                        ddy = y[j] - yi;
                        d2 = ddx * ddx + ddy * ddy;
                        if (d2 < md2 && room(s, 1)) {
                            touch_pair(s, i, j, ddx, ddy, d2);
                        }
                    }
                }
            }
        }
    }
    (void)h, (void)wl, (void)n_pend;
#else
    /* The robots not clearly inside (their walls may touch), ascending, without a branch a
     * robot; then a sentinel. */
    m = 0;
    i = 0;
#if defined(__SSE2__) && !defined(KSIM_SCALAR)
    { /* two robots a vector: fabs as the sign bit cleared, each lane's compares the scalar ones */
        const __m128d ABS = _mm_castsi128_pd(_mm_set1_epi64x(0x7FFFFFFFFFFFFFFFll));
        const __m128d IX = _mm_set1_pd(in_x), IY = _mm_set1_pd(in_y);
        for (; i + 1 < n; i += 2) {
            const __m128d ax = _mm_and_pd(_mm_loadu_pd(x + i), ABS), ay = _mm_and_pd(_mm_loadu_pd(y + i), ABS);
            const int inside = _mm_movemask_pd(_mm_and_pd(_mm_cmplt_pd(ax, IX), _mm_cmplt_pd(ay, IY)));
            wl[m] = i;
            m += !(inside & 1);
            wl[m] = i + 1;
            m += !(inside & 2);
        }
    }
#endif
    for (; i < n; i++) {
        wl[m] = i;
        m += !((fabs(x[i]) < in_x) & (fabs(y[i]) < in_y));
    }
    wl[m] = n;
    /* The robots with walls or partners to test, ascending (the two lists merged): a robot's
     * walls, then its partners above it.  Robots with neither cost nothing, and no branch a
     * robot guesses whether one has. */
    h = 0;
    m = 0;
    for (;;) {
        const int ih = pi[hit[h]], iw = wl[m];
        i = ih < iw ? ih : iw;
        if (i >= n) {
            break;
        }
        xi = x[i];
        yi = y[i];
        if (iw == i) {
            wall_contacts(s, i, xi, yi, r, hw, hh);
            m++;
        }
        /* robot i's partners above it, hit[h .. h1), sorted as the touch cells' walk visited them */
        if (ih == i) {
            int h1 = h + 1, q, t;
            while (pi[hit[h1]] == i) {
                h1++;
            }
            for (q = h + 1; q < h1; q++) { /* insertion sort: touch cell ascending, then index descending */
                int p = hit[q], c = touch_cell_of(&s->touch, s, pj[p]);
                for (t = q; t > h; t--) {
                    int o = hit[t - 1], oc = touch_cell_of(&s->touch, s, pj[o]);
                    if (oc < c || (oc == c && pj[o] > pj[p])) {
                        break;
                    }
                    hit[t] = o;
                }
                hit[t] = p;
            }
            /* the contacts in order, their numbers after the walk (pair_math: touch_pair's, two at
             * a time); meanwhile a contact's nx, ny, bias hold its ddx, ddy, d2, and s->order
             * (reorder()'s, written after collide()) lists them */
            for (q = room(s, h1 - h) ? h : h1; q < h1; q++) {
                const int ci = add_contact_book(s, i, pj[hit[q]]);
                contact_t *c = s->contacts + ci;
                j = pj[hit[q]];
                ddx = x[j] - xi;
                ddy = y[j] - yi;
                c->nx = ddx;
                c->ny = ddy;
                c->bias = ddx * ddx + ddy * ddy;
                s->order[n_pend++] = ci;
            }
            h = h1;
        }
    }
    pair_math(s, s->order, n_pend);
#endif
}

/* j on body b at r, -j on body a at r1 (b < 0: a wall, immovable). */
HOT void apply(ksim_arena *s, const contact_t *c, double jx, double jy)
{
    int a = c->a, b = c->b;
    double r1x = c->nx * s->r, r1y = c->ny * s->r;
    s->v[a].vx -= jx;
    s->v[a].vy -= jy;
    s->v[a].w -= s->i_inv * (r1x * jy - r1y * jx);
    if (b >= 0) {
        double r2x = -r1x, r2y = -r1y; /* collide's -nx r, -ny r */
        s->v[b].vx += jx;
        s->v[b].vy += jy;
        s->v[b].w += s->i_inv * (r2x * jy - r2y * jx);
    }
}

#ifdef KSIM_V2D
/* solve() in pairs of lanes, operation for operation the scalar one below (which is the
 * reference and what other compilers build): each lane computes one of its scalar
 * expressions, rewritten only by exact identities of IEEE arithmetic (a - b c = a + (-b) c,
 * -(a - b) = -a + b, a + b = b + a; r2 = -r1, so robot b's cross products are robot a's
 * negated). */
HOT void solve(body_t *restrict v, contact_t *restrict c, double i_inv, double r, double mu_rr, double mu_rw)
{
    const int b = c->b;
    body_t *A = v + c->a;
    const double nx = c->nx, ny = c->ny;
    const double nmass = c->nmass, jbn_old = c->jbias, jn_old = c->jn, jt_old = c->jt;
    const v2d n = {nx, ny}, nt = {ny, nx}, r1 = {nx * r, ny * r};
    const v2d p1 = {-r1[1], r1[0]}; /* perp(r1): v + w perp(r1) is the contact point's velocity */
    v2d *Av = (v2d *)&A->vx, *Ab = (v2d *)&A->vbx, *Aw = (v2d *)&A->w;
    v2d va = *Av, vba = *Ab, wa = *Aw, vb1, vr1, vb2 = {0.0, 0.0}, vr2 = {0.0, 0.0}, dvb, vr, t, bv, jv, cr;
    double vbn, vrn, vrt, jbn, jb_new, jn, jn_new, jt, jt_new, jt_max, djn, djt;
    vb1 = vba + p1 * SPLAT(wa[1]);
    vr1 = va + p1 * SPLAT(wa[0]);
    if (b >= 0) {
        const body_t *B = v + b;
        const v2d p2 = -p1; /* perp(r2) */
        vb2 = *(const v2d *)&B->vbx + p2 * SPLAT(B->wb);
        vr2 = *(const v2d *)&B->vx + p2 * SPLAT(B->w);
    }
    dvb = vb2 - vb1;
    t = dvb * n;
    vbn = t[0] + t[1];
    vr = vr2 - vr1;
    t = vr * n;
    vrn = t[0] + t[1];
    t = vr * nt;
    vrt = -t[0] + t[1];
    jbn = (c->bias - vbn) * nmass;
    jb_new = max_sd(jbn_old + jbn, 0.0);
    jn = (c->bounce - vrn) * nmass;
    jn_new = max_sd(jn_old + jn, 0.0);
    jt_max = (b >= 0 ? mu_rr : mu_rw) * jn_new;
    jt = -vrt * c->tmass;
    jt_new = MIN(MAX(jt_old + jt, -jt_max), jt_max);
    c->jbias = jb_new;
    c->jn = jn_new;
    c->jt = jt_new;
    bv = n * SPLAT(jb_new - jbn_old);
    djn = jn_new - jn_old;
    djt = jt_new - jt_old;
    {
        const v2d sgn = {-1.0, 1.0};
        jv = n * SPLAT(djn) + (nt * SPLAT(djt)) * sgn; /* (nx djn - ny djt, ny djn + nx djt) */
    }
    {
        const v2d jb_y = {jv[1], bv[1]}, jb_x = {jv[0], bv[0]};
        cr = (SPLAT(r1[0]) * jb_y - SPLAT(r1[1]) * jb_x) * SPLAT(i_inv); /* i_inv (r1 x j, r1 x b): the (w, wb) lanes */
    }
    *Ab = vba - bv;
    *Av = va - jv;
    *Aw = wa - cr;
    if (b >= 0) {
        body_t *B = v + b;
        v2d *Bv = (v2d *)&B->vx, *Bb = (v2d *)&B->vbx, *Bw = (v2d *)&B->w;
        *Bb = *Bb + bv;
        *Bv = *Bv + jv;
        *Bw = *Bw - cr; /* + i_inv (r2 x .) = + i_inv (-(r1 x .)) */
    }
}

#ifdef KSIM_PAIRS
/* The scalar solve() below on two contacts at once, one in each lane: each lane's operations
 * are that solve()'s, in its order, so each lane computes exactly its contact's bits (GCC's
 * and Clang's lane-wise + - * are the scalar IEEE operations, max_pd / min_pd are maxsd /
 * minsd lane by lane: see max_sd; a wall lane reads robot b's velocities from ZERO_BODY, which
 * gives the scalar code's zeros, and writes them to SCRATCH_BODY).  The two contacts share no
 * robot, so solving them together is solving one after the other. */
HOT v2d lanes_lo(v2d p, v2d q) { return (v2d){p[0], q[0]}; }
HOT v2d lanes_hi(v2d p, v2d q) { return (v2d){p[1], q[1]}; }
#ifdef __SSE2__
HOT v2d max_pd(v2d a, v2d b) { return (v2d)_mm_max_pd((__m128d)a, (__m128d)b); }
HOT v2d min_pd(v2d a, v2d b) { return (v2d)_mm_min_pd((__m128d)a, (__m128d)b); }
#else
HOT v2d max_pd(v2d a, v2d b) { return (v2d){MAX(a[0], b[0]), MAX(a[1], b[1])}; }
HOT v2d min_pd(v2d a, v2d b) { return (v2d){MIN(a[0], b[0]), MIN(a[1], b[1])}; }
#endif

/* The impulses of a contact's round (solve()'s), for solve2's pair of lanes and solve4's four
 * alike: from the relative velocities vbn, vrx, vry (the caller's locals, of the lanes' vector
 * type, as are the results) to the clamped accumulated impulses, stored in contact record C by
 * ST (read by LD), and their changes db, bx, by, djn, djt, jx, jy.  Lane-wise + - * and
 * MAXV/MINV (maxpd/minpd) are the scalar operations lane by lane. */
#define IMPULSES(C, LD, ST, MAXV, MINV)                         \
    do {                                                        \
        vrn = vrx * nx + vry * ny;                              \
        vrt = -vrx * ny + vry * nx;                             \
        jbn = (LD((C)->bias) - vbn) * LD((C)->nmass);           \
        jb_new = MAXV(jbn_old + jbn, zero);                     \
        jn = (LD((C)->bounce) - vrn) * LD((C)->nmass);          \
        jn_new = MAXV(jn_old + jn, zero);                       \
        jt_max = LD((C)->mu) * jn_new;                          \
        jt = -vrt * LD((C)->tmass);                             \
        jt_new = MINV(MAXV(jt_old + jt, -jt_max), jt_max);      \
        ST((C)->jbias, jb_new);                                 \
        ST((C)->jn, jn_new);                                    \
        ST((C)->jt, jt_new);                                    \
        db = jb_new - jbn_old;                                  \
        bx = nx * db;                                           \
        by = ny * db;                                           \
        djn = jn_new - jn_old;                                  \
        djt = jt_new - jt_old;                                  \
        jx = nx * djn - ny * djt;                               \
        jy = nx * djt + ny * djn;                               \
    } while (0)
#define PAIR_LD(x) (x)
#define PAIR_ST(x, val) ((x) = (val))

HOT void solve2(body_t *restrict v, pair_t *restrict p, double i_inv_, double r_)
{
#define BODY_AT(off) ((body_t *)((char *)v + (off)))
    body_t *A0 = BODY_AT(p->a[0]), *A1 = BODY_AT(p->a[1]), *W0 = BODY_AT(p->bw[0]), *W1 = BODY_AT(p->bw[1]);
    const body_t *B0 = BODY_AT(p->br[0]), *B1 = BODY_AT(p->br[1]);
#undef BODY_AT
    const v2d r = SPLAT(r_), i_inv = SPLAT(i_inv_), zero = SPLAT(0.0);
    const v2d nx = p->nx, ny = p->ny, jbn_old = p->jbias, jn_old = p->jn, jt_old = p->jt;
    const v2d r1x = nx * r, r1y = ny * r; /* r2 = -r1: robot b's products are robot a's negated */
    v2d vbn, vrx, vry, vrn, vrt, jbn, jb_new, jn, jn_new, jt, jt_new, jt_max, db, bx, by, djn, djt, jx, jy;
    {
        /* the bodies' velocities, lane 0 from contact 0's bodies, lane 1 from contact 1's */
        const v2d a01 = *(const v2d *)&A0->vx, a23 = *(const v2d *)&A0->vbx, a45 = *(const v2d *)&A0->w;
        const v2d b01 = *(const v2d *)&A1->vx, b23 = *(const v2d *)&A1->vbx, b45 = *(const v2d *)&A1->w;
        const v2d c01 = *(const v2d *)&B0->vx, c23 = *(const v2d *)&B0->vbx, c45 = *(const v2d *)&B0->w;
        const v2d d01 = *(const v2d *)&B1->vx, d23 = *(const v2d *)&B1->vbx, d45 = *(const v2d *)&B1->w;
        const v2d awb = lanes_hi(a45, b45), aw = lanes_lo(a45, b45), bwb = lanes_hi(c45, d45), bw = lanes_lo(c45, d45);
        const v2d vb1x = lanes_lo(a23, b23) - r1y * awb, vb1y = lanes_hi(a23, b23) + r1x * awb;
        const v2d vr1x = lanes_lo(a01, b01) - r1y * aw, vr1y = lanes_hi(a01, b01) + r1x * aw;
        /* v - r2y w = v - (-(r1y w)) = v + r1y w, and v + r2x w = v - r1x w, exactly */
        const v2d vb2x = lanes_lo(c23, d23) + r1y * bwb, vb2y = lanes_hi(c23, d23) - r1x * bwb;
        const v2d vr2x = lanes_lo(c01, d01) + r1y * bw, vr2y = lanes_hi(c01, d01) - r1x * bw;
        vbn = (vb2x - vb1x) * nx + (vb2y - vb1y) * ny;
        vrx = vr2x - vr1x;
        vry = vr2y - vr1y;
    }
    IMPULSES(p, PAIR_LD, PAIR_ST, max_pd, min_pd);
    {
        /* each body's fields and their changes, lane by lane: a -= (bx, by), (jx, jy) and
         * i_inv (r1 x b, r1 x j); b (read from br, written to bw) += the same with r2, where
         * i_inv (r2 x j) = i_inv (-(r1x jy) - -(r1y jx)) = -(i_inv (r1 x j)) exactly (rounding
         * commutes with negation), so b's w, wb change by -ca, -cab */
        const v2d ca = i_inv * (r1x * jy - r1y * jx), cab = i_inv * (r1x * by - r1y * bx);
        *(v2d *)&A0->vx = *(const v2d *)&A0->vx - lanes_lo(jx, jy);
        *(v2d *)&A0->vbx = *(const v2d *)&A0->vbx - lanes_lo(bx, by);
        *(v2d *)&A0->w = *(const v2d *)&A0->w - lanes_lo(ca, cab);
        *(v2d *)&A1->vx = *(const v2d *)&A1->vx - lanes_hi(jx, jy);
        *(v2d *)&A1->vbx = *(const v2d *)&A1->vbx - lanes_hi(bx, by);
        *(v2d *)&A1->w = *(const v2d *)&A1->w - lanes_hi(ca, cab);
        *(v2d *)&W0->vx = *(const v2d *)&B0->vx + lanes_lo(jx, jy);
        *(v2d *)&W0->vbx = *(const v2d *)&B0->vbx + lanes_lo(bx, by);
        *(v2d *)&W0->w = *(const v2d *)&B0->w - lanes_lo(ca, cab);
        *(v2d *)&W1->vx = *(const v2d *)&B1->vx + lanes_hi(jx, jy);
        *(v2d *)&W1->vbx = *(const v2d *)&B1->vbx + lanes_hi(bx, by);
        *(v2d *)&W1->w = *(const v2d *)&B1->w - lanes_hi(ca, cab);
    }
}

/* Lane j of pair p from its contact (after the contact's warm start), or the empty lane. */
HOT void pair_fill(ksim_arena *s, pair_t *p, int j)
{
    int k = p->k[j], n = s->n;
    if (k >= 0) {
        const contact_t *c = s->contacts + k;
        p->nx[j] = c->nx;
        p->ny[j] = c->ny;
        p->nmass[j] = c->nmass;
        p->tmass[j] = c->tmass;
        p->bias[j] = c->bias;
        p->jbias[j] = c->jbias;
        p->jn[j] = c->jn;
        p->jt[j] = c->jt;
        p->bounce[j] = c->bounce;
        p->mu[j] = c->b >= 0 ? s->mu_rr : s->mu_rw;
        p->a[j] = c->a * (int)sizeof(body_t);
        p->br[j] = (c->b >= 0 ? c->b : ZERO_BODY(n)) * (int)sizeof(body_t);
        p->bw[j] = (c->b >= 0 ? c->b : SCRATCH_BODY(n)) * (int)sizeof(body_t);
    } else {
        p->nx[j] = p->ny[j] = p->nmass[j] = p->tmass[j] = p->bias[j] = 0.0;
        p->jbias[j] = p->jn[j] = p->jt[j] = p->bounce[j] = p->mu[j] = 0.0;
        p->a[j] = DUMMY_BODY(n) * (int)sizeof(body_t);
        p->br[j] = ZERO_BODY(n) * (int)sizeof(body_t);
        p->bw[j] = SCRATCH_BODY(n) * (int)sizeof(body_t);
    }
}
#endif
#else
/* One round of sequential impulses on contact c: the bias impulse (position correction), then the
 * normal and friction impulses, applied to both bodies.  Everything is read into locals first and
 * stored last (the same operations, in the same order, as Chipmunk's cpArbiterApplyImpulse). */
HOT void solve(body_t *restrict v, contact_t *restrict c, double i_inv, double r, double mu_rr, double mu_rw)
{
    const int b = c->b;
    body_t *A = v + c->a, *B = v + (b >= 0 ? b : c->a);
    const double nx = c->nx, ny = c->ny, r1x = nx * r, r1y = ny * r, r2x = -r1x, r2y = -r1y;
    const double nmass = c->nmass, jbn_old = c->jbias, jn_old = c->jn, jt_old = c->jt;
    double vb1x = A->vbx - r1y * A->wb, vb1y = A->vby + r1x * A->wb;
    double vr1x = A->vx - r1y * A->w, vr1y = A->vy + r1x * A->w;
    double vb2x = 0.0, vb2y = 0.0, vr2x = 0.0, vr2y = 0.0;
    double vbn, vrx, vry, vrn, vrt, jbn, jb_new, jn, jn_new, jt, jt_new, jt_max, djn, djt, bx, by, jx, jy;
    if (b >= 0) {
        vb2x = B->vbx - r2y * B->wb;
        vb2y = B->vby + r2x * B->wb;
        vr2x = B->vx - r2y * B->w;
        vr2y = B->vy + r2x * B->w;
    }
    vbn = (vb2x - vb1x) * nx + (vb2y - vb1y) * ny;
    vrx = vr2x - vr1x;
    vry = vr2y - vr1y;
    vrn = vrx * nx + vry * ny;
    vrt = -vrx * ny + vry * nx;
    jbn = (c->bias - vbn) * nmass;
    jb_new = MAX(jbn_old + jbn, 0.0);
    jn = (c->bounce - vrn) * nmass;
    jn_new = MAX(jn_old + jn, 0.0);
    jt_max = (b >= 0 ? mu_rr : mu_rw) * jn_new;
    jt = -vrt * c->tmass;
    jt_new = MIN(MAX(jt_old + jt, -jt_max), jt_max);
    c->jbias = jb_new;
    c->jn = jn_new;
    c->jt = jt_new;
    bx = nx * (jb_new - jbn_old);
    by = ny * (jb_new - jbn_old);
    djn = jn_new - jn_old;
    djt = jt_new - jt_old;
    jx = nx * djn - ny * djt;
    jy = nx * djt + ny * djn;
    A->vbx -= bx;
    A->vby -= by;
    A->wb -= i_inv * (r1x * by - r1y * bx);
    A->vx -= jx;
    A->vy -= jy;
    A->w -= i_inv * (r1x * jy - r1y * jx);
    if (b >= 0) {
        B->vbx += bx;
        B->vby += by;
        B->wb += i_inv * (r2x * by - r2y * bx);
        B->vx += jx;
        B->vy += jy;
        B->w += i_inv * (r2x * jy - r2y * jx);
    }
}
#endif

/* The order the contacts are solved in (s->order: indices into s->contacts), in waves, chunk
 * by chunk: collide()'s order is cut into chunks of WAVE_CHUNK consecutive contacts, and
 * within a chunk contact k's wave is one more than the latest wave of an earlier contact of
 * the chunk sharing a robot with it, so no two contacts of a wave share a robot; each chunk's
 * contacts are stably sorted by wave.  A robot's contacts keep their order (a chunk's come
 * after the earlier chunks', and within a chunk each comes in a later wave than the one
 * before it), and contacts of different robots commute (solve() reads and writes only its two
 * bodies and itself), so every iteration computes exactly what it computes in collide()'s
 * order, bit for bit; but consecutive solves no longer wait for each other's results, which
 * lets the processor overlap them.  Chunks keep the bodies a wave touches near each other: in
 * a swarm a chunk's contacts are those of a hundred or so robots of neighbouring indices,
 * whose bodies stay in cache through the chunk's waves, where waves over the whole list would
 * visit every body in every wave.  Integer work on s->ab only: the contacts are not moved.
 * The robots' wave counters are left at zero for the next step. */
#define WAVE_CHUNK 64
static void reorder(ksim_arena *s)
{
    int k, k0, k1, w, a, b, m = s->n_contacts, n_waves;
    int *wave_of = s->wave_of, *start = s->wave_start, *last = s->last_wave, *order = s->order;
    const int *ab = s->ab;
#ifdef KSIM_NO_WAVES
    m = 0; /* the reference build of tests/test_csim_layout.py: collide()'s order */
#endif
#ifdef KSIM_PAIRS
    s->paired = m >= 2;
#endif
    if (m < 2) {
        for (k = 0; k < s->n_contacts; k++) {
            order[k] = k;
        }
        return;
    }
    for (k0 = 0; k0 < m; k0 = k1) {
        k1 = m - k0 > WAVE_CHUNK ? k0 + WAVE_CHUNK : m;
        n_waves = 0;
        for (k = k0; k < k1; k++) {
            a = ab[2 * k];
            b = ab[2 * k + 1];
            w = last[a];
            if (b >= 0 && last[b] > w) {
                w = last[b];
            }
            w++;
            wave_of[k] = w;
            last[a] = w;
            if (b >= 0) {
                last[b] = w;
            }
            n_waves = w > n_waves ? w : n_waves;
        }
        for (k = k0; k < k1; k++) {
            last[ab[2 * k]] = 0;
            if (ab[2 * k + 1] >= 0) {
                last[ab[2 * k + 1]] = 0;
            }
        }
        if (n_waves == k1 - k0) { /* one long chain: the order stays */
            for (k = k0; k < k1; k++) {
                order[k] = k;
            }
            continue;
        }
        memset(start, 0, sizeof(int) * ((size_t)n_waves + 2));
        start[1] = k0;
        for (k = k0; k < k1; k++) {
            start[wave_of[k] + 1]++;
        }
        for (w = 1; w <= n_waves; w++) { /* start[w]: the first place of wave w */
            start[w + 1] += start[w];
        }
        for (k = k0; k < k1; k++) {
            order[start[wave_of[k]]++] = k;
        }
    }
}

/* Box2D's restitution (b2ContactSolver::InitializeVelocityConstraints) for contact c: from the
 * velocities after the forces, before the warm start, a contact approaching faster than the
 * threshold aims at separating at restitution x its approach speed. */
static void bounce(ksim_arena *s, contact_t *c)
{
    double v1x, v1y, v2x = 0.0, v2y = 0.0, vn, r1x, r1y;
    int a = c->a, b = c->b;
    r1x = c->nx * s->r;
    r1y = c->ny * s->r;
    v1x = s->v[a].vx - r1y * s->v[a].w;
    v1y = s->v[a].vy + r1x * s->v[a].w;
    if (b >= 0) {
        double r2x = -r1x, r2y = -r1y;
        v2x = s->v[b].vx - r2y * s->v[b].w;
        v2y = s->v[b].vy + r2x * s->v[b].w;
    }
    vn = (v2x - v1x) * c->nx + (v2y - v1y) * c->ny;
    if (vn < -s->rest_threshold) {
        c->bounce = -s->restitution * vn;
    }
}

/* Chipmunk's warm start of contact c: its cached impulses, scaled by dt_coef, applied. */
HOT void warm_start(ksim_arena *s, const contact_t *c, double dt_coef)
{
    apply(s, c, (c->nx * c->jn - c->ny * c->jt) * dt_coef, (c->nx * c->jt + c->ny * c->jn) * dt_coef);
}

#ifdef KSIM_QUADS
/* Quads only where contacts are many: at 25 robots (a dozen contacts) quads would be mostly
 * empty, and the pairs stay as they are; at 100 (about 80) forming the quads cost about what
 * they saved.  A contact of the order joins a quad from up to QUAD_WINDOW places further on
 * (quads 99% full at 1024 robots, 97% at 400). */
#define QUAD_MIN 128
#define QUAD_WINDOW 32

/* Code built for AVX2 (only run where the processor has it), and its helpers, inlined. */
#define AVX2 __attribute__((target("avx2")))
#define AVX2_HOT static inline __attribute__((always_inline)) AVX2
#define FIELD(p, f) ((double *)((char *)(p) + (f)))

/* The pair of doubles (x, y) at byte offset f of p[0..3], as x = the four x's, y = the four y's. */
AVX2_HOT void gather4(void *const *p, size_t f, __m256d *x, __m256d *y)
{
    const __m256d lo = _mm256_insertf128_pd(_mm256_castpd128_pd256(_mm_loadu_pd(FIELD(p[0], f))),
                                            _mm_loadu_pd(FIELD(p[2], f)), 1); /* (x0 y0 x2 y2) */
    const __m256d hi = _mm256_insertf128_pd(_mm256_castpd128_pd256(_mm_loadu_pd(FIELD(p[1], f))),
                                            _mm_loadu_pd(FIELD(p[3], f)), 1); /* (x1 y1 x3 y3) */
    *x = _mm256_unpacklo_pd(lo, hi);
    *y = _mm256_unpackhi_pd(lo, hi);
}

/* Bodies b[0..3]'s (x, y) at byte offset f changed by lane j of dx, dy: OP (_mm_add_pd or
 * _mm_sub_pd) of body src[j]'s pair and it, written to body b[j]. */
#define UPDATE4(b, src, f, dx, dy, OP)                                                                  \
    do {                                                                                                \
        const __m256d lo_ = _mm256_unpacklo_pd(dx, dy), hi_ = _mm256_unpackhi_pd(dx, dy);               \
        _mm_storeu_pd(FIELD(b[0], f), OP(_mm_loadu_pd(FIELD(src[0], f)), _mm256_castpd256_pd128(lo_)));  \
        _mm_storeu_pd(FIELD(b[1], f), OP(_mm_loadu_pd(FIELD(src[1], f)), _mm256_castpd256_pd128(hi_)));  \
        _mm_storeu_pd(FIELD(b[2], f), OP(_mm_loadu_pd(FIELD(src[2], f)), _mm256_extractf128_pd(lo_, 1))); \
        _mm_storeu_pd(FIELD(b[3], f), OP(_mm_loadu_pd(FIELD(src[3], f)), _mm256_extractf128_pd(hi_, 1))); \
    } while (0)

#define QBODY(off) ((body_t *)((char *)s->v + (off)))

/* Quad q's lanes from its contacts q->k (pair_fill's lanes; an empty lane reads the zero
 * contact), then the warm starts of its warm contacts, together: each lane's operations are
 * warm_start()'s (apply()'s), and a lane without one writes SCRATCH_BODY instead. */
AVX2_HOT void quad_init(ksim_arena *s, quad_t *q, double dt_coef)
{
    static const contact_t none; /* zeros */
    const int n = s->n, body = (int)sizeof(body_t);
    void *c[4];
    int j, warm = 0;
    __m256d a, b;
    for (j = 0; j < 4; j++) {
        const int k = q->k[j];
        const contact_t *ck = k >= 0 ? s->contacts + k : &none;
        c[j] = (void *)ck;
        q->bounce[j] = ck->bounce;
        q->mu[j] = k < 0 ? 0.0 : ck->b >= 0 ? s->mu_rr : s->mu_rw;
        q->a[j] = (k >= 0 ? ck->a : DUMMY_BODY(n)) * body;
        q->br[j] = (k >= 0 && ck->b >= 0 ? ck->b : ZERO_BODY(n)) * body;
        q->bw[j] = (k >= 0 && ck->b >= 0 ? ck->b : SCRATCH_BODY(n)) * body;
        warm |= (k >= 0 && s->aux[k].warm) << j;
    }
    gather4(c, offsetof(contact_t, nx), &a, &b);
    _mm256_storeu_pd(q->nx, a);
    _mm256_storeu_pd(q->ny, b);
    gather4(c, offsetof(contact_t, nmass), &a, &b);
    _mm256_storeu_pd(q->nmass, a);
    _mm256_storeu_pd(q->tmass, b);
    gather4(c, offsetof(contact_t, bias), &a, &b);
    _mm256_storeu_pd(q->bias, a);
    _mm256_storeu_pd(q->jbias, b);
    gather4(c, offsetof(contact_t, jn), &a, &b);
    _mm256_storeu_pd(q->jn, a);
    _mm256_storeu_pd(q->jt, b);
    if (warm) {
        /* warm_start: j = (nx jn - ny jt, nx jt + ny jn) dt_coef; apply: a -= j, a's w -= i_inv
         * (r1 x j), b += j, b's w += i_inv (r2 x j), r2 = -r1 (collide's -nx r, -ny r) */
        const __m256d nx = _mm256_loadu_pd(q->nx), ny = _mm256_loadu_pd(q->ny), jn = a, jt = b;
        const __m256d dt = _mm256_set1_pd(dt_coef), r = _mm256_set1_pd(s->r), i_inv = _mm256_set1_pd(s->i_inv);
        const __m256d jx = (nx * jn - ny * jt) * dt, jy = (nx * jt + ny * jn) * dt;
        const __m256d r1x = nx * r, r1y = ny * r, r2x = -r1x, r2y = -r1y;
        /* b's w += cb is w - (-cb), exactly (IEEE's x - y is x + -y) */
        const __m256d ca = i_inv * (r1x * jy - r1y * jx), ncb = -(i_inv * (r2x * jy - r2y * jx));
        void *A[4], *B[4], *W[4];
        for (j = 0; j < 4; j++) {
            const int on = warm >> j & 1;
            A[j] = QBODY(on ? q->a[j] : SCRATCH_BODY(n) * body);
            B[j] = QBODY(q->br[j]);
            W[j] = QBODY(on ? q->bw[j] : SCRATCH_BODY(n) * body);
        }
        UPDATE4(A, A, offsetof(body_t, vx), jx, jy, _mm_sub_pd);
        {
            /* the w's alone: (w, wb) pairs minus (c, +0), wb's unchanged (x - +0 = x, for -0 too) */
            const __m256d zero = _mm256_setzero_pd();
            UPDATE4(A, A, offsetof(body_t, w), ca, zero, _mm_sub_pd);
            UPDATE4(W, B, offsetof(body_t, vx), jx, jy, _mm_add_pd);
            UPDATE4(W, B, offsetof(body_t, w), ncb, zero, _mm_sub_pd);
        }
    }
}

/* The contacts of s->order four by four into s->quads (their number returned), each quad's
 * lanes filled and its warm starts applied when it is formed.  A quad is the first contact
 * not yet in one, then each later contact within the window, in order, sharing no robot with
 * the quad nor with any contact it is moved ahead of (walls do not count, they do not move):
 * so every contact is moved ahead only of contacts it commutes with, each robot's contacts
 * keep their order, and solving the quads in order (each quad's four together: they share no
 * robot) computes exactly what solving s->order does, bit for bit.  (s->wave_of: which places
 * are taken.) */
static AVX2 int group4(ksim_arena *s, double dt_coef)
{
    const int *order = s->order, *ab = s->ab;
    const int m = s->n_contacts, n = s->n;
    int *taken = s->wave_of, *mark = s->mark;
    int k, t, j, lanes, g, nq = 0;
    if (s->mark_stamp > INT_MAX - m - 1) {
        memset(mark, 0, sizeof(int) * ((size_t)n + 1));
        s->mark_stamp = 0;
    }
    memset(taken, 0, sizeof(int) * (size_t)m);
    for (k = 0; k < m; k++) {
        quad_t *q;
        const int *e;
        if (taken[k]) {
            continue;
        }
        q = s->quads + nq++;
        g = ++s->mark_stamp;
        q->k[0] = order[k];
        lanes = 1;
        e = ab + 2 * order[k];
        mark[e[0]] = g;
        if (e[1] >= 0) {
            mark[e[1]] = g;
        }
        for (t = k + 1; lanes < 4 && t < m && t <= k + QUAD_WINDOW; t++) {
            /* without branches (whether a contact joins is a coin toss): a wall's robot b is
             * mark[n], whose mark is never read */
            const int c = order[t], a = ab[2 * c], b = ab[2 * c + 1], bn = b >= 0 ? b : n, tk = taken[t];
            const int joins = !(tk | (mark[a] == g) | ((b >= 0) & (mark[bn] == g)));
            mark[a] = tk ? mark[a] : g;
            mark[bn] = tk ? mark[bn] : g;
            q->k[lanes] = c; /* kept if it joins */
            taken[t] = tk | joins;
            lanes += joins;
        }
        for (j = lanes; j < 4; j++) {
            q->k[j] = -1;
        }
        quad_init(s, q, dt_coef);
    }
    return nq;
}
#undef QBODY

#define QBODY(off) ((body_t *)((char *)v + (off)))
/* solve2 on four contacts at once, one in each lane: each lane's operations are solve2's (and
 * so the scalar solve()'s), in its order (AVX's lane-wise + - * and vmaxpd / vminpd are SSE2's
 * on each lane; no FMA: -ffp-contract=off).  The four contacts share no robot, so solving
 * them together is solving one after the other. */
AVX2_HOT void solve4(body_t *restrict v, quad_t *restrict q, __m256d i_inv, __m256d r)
{
    void *A[4] = {QBODY(q->a[0]), QBODY(q->a[1]), QBODY(q->a[2]), QBODY(q->a[3])};
    void *B[4] = {QBODY(q->br[0]), QBODY(q->br[1]), QBODY(q->br[2]), QBODY(q->br[3])};
    void *W[4] = {QBODY(q->bw[0]), QBODY(q->bw[1]), QBODY(q->bw[2]), QBODY(q->bw[3])};
    const __m256d zero = _mm256_setzero_pd();
    const __m256d nx = _mm256_loadu_pd(q->nx), ny = _mm256_loadu_pd(q->ny);
    const __m256d jbn_old = _mm256_loadu_pd(q->jbias), jn_old = _mm256_loadu_pd(q->jn), jt_old = _mm256_loadu_pd(q->jt);
    const __m256d r1x = nx * r, r1y = ny * r; /* r2 = -r1: robot b's products are robot a's negated */
    __m256d vbn, vrx, vry, vrn, vrt, jbn, jb_new, jn, jn_new, jt, jt_new, jt_max, db, bx, by, djn, djt, jx, jy, ca, cab;
    {
        __m256d avx, avy, abx, aby, aw, awb, bvx, bvy, bbx, bby, bw, bwb;
        gather4(A, offsetof(body_t, vx), &avx, &avy);
        gather4(A, offsetof(body_t, vbx), &abx, &aby);
        gather4(A, offsetof(body_t, w), &aw, &awb);
        gather4(B, offsetof(body_t, vx), &bvx, &bvy);
        gather4(B, offsetof(body_t, vbx), &bbx, &bby);
        gather4(B, offsetof(body_t, w), &bw, &bwb);
        {
            const __m256d vb1x = abx - r1y * awb, vb1y = aby + r1x * awb;
            const __m256d vr1x = avx - r1y * aw, vr1y = avy + r1x * aw;
            /* v - r2y w = v - (-(r1y w)) = v + r1y w, and v + r2x w = v - r1x w, exactly */
            const __m256d vb2x = bbx + r1y * bwb, vb2y = bby - r1x * bwb;
            const __m256d vr2x = bvx + r1y * bw, vr2y = bvy - r1x * bw;
            vbn = (vb2x - vb1x) * nx + (vb2y - vb1y) * ny;
            vrx = vr2x - vr1x;
            vry = vr2y - vr1y;
        }
    }
    IMPULSES(q, _mm256_loadu_pd, _mm256_storeu_pd, _mm256_max_pd, _mm256_min_pd);
    ca = i_inv * (r1x * jy - r1y * jx);
    cab = i_inv * (r1x * by - r1y * bx);
    /* solve2's stores: a -= (jx, jy), (bx, by), (ca, cab); b (read from br, written to bw)
     * += (jx, jy), (bx, by) and -= (ca, cab) */
    UPDATE4(A, A, offsetof(body_t, vx), jx, jy, _mm_sub_pd);
    UPDATE4(A, A, offsetof(body_t, vbx), bx, by, _mm_sub_pd);
    UPDATE4(A, A, offsetof(body_t, w), ca, cab, _mm_sub_pd);
    UPDATE4(W, B, offsetof(body_t, vx), jx, jy, _mm_add_pd);
    UPDATE4(W, B, offsetof(body_t, vbx), bx, by, _mm_add_pd);
    UPDATE4(W, B, offsetof(body_t, w), ca, cab, _mm_sub_pd);
}
#undef QBODY
#undef FIELD
#undef UPDATE4

/* The iterations over the quads. */
static __attribute__((noinline)) AVX2 void solve_quads(body_t *restrict v, quad_t *restrict qs, int nq, int iters,
                                                       double i_inv, double r)
{
    const __m256d vi = _mm256_set1_pd(i_inv), vr = _mm256_set1_pd(r);
    int i, k;
    for (k = 0; k < iters; k++) {
        for (i = 0; i < nq; i++) {
            solve4(v, qs + i, vi, vr);
        }
    }
}
#undef AVX2_HOT
#undef AVX2
#endif

/* One physics step with the forces and torques in fx, fy, t (then cleared). */
static void phys_step(ksim_arena *s)
{
    int i, k, n = s->n;
    double dt = s->dt, dt_coef;
    s->stamp++;
    /* Positions from the velocities, then the forces into the velocities, robot by robot: the
     * same operations on each value as a pass of each, since nothing between the two passes
     * (grids, collide(), reorder()) reads a velocity or a force. */
    {
        /* the arrays and i_inv in locals: the stores into the arrays cannot alias them */
        double *x = s->x, *y = s->y, *a = s->a, *fx = s->fx, *fy = s->fy, *t = s->t;
        body_t *vs = s->v;
        const double i_inv = s->i_inv;
        for (i = 0; i < n; i++) {
            body_t *v = vs + i;
            x[i] += (v->vx + v->vbx) * dt;
            y[i] += (v->vy + v->vby) * dt;
            a[i] += (v->w + v->wb) * dt;
            v->vbx = 0.0;
            v->vby = 0.0;
            v->wb = 0.0;
            v->vx += fx[i] * dt;
            v->vy += fy[i] * dt;
            v->w += t[i] * i_inv * dt;
            fx[i] = 0.0;
            fy[i] = 0.0;
            t[i] = 0.0;
        }
    }
    grid_build(s);
    collide(s);
    reorder(s);
    dt_coef = s->prev_dt == 0.0 ? 0.0 : dt / s->prev_dt;
    s->prev_dt = dt;
    s->contact_steps += s->n_contacts;
    /* The bounces, the warm starts, the iterations, the impulses back to the cache; each pass
     * visits the contacts in s->order. */
    {
        /* locals: the solver's stores cannot alias them */
        body_t *v = s->v;
        contact_t *cs = s->contacts;
        const int *order = s->order, m = s->n_contacts, iters = s->iters;
        const double i_inv = s->i_inv, r = s->r, mu_rr = s->mu_rr, mu_rw = s->mu_rw;
        if (s->restitution > 0.0) {
            for (k = 0; k < m; k++) {
                bounce(s, cs + order[k]);
            }
        }
#ifdef KSIM_QUADS
        if (m >= QUAD_MIN && s->has_avx2) {
            quad_t *qs = s->quads;
            const int nq = group4(s, dt_coef);
            int j;
            solve_quads(v, qs, nq, iters, i_inv, r);
            for (i = 0; i < nq; i++) {
                for (j = 0; j < 4; j++) {
                    if (qs[i].k[j] >= 0) {
                        s->aux[qs[i].k[j]].slot->jn = qs[i].jn[j];
                        s->aux[qs[i].k[j]].slot->jt = qs[i].jt[j];
                    }
                }
            }
            s->quad_contacts += m;
            return;
        }
#endif
#ifdef KSIM_PAIRS
        if (s->paired) {
            pair_t *ps = s->pairs;
            const int *ab = s->ab;
            int j, np = 0;
            /* Consecutive contacts of the order two by two where they share no robot (two of a
             * wave never do; walls do not count, they do not move), else one alone; the warm
             * starts in the order (lane 0, then lane 1), each lane filled after its own. */
            for (k = 0; k < m; k++) {
                pair_t *p = ps + np++;
                const int *e = ab + 2 * order[k];
                p->k[0] = order[k];
                p->k[1] = -1;
                if (k + 1 < m) {
                    const int *o = ab + 2 * order[k + 1];
                    if (e[0] != o[0] && e[0] != o[1] && e[1] != o[0] && (e[1] < 0 || e[1] != o[1])) {
                        p->k[1] = order[++k];
                    }
                }
                for (j = 0; j < 2; j++) {
                    if (p->k[j] >= 0 && s->aux[p->k[j]].warm) {
                        warm_start(s, cs + p->k[j], dt_coef);
                    }
                    pair_fill(s, p, j);
                }
            }
            for (k = 0; k < iters; k++) {
                for (i = 0; i < np; i++) {
                    solve2(v, ps + i, i_inv, r);
                }
            }
            for (i = 0; i < np; i++) {
                for (j = 0; j < 2; j++) {
                    if (ps[i].k[j] >= 0) {
                        s->aux[ps[i].k[j]].slot->jn = ps[i].jn[j];
                        s->aux[ps[i].k[j]].slot->jt = ps[i].jt[j];
                    }
                }
            }
            return;
        }
#endif
        for (k = 0; k < m; k++) {
            if (s->aux[order[k]].warm) {
                warm_start(s, cs + order[k], dt_coef);
            }
        }
        for (i = 0; i < iters; i++) {
            for (k = 0; k < m; k++) {
                solve(v, cs + order[k], i_inv, r, mu_rr, mu_rw);
            }
        }
        for (k = 0; k < m; k++) {
            s->aux[order[k]].slot->jn = cs[order[k]].jn;
            s->aux[order[k]].slot->jt = cs[order[k]].jt;
        }
    }
}

/* What a drive reads and writes of the arena, copied into a local once (arrays never move): the
 * force stores cannot alias a local, so a loop of drives loads none of it again. */
typedef struct {
    const double *a;
    const body_t *v;
    double *fx, *fy, *t;
    double damp, inertia;
} drive_t;

HOT drive_t drive_of(const ksim_arena *s)
{
    drive_t d;
    d.a = s->a;
    d.v = s->v;
    d.fx = s->fx;
    d.fy = s->fy;
    d.t = s->t;
    d.damp = s->damp;
    d.inertia = s->inertia;
    return d;
}

HOT void drive(const drive_t *d, int i, double gvx, double gvy, double gw)
{
    d->fx[i] = (gvx - d->v[i].vx) * d->damp;
    d->fy[i] = (gvy - d->v[i].vy) * d->damp;
    d->t[i] = (gw - d->v[i].w) * d->damp * d->inertia;
}

ksim_arena *ksim_arena_new(const double *P, int n, const double *xy, const double *a)
{
    ksim_arena *s = arena_new(P, n);
    int i;
    if (!s) {
        return NULL;
    }
    for (i = 0; i < n; i++) {
        s->x[i] = xy[2 * i];
        s->y[i] = xy[2 * i + 1];
        s->a[i] = a[i];
    }
    grid_build(s);
    return s;
}

void ksim_arena_step(ksim_arena *s, const double *goal)
{
    const drive_t d = drive_of(s);
    int i;
    for (i = 0; i < s->n; i++) {
        drive(&d, i, goal[3 * i], goal[3 * i + 1], goal[3 * i + 2]);
    }
    phys_step(s);
}

void ksim_arena_get(const ksim_arena *s, double *state)
{
    int i;
    for (i = 0; i < s->n; i++) {
        double *o = state + 6 * i;
        o[0] = s->x[i];
        o[1] = s->y[i];
        o[2] = s->a[i];
        o[3] = s->v[i].vx;
        o[4] = s->v[i].vy;
        o[5] = s->v[i].w;
    }
}

int ksim_arena_contacts(const ksim_arena *s)
{
    return s->oom || s->touch.oom ? -1 : s->n_contacts;
}

int64_t ksim_arena_quad_contacts(const ksim_arena *s)
{
#ifdef KSIM_QUADS
    return s->quad_contacts;
#else
    (void)s;
    return 0;
#endif
}

void ksim_arena_free(ksim_arena *s)
{
    arena_free(s);
}

/* ------------------------------------------------------------------ */
/* Event draws (kbt/sim/_kernels.py: mix64, hash_draw, uniform64/32)   */

#define GOLDEN 0x9E3779B97F4A7C15ull
#define S_MESSAGE 1
#define S_PROBM 2

static uint64_t mix64(uint64_t z)
{
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

HOT uint64_t hash_draw(uint64_t key, uint64_t stream, uint64_t a, uint64_t b, uint64_t c)
{
    uint64_t h = mix64(key ^ (stream * GOLDEN));
    h = mix64(h ^ a);
    return mix64(h ^ ((b << 32) | c));
}

static float uniform32(uint64_t h)
{
    return (float)((double)(h >> 40) * (1.0 / 16777216.0));
}

/* ------------------------------------------------------------------ */
/* The controller                                                      */

enum { NEST, GAP, FOOD };
enum { M_OFF, M_LEFT, M_RIGHT, M_FORWARD };
#define NO_HOPS 1099511627776.0 /* 2^40: no offer yet */
#define KSIM_PI 3.141592653589793

typedef struct {
    /* what a robot heard since its last tick */
    double hops_f, hops_n, dist_f, dist_n; /* in take_offers' order: the hop counts, then their distances */
    double dens;
    /* n_heard > 0: heard anything (a reception always counts its sender: a first one finds
     * n_heard 0 < cap) */
    int sig, n_heard;
} inbox_t;

/* What every step reads of every robot (the region sampler's and the drive's), apart from the
 * rest of robot_t so that a swarm's per-step passes stream less memory. */
typedef struct {
    double angle, cos_a, sin_a, bias_v, bias_w;
    int motor, sense_next;
    /* the robot's control phase, and the region sampler's: its samples so far, the window's next place */
    int phase, sense_k, sense_ptr, pad;
} motion_t;

/* What a tick reads and writes of the robot, and a send reads: 64 bytes, one cache line (rob_mem's
 * alignment). */
typedef struct {
    int carry, hops_f, hops_n, sig, hist_ptr, ticks;
    double dist_f, dist_n, avg_f, avg_n, avg_d;
} robot_t;

/* The kilobot clock (P_KILOTICK > 0): rate, offset, last send's local time, last sample's and
 * last tick's kilo tick counts, what is due this step (1 send, 2 sample). */
typedef struct {
    double rate, offs, last_msg;
    long last_sense_k, last_tick_k;
    int due;
} kclock_t;

/* bt.c's draw hook: the draw of the probm at byte offset `node` for the robot ticking. */
static struct {
    uint64_t key;
    const int32_t *key_of;
    const float *draws; /* precomputed (recording), or NULL: hash on demand */
    uint64_t ticks, local;
} g_draw;

static float draw_hook(uint16_t node)
{
    int k = g_draw.key_of[node];
    if (g_draw.draws) {
        return g_draw.draws[k];
    }
    return uniform32(hash_draw(g_draw.key, S_PROBM, g_draw.ticks, g_draw.local, (uint64_t)k));
}

/* Eight bytes' masks: each byte's bit 0, its bit 4 (the tick's window counts). */
#define BYTES_1 0x0101010101010101ull
#define BYTES_16 0x1010101010101010ull

/* The region at (x, y): the nest within nest2 (squared radius) of the centre, food beyond food2. */
typedef char region_codes_are_0_1_2[NEST == 0 && GAP == 1 && FOOD == 2 ? 1 : -1];
HOT int region_at(double x, double y, double nest2, double food2)
{
    /* without a branch: r2 < nest2 ? NEST : r2 > food2 ? FOOD : GAP (NEST 0, GAP 1, FOOD 2) */
    double r2 = x * x + y * y;
    return (1 - (r2 < nest2)) * (1 + (r2 > food2));
}

static int region_of(double x, double y, const double *P)
{
    return region_at(x, y, P[P_NEST2], P[P_FOOD2]);
}

static void clear_inbox(inbox_t *b, int window)
{
    b->hops_f = NO_HOPS;
    b->dist_f = INFINITY;
    b->hops_n = NO_HOPS;
    b->dist_n = INFINITY;
    b->dens = 0.0;
    b->sig = 0;
    b->n_heard = 0;
    (void)window;
}

/* *hops holds the last tick's hop count on entry (kept, with `keep`, through a tick without messages). */
static void gradient(int in_region, int any, double in_hops, double in_dist, int hop_limit, double far, int keep,
                     int *hops, double *dist)
{
    if (in_region) {
        *hops = 0;
        *dist = 0.0;
    } else if (any && in_hops < hop_limit) {
        *hops = (int)in_hops + 1;
        *dist = in_dist;
    } else {
        if (any || !keep) {
            *hops = hop_limit;
        }
        *dist = far;
    }
}

/* 1 / (k (k - 1)): ratios of consecutive Taylor terms of cos (k even) and sin (k odd). */
#define TC(k) (1.0 / ((k) * ((k) - 1.0)))

/* cos(d), sin(d) by their Taylor series (|d| <= 0.25: follow_heading's small turns). */
HOT void heading_series(double d, double *cdp, double *sdp)
{
    double cd, sd, d2;
    d2 = d * d;
#ifdef KSIM_V2D
    {
        /* both series at once, cos's in lane 0 and sin's in lane 1: level by level from the
         * innermost, each lane's 1.0 - d2 * TC(k) * (inner) as the scalar expressions below
         * compute it ((d2 * TC(k)) * inner, then the difference) */
        const v2d D2 = SPLAT(d2), ONE = SPLAT(1.0);
        v2d v = ONE - D2 * (v2d){TC(12), TC(13)};
        v = ONE - D2 * (v2d){TC(10), TC(11)} * v;
        v = ONE - D2 * (v2d){TC(8), TC(9)} * v;
        v = ONE - D2 * (v2d){TC(6), TC(7)} * v;
        v = ONE - D2 * (v2d){TC(4), TC(5)} * v;
        v = ONE - D2 * (v2d){TC(2), TC(3)} * v;
        cd = v[0];
        sd = d * v[1];
    }
#else
    cd = 1.0 - d2 * TC(2) * (1.0 - d2 * TC(4) * (1.0 - d2 * TC(6) * (1.0 - d2 * TC(8) * (
             1.0 - d2 * TC(10) * (1.0 - d2 * TC(12))))));
    sd = d * (1.0 - d2 * TC(3) * (1.0 - d2 * TC(5) * (1.0 - d2 * TC(7) * (1.0 - d2 * TC(9) * (
             1.0 - d2 * TC(11) * (1.0 - d2 * TC(13)))))));
#endif
    *cdp = cd;
    *sdp = sd;
}

/* The heading vector at angle a, rotated from the last one (kbt/sim/_kernels.py follow_heading). */
HOT void follow_heading(motion_t *rb, double a, double *c, double *s)
{
    double d = a - rb->angle, cd, sd, c0, s0;
    if (d == 0.0) {
        *c = rb->cos_a;
        *s = rb->sin_a;
        return;
    }
    rb->angle = a;
    if (fabs(d) > 0.25) {
        cd = cos(d);
        sd = sin(d);
    } else {
        heading_series(d, &cd, &sd);
    }
    c0 = rb->cos_a;
    s0 = rb->sin_a;
    rb->cos_a = c0 * cd - s0 * sd;
    rb->sin_a = s0 * cd + c0 * sd;
    *c = rb->cos_a;
    *s = rb->sin_a;
}

/* The reception test and the message grid's reach, once per run: uniform64(h) < recept exactly when
 * (h >> 11) < ceil(recept 2^53). */
static struct {
    uint64_t thr;
    int reach;
} g_recv;

static void recv_init(const double *P)
{
    double recept = P[P_RECEPT];
    g_recv.thr = recept <= 0.0 ? 0 : recept >= 1.0 ? (1ull << 53) : (uint64_t)ceil(recept * 9007199254740992.0);
    g_recv.reach = (int)ceil(sqrt(P[P_RANGE2]) / P[P_CELL]);
}

/* An inbox's best offers so far: hd[0], hd[1] the hop counts (inbox_t's hops_f, hops_n) and
 * hd[2], hd[3] their distances (dist_f, dist_n).  Each gradient's offer of h hops at distance
 * dist replaces its best if it has fewer hops, or as many and a shorter distance (unless the
 * first heard wins ties).  The choice is a bit mask, not a branch: which offer wins is data,
 * not a pattern a predictor learns.  The vector version decides both gradients at once, food's
 * in lane 0 and nest's in lane 1: a lane's compare is the scalar compare (false for NaN, as
 * C's < and == are), and a lane takes all of its offer's bits or none, so each gradient's
 * result is exactly the scalar version's. */
#if defined(KSIM_V2D) && defined(__SSE2__)
/* SSE2's own and/andnot/or: GCC turns the vector extension's select into scalar moves */
#define KSIM_OFFERS2 1
#define KSIM_MSG_SSE2 1
HOT void take_offers(double *hd, __m128d h, __m128d dist, __m128d tie_ok)
{
    const __m128d cur_h = _mm_loadu_pd(hd), cur_d = _mm_loadu_pd(hd + 2);
    const __m128d m = _mm_or_pd(_mm_cmplt_pd(h, cur_h),
                                _mm_and_pd(_mm_and_pd(_mm_cmpeq_pd(h, cur_h), _mm_cmplt_pd(dist, cur_d)), tie_ok));
    const __m128d new_h = _mm_or_pd(_mm_and_pd(m, h), _mm_andnot_pd(m, cur_h));
    const __m128d new_d = _mm_or_pd(_mm_and_pd(m, dist), _mm_andnot_pd(m, cur_d));
    _mm_storeu_pd(hd, new_h);
    _mm_storeu_pd(hd + 2, new_d);
}
#endif
HOT void take_offer(double *hd, int lane, double h, double dist, int ties_first)
{
    const double bh = hd[lane], bd = hd[2 + lane];
    const int better = (h < bh) | (!ties_first & (h == bh) & (dist < bd));
    hd[lane] = better ? h : bh;
    hd[2 + lane] = better ? dist : bd;
}

/* The robots of places k0 .. k1 - 1 of the message grid within range2 of (x, y), appended to
 * sel (their places) and sd2 (their squared distances) from sel[m]: the new m.  Without a
 * branch per robot (about a third of them are in range).  The SSE2 version takes two robots
 * a lane each, the same subtractions, products and sum per lane, and cmpngt is !(d2 > range2),
 * as the scalar test is; an odd count's last robot alone (it counts for nothing when the count
 * is even: place k1 is then read, the next cell's robot or the grid's padding at place n). */
HOT int scan_row(const double *px, const double *py, int k0, int k1, double x, double y, double range2, int *sel,
                 double *sd2, int m)
{
    int kk;
#ifdef KSIM_MSG_SSE2
    const __m128d X = _mm_set1_pd(x), Y = _mm_set1_pd(y), R2 = _mm_set1_pd(range2);
    const int odd = (k1 - k0) & 1, last = k1 - odd;
    for (kk = k0; kk < last; kk += 2) {
        const __m128d ddx = _mm_sub_pd(_mm_loadu_pd(px + kk), X), ddy = _mm_sub_pd(_mm_loadu_pd(py + kk), Y);
        const __m128d d2 = _mm_add_pd(_mm_mul_pd(ddx, ddx), _mm_mul_pd(ddy, ddy));
        const int in = _mm_movemask_pd(_mm_cmpngt_pd(d2, R2));
        sel[m] = kk;
        _mm_store_sd(sd2 + m, d2);
        m += in & 1;
        sel[m] = kk + 1;
        _mm_storeh_pd(sd2 + m, d2);
        m += in >> 1;
    }
    {
        const __m128d ddx = _mm_sub_sd(_mm_load_sd(px + last), X), ddy = _mm_sub_sd(_mm_load_sd(py + last), Y);
        const __m128d d2 = _mm_add_sd(_mm_mul_sd(ddx, ddx), _mm_mul_sd(ddy, ddy));
        sel[m] = last;
        _mm_store_sd(sd2 + m, d2);
        m += _mm_movemask_pd(_mm_cmpngt_sd(d2, R2)) & odd;
    }
#else
    for (kk = k0; kk < k1; kk++) {
        const double ddx = px[kk] - x, ddy = py[kk] - y, d2 = ddx * ddx + ddy * ddy;
        sel[m] = kk;
        sd2[m] = d2;
        m += !(d2 > range2);
    }
#endif
    return m;
}

/* A message's offers: the sender's hop counts, distances and signal. */
typedef struct {
    double hf, hn, dist_f, dist_n;
    int sig, ties_first;
#ifdef KSIM_OFFERS2
    __m128d hfn, dfn, tie_ok; /* as take_offers reads them: dfn + d is dist_f + d and dist_n + d, lane by lane */
#endif
} offer_t;

/* The receptions of robot me's message among its m robots in range (their grid places sel[q]
 * and squared distances sd2[q]): each receives with probability P_RECEPT (its draw against
 * thr), in this order.  Returns how many received.  send() calls it with constant `dedup` and
 * `quantize` (dist_res > 0) where it can, so that the compiler drops their tests. */
HOT int receive(inbox_t *inbox, const int *idx, const int *sel, const double *sd2, int m, int me, uint64_t h0,
                uint64_t thr, const offer_t *o, int quantize, double dist_res, int dedup, int32_t *heard_id,
                double *heard_d, int cap)
{
    int q, t, k, heard = 0;
    double d;
    inbox_t *b;
    for (q = 0; q < m; q++) {
        t = idx[sel[q]];
        if (t == me) {
            continue;
        }
        if (!((mix64(h0 + (uint64_t)(t + 1) * GOLDEN) >> 11) < thr)) {
            continue;
        }
        d = sqrt_sd(sd2[q]);
        if (quantize) {
            d = floor(d / dist_res) * dist_res;
        }
        b = inbox + t;
        if (dedup) {
            /* a sender may be heard twice between ticks: density counts it once, at its latest distance */
            int32_t *ids = heard_id + (size_t)t * cap;
            double *ds = heard_d + (size_t)t * cap;
            for (k = 0; k < b->n_heard && ids[k] != me; k++) {
            }
            if (k == b->n_heard) {
                if (k < cap) {
                    ids[k] = me;
                    ds[k] = d;
                    b->n_heard++;
                }
            } else {
                ds[k] = d;
            }
        } else {
            double dd = d > 1e-6 ? d : 1e-6;
            b->dens += 1.0 / (KSIM_PI * dd * dd);
            b->n_heard++;
        }
        heard++;
        b->sig |= o->sig; /* sig is 0 or 1 */
        /* the better offers, chosen without branches (which offer wins is data, not pattern) */
#ifdef KSIM_OFFERS2
        take_offers(&b->hops_f, o->hfn, _mm_add_pd(o->dfn, _mm_set1_pd(d)), o->tie_ok);
#else
        take_offer(&b->hops_f, 0, o->hf, o->dist_f + d, o->ties_first);
        take_offer(&b->hops_f, 1, o->hn, o->dist_n + d, o->ties_first);
#endif
    }
    return heard;
}

/* Robot `me` broadcasts: each robot in range receives with probability P_RECEPT.  Returns how
 * many received it. */
static int send(ksim_arena *s, const robot_t *rob, inbox_t *inbox, int me, int step, uint64_t key,
                 const double *P, int dedup, int32_t *heard_id, double *heard_d, int cap)
{
    const robot_t *sr = rob + me;
    const double x = s->x[me], y = s->y[me], range2 = P[P_RANGE2], dist_res = P[P_DIST_RES];
    offer_t o;
    const uint64_t h0 = hash_draw(key, S_MESSAGE, (uint64_t)step, (uint64_t)me, 0), thr = g_recv.thr;
    const sgrid_t *g = &s->msg;
    const double *px = g->px, *py = g->py;
    const int *start = g->start;
    int *sel = g->sel;
    double *sd2 = g->sd2;
    int gx = g->gx, c = g->cell_of[me], cx = c % gx, cy = c / gx, dy, m = 0, reach = g_recv.reach;
    /* the sender's state and the parameters in locals: the inbox stores cannot alias them */
    o.hf = sr->hops_f;
    o.hn = sr->hops_n;
    o.dist_f = sr->dist_f;
    o.dist_n = sr->dist_n;
    o.sig = sr->sig;
    o.ties_first = P[P_TIES_FIRST] != 0.0;
#ifdef KSIM_OFFERS2
    o.hfn = _mm_set_pd(o.hn, o.hf);
    o.dfn = _mm_set_pd(o.dist_n, o.dist_f);
    o.tie_ok = _mm_cmpeq_pd(_mm_set1_pd(P[P_TIES_FIRST]), _mm_setzero_pd()); /* all ones: the shorter wins ties */
#endif
    /* The robots in range, row of cells by row, then their receptions: which robots hear does not
     * depend on the order they are visited in, and each receiver's inbox takes the senders in the
     * order they send. */
    if (g->flat) { /* one pass over every robot: those in range are the same */
        m = scan_row(px, py, 0, s->n, x, y, range2, sel, sd2, 0);
    } else {
        for (dy = -reach; dy <= reach; dy++) {
            int row = cy + dy, c0 = cx - reach, c1 = cx + reach;
            if (row < 0 || row >= g->gy) {
                continue;
            }
            c0 = c0 < 0 ? 0 : c0;
            c1 = c1 >= gx ? gx - 1 : c1;
            m = scan_row(px, py, start[row * gx + c0], start[row * gx + c1 + 1], x, y, range2, sel, sd2, m);
        }
    }
    if (!dedup && !(dist_res > 0.0)) { /* the paper's model */
        return receive(inbox, g->idx, sel, sd2, m, me, h0, thr, &o, 0, dist_res, 0, heard_id, heard_d, cap);
    }
    return receive(inbox, g->idx, sel, sd2, m, me, h0, thr, &o, dist_res > 0.0, dist_res, dedup, heard_id, heard_d,
                   cap);
}

/* Robot i's drive: goal velocities per motor code in the robot's frame (x ahead, y to its left),
 * turning about a point `offset` behind the centre; noise z (two normals) and bias only while
 * moving. */
HOT void drive_robot(const drive_t *d, motion_t *mt, int i, const float *z, const double *v_cmd, const double *w_cmd,
                     double sig_v, double sig_w, double offset, double dt)
{
    double v = 0.0, w = 0.0, c, sn, side;
    if (mt->motor != M_OFF) {
        v = v_cmd[mt->motor] + sig_v * (double)z[0] + mt->bias_v;
        w = w_cmd[mt->motor] + sig_w * (double)z[1] + mt->bias_w;
    }
    follow_heading(mt, d->a[i] + d->v[i].w * dt, &c, &sn);
    side = offset * w;
    drive(d, i, v * c - side * sn, v * sn + side * c, w);
}

/* A drive's turn, computed ahead (run_core's first drive pass): the new angle a, the turn d
 * from the last one, and the series' cos(d), sin(d) (meaningless unless 0 < |d| <= 0.25). */
typedef struct {
    double a, d, cd, sd;
} turn_t;

/* drive_robot with its turn computed ahead (follow_heading's arithmetic, split at the series). */
HOT void drive_turned(const drive_t *d, motion_t *mt, int i, const float *z, const double *v_cmd, const double *w_cmd,
                      double sig_v, double sig_w, double offset, const turn_t *tr)
{
    double v = 0.0, w = 0.0, c, sn, side;
    if (mt->motor != M_OFF) {
        v = v_cmd[mt->motor] + sig_v * (double)z[0] + mt->bias_v;
        w = w_cmd[mt->motor] + sig_w * (double)z[1] + mt->bias_w;
    }
    if (tr->d == 0.0 || fabs(tr->d) > 0.25) {
        follow_heading(mt, tr->a, &c, &sn); /* no turn, or a large one (libm's) */
    } else {
        const double c0 = mt->cos_a, s0 = mt->sin_a;
        mt->angle = tr->a;
        mt->cos_a = c0 * tr->cd - s0 * tr->sd;
        mt->sin_a = s0 * tr->cd + c0 * tr->sd;
        c = mt->cos_a;
        sn = mt->sin_a;
    }
    side = offset * w;
    drive(d, i, v * c - side * sn, v * sn + side * c, w);
}

/* A run; its motion noise from `noise` (ksim_run's array) or, when that is NULL, drawn step by
 * step from `noise_rng` (ksim_run_seeded), 2n float normals a step in the array's order. */
static int run_core(const double *P, int n, const double *xy, const double *heading, const int32_t *phase,
                    const double *bias, const double *clock, const float *noise, krng_t *noise_rng, uint64_t key,
                    const uint8_t *image, int image_len, const int32_t *key_of, int n_keys, int64_t *counts,
                    const ksim_records *rec)
{
    int n_steps = (int)P[P_N_STEPS], ts = (int)P[P_TICK_STEPS], ms = (int)P[P_MSG_STEPS];
    int mw = (int)P[P_MEDIAN], sw = (int)P[P_SMOOTH], hop_limit = (int)P[P_HOP_LIMIT];
    int clock_mode = P[P_KILOTICK] > 0.0, majority = P[P_MAJORITY] != 0.0, keep = P[P_KEEP_HOPS] != 0.0;
    int dedup = clock_mode || ms < ts, cap, status = 0, n_due = 0, n_drive;
    long ctrl_kt = (long)P[P_CTRL_KT], sense_kt = (long)P[P_SENSE_KT];
    double kilotick = P[P_KILOTICK], msg_period = P[P_MSG_PERIOD], init_dens = P[P_INIT_DENS];
    double far = P[P_FAR], dt = P[P_DT], offset = P[P_OFFSET], sig_v = P[P_SIG_V], sig_w = P[P_SIG_W];
    double v_cmd[4], w_cmd[4];
    uint64_t tail_mask;
    /* the per-step loops' parameters and positions in locals: their stores cannot alias them */
    const double nest2 = P[P_NEST2], food2 = P[P_FOOD2], sense_ratio = P[P_SENSE_RATIO];
    const double *sx = NULL, *sy = NULL;
    drive_t dv;
    ksim_arena *s = arena_new(P, n);
    char *rob_mem = calloc((size_t)n * sizeof(robot_t) + 64, 1);
    robot_t *rob = rob_mem ? (robot_t *)(rob_mem + (64 - (uintptr_t)rob_mem % 64) % 64) : NULL;
    kclock_t *clk = calloc((size_t)n + 1, sizeof(kclock_t));
    /* motion_t is 64 bytes: one cache line each, from a 64-byte boundary */
    char *mot_mem = calloc((size_t)n * sizeof(motion_t) + 64, 1);
    motion_t *mot = mot_mem ? (motion_t *)(mot_mem + (64 - (uintptr_t)mot_mem % 64) % 64) : NULL;
    inbox_t *inbox = calloc((size_t)n, sizeof(inbox_t));
    int8_t *sense = malloc((size_t)n * mw + 8); /* 8 bytes more: the tick's counts read a word */
    /* the smoothing windows: robot r's entry j at hist + (r sw + j) 4, its food and nest distances
     * and density (and a spare 0.0), from a 64-byte boundary: a pair of v2d each */
    char *hist_mem = calloc((size_t)n * 4 * sw * sizeof(double) + 64, 1);
    double *hist = hist_mem ? (double *)(hist_mem + (64 - (uintptr_t)hist_mem % 64) % 64) : NULL;
    uint8_t *trees = malloc((size_t)n * image_len);
    float *bbs = calloc((size_t)n * BT_ENTRIES, sizeof(float));
    int32_t *order = malloc(sizeof(int32_t) * ((size_t)n + 1)); /* robots by phase, then index */
    int32_t *start = malloc(sizeof(int32_t) * ((size_t)ts + 1));
    int32_t *sorder = malloc(sizeof(int32_t) * ((size_t)n + 1));
    int32_t *sstart = malloc(sizeof(int32_t) * ((size_t)ms + 1));
    int32_t *due_tick = malloc(sizeof(int32_t) * ((size_t)n + 1)); /* clock mode: who ticks this step */
    turn_t *turn = malloc(sizeof(turn_t) * ((size_t)n + 1)); /* the drives' turns, a step's */
    float *zbuf = noise ? NULL : malloc(sizeof(float) * 2 * ((size_t)n + 1)); /* this step's noise */
    int32_t *heard_id = NULL;
    double *heard_d = NULL;
    int i, j, r, step, p, q;
    {
        /* the window's last mw % 8 codes of a word, whatever the byte order */
        uint8_t mb[8] = {0};
        memset(mb, 0xff, (size_t)(mw % 8));
        memcpy(&tail_mask, mb, 8);
    }
    v_cmd[0] = 0.0;
    v_cmd[1] = v_cmd[2] = P[P_TURN_FWD];
    v_cmd[3] = P[P_FWD];
    w_cmd[0] = w_cmd[3] = 0.0;
    w_cmd[1] = P[P_TURN];
    w_cmd[2] = -P[P_TURN];
    /* Distinct senders a robot can hear: discs overlapping by at most half a radius, within range. */
    {
        double rr = 0.75 * P[P_RADIUS], reach = sqrt(P[P_RANGE2]) + rr;
        double bound = (reach / rr) * (reach / rr) + 1.0;
        cap = bound < n - 1 ? (int)bound : n - 1;
        if (cap < 1) {
            cap = 1;
        }
    }
    if (dedup) {
        heard_id = malloc(sizeof(int32_t) * (size_t)n * cap);
        heard_d = malloc(sizeof(double) * (size_t)n * cap);
    }
    if (!s || !rob || !clk || !mot || !inbox || !sense || !hist || !trees || !bbs || !order || !start || !sorder || !sstart ||
        !due_tick || !turn || (!noise && !zbuf) ||
        (dedup && (!heard_id || !heard_d))) {
        status = 2;
        goto done;
    }
    memset(sense + (size_t)n * mw, 0, 8);
    counts[0] = counts[1] = counts[2] = counts[3] = 0;
    for (i = 0; i < n; i++) {
        robot_t *rb = rob + i;
        motion_t *mt = mot + i;
        int code;
        s->x[i] = xy[2 * i];
        s->y[i] = xy[2 * i + 1];
        s->a[i] = heading[i];
        mt->bias_v = bias[2 * i];
        mt->bias_w = bias[2 * i + 1];
        rb->hops_f = rb->hops_n = hop_limit;
        rb->dist_f = rb->dist_n = far;
        rb->avg_f = rb->avg_n = far;
        rb->avg_d = init_dens;
        if (clock_mode) {
            clk[i].rate = clock[2 * i];
            clk[i].offs = clock[2 * i + 1];
        }
        mt->sense_next = phase[i];
        mt->phase = phase[i];
        mt->angle = heading[i];
        mt->cos_a = cos(heading[i]);
        mt->sin_a = sin(heading[i]);
        clear_inbox(inbox + i, 0);
        /* The region window starts full of the start region; kilobox's (clock mode) all "none". */
        code = clock_mode ? GAP : region_of(xy[2 * i], xy[2 * i + 1], P);
        for (j = 0; j < mw; j++) {
            sense[i * mw + j] = (int8_t)code;
        }
        for (j = 0; j < sw; j++) {
            hist[((size_t)i * sw + j) * 4 + 0] = far;
            hist[((size_t)i * sw + j) * 4 + 1] = far;
            hist[((size_t)i * sw + j) * 4 + 2] = init_dens;
        }
        memcpy(trees + (size_t)i * image_len, image, (size_t)image_len);
        if (bt_init(trees + (size_t)i * image_len, (uint16_t)image_len) != 0) {
            status = 1;
            goto done;
        }
    }
    /* Robots grouped by phase (ascending index within a group). */
    q = 0;
    for (p = 0; p < ts; p++) {
        start[p] = q;
        for (i = 0; i < n; i++) {
            if (mot[i].phase == p) {
                order[q++] = i;
            }
        }
    }
    start[ts] = q;
    /* Senders grouped by phase modulo the message period (ascending index). */
    q = 0;
    for (p = 0; p < ms; p++) {
        sstart[p] = q;
        for (i = 0; i < n; i++) {
            if (mot[i].phase % ms == p) {
                sorder[q++] = i;
            }
        }
    }
    sstart[ms] = q;
    grid_build(s);
    dv = drive_of(s);
    sx = s->x;
    sy = s->y;
    g_draw.key = key;
    g_draw.key_of = key_of;
    recv_init(P);
    for (step = 0; step < n_steps; step++) {
        int g = step % ts;
        const int32_t *ticking = order + start[g];
        int n_ticking = start[g + 1] - start[g];
        if (clock_mode) {
            /* Each robot's own clock: what is due now; sends (with the last tick's state),
             * then samples, then ticks. */
            n_due = 0;
            for (i = 0; i < n; i++) {
                kclock_t *rb = clk + i;
                double L = ((step + 1) * dt + rb->offs) * rb->rate;
                long K = (long)floor(L / kilotick);
                rb->due = 0;
                if (L - rb->last_msg > msg_period) {
                    rb->last_msg = L;
                    rb->due |= 1;
                }
                if (K >= rb->last_sense_k + sense_kt) {
                    rb->last_sense_k = K;
                    rb->due |= 2;
                }
                if (K >= rb->last_tick_k + ctrl_kt) {
                    rb->last_tick_k = K;
                    due_tick[n_due++] = i;
                }
            }
            for (i = 0; i < n; i++) {
                if (clk[i].due & 1) {
                    counts[3] += send(s, rob, inbox, i, step, key, P, dedup, heard_id, heard_d, cap);
                }
            }
            for (i = 0; i < n; i++) {
                if (clk[i].due & 2) {
                    sense[i * mw + mot[i].sense_ptr] = (int8_t)region_of(s->x[i], s->y[i], P);
                    mot[i].sense_ptr = mot[i].sense_ptr + 1 == mw ? 0 : mot[i].sense_ptr + 1; /* (ptr + 1) % mw */
                }
            }
            ticking = due_tick;
            n_ticking = n_due;
        }
        if (!noise) {
            krng_normal_f_fill(noise_rng, zbuf, 2L * n); /* this step's noise (its stream draws nothing else) */
        }
        /* Region samples due now (8 Hz on the 10 Hz clock: the latest state).  In the same pass the
         * drive of the robots not ticking now: their motors are the last tick's, and drive() writes
         * only the forces phys_step reads (so any robot's drive may come anywhere before it).  The
         * robots ticking now (phase g: those in ticking[]) drive after their tick. */
        n_drive = 0;
        for (i = 0; i < n && !clock_mode; i++) {
            motion_t *mt = mot + i;
            /* The first sample due without a branch (whether one is due is a coin toss to a
             * predictor): the window's place rewritten with itself, the counters kept, when none is. */
            {
                const int due = mt->sense_next == step, ptr = mt->sense_ptr, k = mt->sense_k + due;
                const int8_t code = (int8_t)region_at(sx[i], sy[i], nest2, food2);
                int8_t *place = sense + i * mw + ptr;
                /* (int)floor(v) is (int)v for v >= 0: truncation is floor there */
                const double v = k * sense_ratio + 1e-9;
                const int next = mt->phase + (v >= 0.0 ? (int)v : (int)floor(v));
                const int take = -due, old = *place, ptr1 = ptr + due; /* take: all ones when one is due */
                *place = (int8_t)(old ^ ((old ^ code) & take));
                mt->sense_ptr = ptr1 & -(ptr1 != mw); /* (ptr + 1) % mw when due: 0 <= ptr < mw */
                mt->sense_k = k;
                mt->sense_next ^= (mt->sense_next ^ next) & take;
            }
            while (mt->sense_next == step) { /* more samples a step (a sense ratio below 1) */
                double v;
                sense[i * mw + mt->sense_ptr] = (int8_t)region_at(sx[i], sy[i], nest2, food2);
                mt->sense_ptr = mt->sense_ptr + 1 == mw ? 0 : mt->sense_ptr + 1;
                mt->sense_k++;
                v = mt->sense_k * sense_ratio + 1e-9;
                mt->sense_next = mt->phase + (v >= 0.0 ? (int)v : (int)floor(v));
            }
            /* the robots to drive now, in due_tick (the clock's list, free here) */
            due_tick[n_drive] = i;
            n_drive += mt->phase != g;
        }
        /* Their drives in two passes: first every turn's series (short independent chains of
         * dependent products, which overlap when nothing else sits between them), then the rest. */
        for (q = 0; q < n_drive; q++) {
            const int k = due_tick[q];
            turn_t *tr = turn + q;
            tr->a = dv.a[k] + dv.v[k].w * dt;
            tr->d = tr->a - mot[k].angle;
            heading_series(tr->d, &tr->cd, &tr->sd);
        }
        for (q = 0; q < n_drive; q++) {
            i = due_tick[q];
            drive_turned(&dv, mot + i, i, noise ? noise + ((size_t)step * n + i) * 2 : zbuf + 2 * i, v_cmd, w_cmd, sig_v,
                         sig_w, offset, turn + q);
        }
        /* The robots whose control phase is now: blackboard, tick, motors. */
        for (q = 0; q < n_ticking; q++) {
            robot_t *rb;
            inbox_t *b;
            float *bb;
            uint8_t *tree;
            int n_nest = 0, n_gap = 0, region, in_food, in_nest, carry, hf, hn;
            double df, dn, dens, sf = 0.0, sn = 0.0, sd = 0.0, af, an, ad, a;
            r = ticking[q];
            rb = rob + r;
            b = inbox + r;
            tree = trees + (size_t)r * image_len;
            if (q + 2 < n_ticking) {
                /* the robot after next: in a swarm its state is far from this one's, and out of cache */
                int r2 = ticking[q + 2], off;
                for (off = 0; off < image_len; off += 64) {
                    PREFETCH(trees + (size_t)r2 * image_len + off);
                }
                PREFETCH(trees + (size_t)r2 * image_len + image_len - 1);
                for (off = 0; off < 4 * sw; off += 8) {
                    PREFETCH(hist + (size_t)r2 * 4 * sw + off);
                }
                PREFETCH(hist + (size_t)r2 * 4 * sw + 4 * sw - 1);
                PREFETCH(rob + r2); /* one cache line */
                PREFETCH(inbox + r2);
                PREFETCH(sense + (size_t)r2 * mw);
                PREFETCH(bbs + (size_t)r2 * BT_ENTRIES);
                PREFETCH(mot + r2);
                if (dedup) {
                    PREFETCH(heard_d + (size_t)r2 * cap);
                }
            }
            {
                /* The window's counts eight codes a word: a code's bit 0 is GAP's, its bit 1 FOOD's
                 * (codes 0, 1, 2), moved to a byte's nibbles 0 and 1 (x: each byte 16 food + gap);
                 * x times 0x0101..01 sums the bytes into the top one (at most 8 a nibble: no carry). */
                const uint8_t *w8 = (const uint8_t *)sense + (size_t)r * mw;
                int n_food = 0;
                uint64_t w, x;
                for (j = 0; j + 8 <= mw; j += 8) {
                    memcpy(&w, w8 + j, 8);
                    x = ((w & BYTES_1) | ((w << 3) & BYTES_16)) * BYTES_1 >> 56;
                    n_gap += (int)(x & 15);
                    n_food += (int)(x >> 4);
                }
                if (j < mw) {
                    memcpy(&w, w8 + j, 8); /* sense has 8 bytes past its end */
                    w &= tail_mask;
                    x = ((w & BYTES_1) | ((w << 3) & BYTES_16)) * BYTES_1 >> 56;
                    n_gap += (int)(x & 15);
                    n_food += (int)(x >> 4);
                }
                n_nest = mw - n_gap - n_food;
            }
            if (majority) {
                /* kilobox: a region only if more than half the window holds it, else none (the gap) */
                region = n_nest > mw / 2 ? NEST : mw - n_nest - n_gap > mw / 2 ? FOOD : GAP;
            } else {
                region = n_nest > mw / 2 ? NEST : n_nest + n_gap > mw / 2 ? GAP : FOOD;
            }
            in_food = region == FOOD;
            in_nest = region == NEST;
            carry = rb->carry;
            if (carry == 0 && in_food) {
                carry = 1;
                counts[1]++;
            } else if (carry == 1 && in_nest) {
                carry = 0;
                counts[0]++;
            }
            rb->carry = carry;
            hf = rb->hops_f;
            hn = rb->hops_n;
            gradient(in_food, b->n_heard > 0, b->hops_f, b->dist_f, hop_limit, far, keep, &hf, &df);
            gradient(in_nest, b->n_heard > 0, b->hops_n, b->dist_n, hop_limit, far, keep, &hn, &dn);
            rb->hops_f = hf;
            rb->hops_n = hn;
            rb->dist_f = df;
            rb->dist_n = dn;
            if (dedup) {
                const double *ds = heard_d + (size_t)r * cap;
                dens = 0.0;
                for (j = 0; j < b->n_heard; j++) {
                    double dd = ds[j] > 1e-6 ? ds[j] : 1e-6;
                    dens += 1.0 / (KSIM_PI * dd * dd);
                }
            } else {
                dens = b->dens;
            }
            dens /= 1000.0;
            p = rb->hist_ptr;
            {
                double *h = hist + (size_t)r * 4 * sw;
                h[4 * p + 0] = df;
                h[4 * p + 1] = dn;
                h[4 * p + 2] = dens;
                rb->hist_ptr = p + 1 == sw ? 0 : p + 1; /* (p + 1) % sw: 0 <= p < sw */
#ifdef KSIM_V2D
                {
                    /* the sums two a vector (food's and nest's, density's and the spare's): each
                     * lane's additions the scalar ones, in the same order */
                    v2d s01 = SPLAT(0.0), s2 = SPLAT(0.0);
                    for (j = 0; j < sw; j++) {
                        s01 = s01 + *(const v2d *)(h + 4 * j);
                        s2 = s2 + *(const v2d *)(h + 4 * j + 2);
                    }
                    sf = s01[0];
                    sn = s01[1];
                    sd = s2[0];
                }
#else
                for (j = 0; j < sw; j++) {
                    sf += h[4 * j + 0];
                    sn += h[4 * j + 1];
                    sd += h[4 * j + 2];
                }
#endif
            }
            af = sf / sw;
            an = sn / sw;
            ad = sd / sw;
            bb = bbs + (size_t)r * BT_ENTRIES; /* entries 0..2 are the tree's own and persist */
            bb[3] = (float)(b->sig ? 1.0 : 0.0);
            bb[4] = (float)(in_food ? 1.0 : 0.0);
            bb[5] = (float)carry;
            bb[6] = (float)ad;
            bb[7] = (float)(ad - rb->avg_d);
            bb[8] = (float)(af - rb->avg_f);
            bb[9] = (float)(an - rb->avg_n);
            rb->avg_f = af;
            rb->avg_n = an;
            rb->avg_d = ad;
            clear_inbox(b, 0);
            g_draw.ticks = (uint64_t)rb->ticks;
            g_draw.local = (uint64_t)r;
            g_draw.draws = NULL;
            if (rec) {
                size_t row = (size_t)rb->ticks * n + r;
                if (n_keys > 0) {
                    float *dr = rec->rec_draws + row * n_keys;
                    for (j = 0; j < n_keys; j++) {
                        dr[j] = uniform32(hash_draw(key, S_PROBM, (uint64_t)rb->ticks, (uint64_t)r, (uint64_t)j));
                    }
                    g_draw.draws = dr;
                }
                memcpy(rec->rec_bb + row * BT_ENTRIES, bb, sizeof(float) * BT_ENTRIES);
            }
            bt_tick(tree, bb, draw_hook);
            mot[r].motor = (int)bb[0];
            rb->sig = bb[2] > 0.5f;
            if (rec) {
                size_t row = (size_t)rb->ticks * n + r;
                rec->rec_f[row * 4 + 0] = step * dt;
                rec->rec_f[row * 4 + 1] = s->x[r];
                rec->rec_f[row * 4 + 2] = s->y[r];
                rec->rec_f[row * 4 + 3] = s->a[r];
                rec->rec_i[row * 2 + 0] = (int8_t)mot[r].motor;
                rec->rec_i[row * 2 + 1] = (int8_t)rb->carry;
            }
            rb->ticks++;
            /* Once a tick, the heading vector afresh from the angle (follow_heading between ticks). */
            a = s->a[r] + s->v[r].w * dt;
            mot[r].angle = a;
            mot[r].cos_a = cos(a);
            mot[r].sin_a = sin(a);
            if (!clock_mode) {
                drive_robot(&dv, mot + r, r, noise ? noise + ((size_t)step * n + r) * 2 : zbuf + 2 * r, v_cmd, w_cmd,
                            sig_v, sig_w, offset, dt);
            }
        }
        /* Broadcasts: a robot's first message follows its first tick. */
        p = step % ms;
        for (q = clock_mode ? 0 : sstart[p]; q < (clock_mode ? 0 : sstart[p + 1]); q++) {
            r = sorder[q];
            if (step >= mot[r].phase) {
                counts[3] += send(s, rob, inbox, r, step, key, P, dedup, heard_id, heard_d, cap);
            }
        }
        /* kilobox's clock: every robot's drive, after all ticks */
        for (i = 0; i < n && clock_mode; i++) {
            drive_robot(&dv, mot + i, i, noise ? noise + ((size_t)step * n + i) * 2 : zbuf + 2 * i, v_cmd, w_cmd, sig_v,
                        sig_w, offset, dt);
        }
        phys_step(s);
    }
    counts[2] = s->contact_steps;
    if (s->oom || s->touch.oom) {
        status = 2; /* the contacts or their list could not grow */
    }
done:
    free(zbuf);
    free(heard_id);
    free(heard_d);
    free(order);
    free(start);
    free(sorder);
    free(sstart);
    free(due_tick);
    free(turn);
    free(bbs);
    free(trees);
    free(hist_mem);
    free(sense);
    free(inbox);
    free(rob_mem);
    free(clk);
    free(mot_mem);
    arena_free(s);
    return status;
}

int ksim_run(const double *P, int n, const double *xy, const double *heading, const int32_t *phase,
             const double *bias, const double *clock, const float *noise, uint64_t key, const uint8_t *image, int image_len,
             const int32_t *key_of, int n_keys, int64_t *counts, const ksim_records *rec)
{
    return run_core(P, n, xy, heading, phase, bias, clock, noise, NULL, key, image, image_len, key_of, n_keys, counts,
                    rec);
}

int ksim_run_seeded(const double *P, int n, const double *xy, const double *pose_heading, const uint32_t *entropy,
                    int n_entropy, const uint8_t *image, int image_len, const int32_t *key_of, int n_keys,
                    int64_t *counts, const ksim_records *rec)
{
    const double pi = 3.141592653589793;
    int ts = (int)P[P_TICK_STEPS], n_steps = (int)P[P_N_STEPS], i, status;
    double *heading = malloc(sizeof(double) * ((size_t)n + 1));
    double *bias = malloc(sizeof(double) * 2 * ((size_t)n + 1));
    double *clock = calloc(2 * ((size_t)n + 1), sizeof(double));
    int32_t *phase = malloc(sizeof(int32_t) * ((size_t)n + 1));
    uint64_t key;
    krng_t g;
    if (!heading || !bias || !clock || !phase) {
        status = 2;
        goto done;
    }
    krng_seed(&g, entropy, n_entropy);
    for (i = 0; i < n; i++) {
        heading[i] = krng_uniform(&g, -pi, pi - -pi);
    }
    for (i = 0; i < n; i++) {
        phase[i] = (int32_t)krng_bounded(&g, (uint64_t)(ts - 1));
    }
    for (i = 0; i < n; i++) {
        bias[2 * i] = krng_normal(&g) * P[P_LIN_BIAS];
    }
    for (i = 0; i < n; i++) {
        bias[2 * i + 1] = krng_normal(&g) * P[P_ANG_BIAS];
    }
    key = krng_next64(&g);
    if (P[P_KILOTICK] > 0.0) {
        /* The clocks are drawn after all of the run's noise: a copy of the stream draws past it. */
        krng_t ahead = g;
        long k, total = 2L * n * n_steps;
        for (k = 0; k < total; k++) {
            (void)krng_normal_f(&ahead);
        }
        for (i = 0; i < n; i++) {
            clock[2 * i] = 1.0 + krng_normal(&ahead) * P[P_CLOCK_SD];
        }
        for (i = 0; i < n; i++) {
            clock[2 * i + 1] = krng_uniform(&ahead, 0.0, P[P_CLOCK_OFFSET] - 0.0);
        }
    }
    status = run_core(P, n, xy, pose_heading ? pose_heading : heading, phase, bias, clock, NULL, &g, key, image,
                      image_len, key_of, n_keys, counts, rec);
done:
    free(heading);
    free(bias);
    free(clock);
    free(phase);
    return status;
}

int ksim_rng_fill(const uint32_t *entropy, int n_entropy, const uint64_t *state, const int64_t *ops, int n_ops,
                  const double *args, uint64_t *out, int64_t *branches)
{
    krng_t g;
    int o, k = 0;
    long j;
    int64_t before[4];
    for (j = 0; j < 4; j++) {
        before[j] = krng_branches[j];
    }
    krng_seed(&g, entropy, n_entropy);
    if (state) {
        g.hi = state[0];
        g.lo = state[1];
        g.inc_hi = state[2];
        g.inc_lo = state[3];
    }
    for (o = 0; o < n_ops; o++) {
        int64_t kind = ops[3 * o], count = ops[3 * o + 1];
        uint64_t arg = (uint64_t)ops[3 * o + 2];
        for (j = 0; j < count; j++) {
            uint64_t v = 0;
            double d;
            float f;
            switch (kind) {
            case 0: v = krng_next64(&g); break;
            case 1: v = krng_next32(&g); break;
            case 2: d = krng_double(&g); memcpy(&v, &d, sizeof d); break;
            case 3: d = krng_uniform(&g, args[2 * o], args[2 * o + 1]); memcpy(&v, &d, sizeof d); break;
            case 4: v = krng_bounded(&g, arg); break;
            case 5: d = krng_normal(&g); memcpy(&v, &d, sizeof d); break;
            case 6: f = krng_normal_f(&g); { uint32_t u; memcpy(&u, &f, sizeof f); v = u; } break;
            case 7: f = krng_float(&g); { uint32_t u; memcpy(&u, &f, sizeof f); v = u; } break;
            default: return -1;
            }
            out[k++] = v;
        }
    }
    for (j = 0; j < 4; j++) {
        branches[j] = krng_branches[j] - before[j];
    }
    return k;
}

int ksim_zig_table(int which, uint64_t *out)
{
    int i;
    for (i = 0; i < 256; i++) {
        switch (which) {
        case 0: out[i] = krng_table_ki_d(i); break;
        case 1: out[i] = krng_table_ki_f(i); break;
        default: return -1;
        }
    }
    return 256;
}
