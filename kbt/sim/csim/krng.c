/* kbt's random stream, equal draw for draw to numpy's (see krng.h). */
#include "krng.h"

#include <math.h>
#include <string.h>

#include "kzig.h"

int64_t krng_branches[4];

/* ---- 128-bit arithmetic on (hi, lo) pairs ---- */

#if defined(__SIZEOF_INT128__) && !defined(KRNG_NO_INT128)
__extension__ typedef unsigned __int128 u128;

static void mul_add(uint64_t *hi, uint64_t *lo, uint64_t mhi, uint64_t mlo, uint64_t ahi, uint64_t alo)
{
    u128 s = ((u128)*hi << 64) | *lo, m = ((u128)mhi << 64) | mlo, a = ((u128)ahi << 64) | alo;
    s = s * m + a;
    *hi = (uint64_t)(s >> 64);
    *lo = (uint64_t)s;
}

static uint64_t mul_hi64(uint64_t a, uint64_t b, uint64_t *lo)
{
    u128 p = (u128)a * b;
    *lo = (uint64_t)p;
    return (uint64_t)(p >> 64);
}
#else
static uint64_t mul_hi64(uint64_t a, uint64_t b, uint64_t *lo)
{
    uint64_t a0 = a & 0xFFFFFFFFu, a1 = a >> 32, b0 = b & 0xFFFFFFFFu, b1 = b >> 32;
    uint64_t p00 = a0 * b0, p01 = a0 * b1, p10 = a1 * b0, p11 = a1 * b1;
    uint64_t mid = (p00 >> 32) + (p01 & 0xFFFFFFFFu) + (p10 & 0xFFFFFFFFu);
    *lo = (mid << 32) | (p00 & 0xFFFFFFFFu);
    return p11 + (p01 >> 32) + (p10 >> 32) + (mid >> 32);
}

static void mul_add(uint64_t *hi, uint64_t *lo, uint64_t mhi, uint64_t mlo, uint64_t ahi, uint64_t alo)
{
    uint64_t plo, phi = mul_hi64(*lo, mlo, &plo);
    phi += *hi * mlo + *lo * mhi; /* the cross terms' low halves; the rest is past 2^128 */
    plo += alo;
    phi += ahi + (plo < alo);
    *hi = phi;
    *lo = plo;
}
#endif

/* PCG64's multiplier, 0x2360ED051FC65DA44385DF649FCCF645 */
#define MUL_HI 0x2360ED051FC65DA4u
#define MUL_LO 0x4385DF649FCCF645u

static void step(krng_t *g)
{
    mul_add(&g->hi, &g->lo, MUL_HI, MUL_LO, g->inc_hi, g->inc_lo);
}

/* PCG64's output (XSL RR) after a step; inline in the 32-bit draws that the noise takes */
static inline uint64_t next64(krng_t *g)
{
    uint64_t x;
    unsigned rot;
    step(g);
    x = g->hi ^ g->lo;
    rot = (unsigned)(g->hi >> 58);
    return (x >> rot) | (x << ((64u - rot) & 63u));
}

uint64_t krng_next64(krng_t *g)
{
    return next64(g);
}

static inline uint32_t next32(krng_t *g)
{
    uint64_t v;
    if (g->has32) {
        g->has32 = 0;
        return g->buf32;
    }
    v = next64(g);
    g->has32 = 1;
    g->buf32 = (uint32_t)(v >> 32);
    return (uint32_t)v;
}

uint32_t krng_next32(krng_t *g)
{
    return next32(g);
}

double krng_double(krng_t *g)
{
    return (double)(krng_next64(g) >> 11) * (1.0 / 9007199254740992.0);
}

float krng_float(krng_t *g)
{
    return (float)(next32(g) >> 8) * (1.0f / 16777216.0f);
}

double krng_uniform(krng_t *g, double low, double range)
{
    return low + range * krng_double(g);
}

/* ---- SeedSequence ---- */

#define SS_POOL 4

static uint32_t hash_word(uint32_t v, uint32_t *k)
{
    v ^= *k;
    *k *= 0x931E8875u;
    v *= *k;
    return v ^ (v >> 16);
}

static uint32_t mix2(uint32_t x, uint32_t y)
{
    uint32_t r = 0xCA01F9DDu * x - 0x4973F715u * y;
    return r ^ (r >> 16);
}

void krng_seed(krng_t *g, const uint32_t *entropy, int n_entropy)
{
    uint32_t pool[SS_POOL], words[8], k = 0x43B0D7E5u, kb = 0x8B51F9DDu;
    uint64_t w[4];
    int i, j;
    for (i = 0; i < SS_POOL; i++) {
        pool[i] = hash_word(i < n_entropy ? entropy[i] : 0u, &k);
    }
    for (i = 0; i < SS_POOL; i++) {
        for (j = 0; j < SS_POOL; j++) {
            if (i != j) {
                pool[j] = mix2(pool[j], hash_word(pool[i], &k));
            }
        }
    }
    for (i = SS_POOL; i < n_entropy; i++) {
        for (j = 0; j < SS_POOL; j++) {
            pool[j] = mix2(pool[j], hash_word(entropy[i], &k));
        }
    }
    /* generate_state(8 words), read as four little-endian 64-bit words */
    for (i = 0; i < 8; i++) {
        uint32_t v = pool[i % SS_POOL] ^ kb;
        kb *= 0x58F38DEDu;
        v *= kb;
        words[i] = v ^ (v >> 16);
    }
    for (i = 0; i < 4; i++) {
        w[i] = ((uint64_t)words[2 * i + 1] << 32) | words[2 * i];
    }
    /* PCG64: state from (w0, w1), stream from (w2, w3), high word first */
    g->hi = g->lo = 0;
    g->inc_hi = (w[2] << 1) | (w[3] >> 63);
    g->inc_lo = (w[3] << 1) | 1u;
    step(g);
    g->lo += w[1];
    g->hi += w[0] + (g->lo < w[1]);
    step(g);
    g->has32 = 0;
    g->buf32 = 0;
}

/* ---- bounded integers ---- */

uint64_t krng_bounded(krng_t *g, uint64_t rng)
{
    if (rng == 0) {
        return 0;
    }
    if (rng < 0xFFFFFFFFu) {
        uint32_t excl = (uint32_t)rng + 1u, low;
        uint64_t m = (uint64_t)krng_next32(g) * excl;
        low = (uint32_t)m;
        if (low < excl) {
            uint32_t floor_ = (uint32_t)(0xFFFFFFFFu - (uint32_t)rng) % excl;
            while (low < floor_) {
                m = (uint64_t)krng_next32(g) * excl;
                low = (uint32_t)m;
            }
        }
        return m >> 32;
    }
    if (rng == 0xFFFFFFFFu) {
        return krng_next32(g);
    }
    if (rng == UINT64_MAX) {
        return krng_next64(g);
    }
    {
        uint64_t excl = rng + 1u, low, hi = mul_hi64(krng_next64(g), excl, &low);
        if (low < excl) {
            uint64_t floor_ = (UINT64_MAX - rng) % excl;
            while (low < floor_) {
                hi = mul_hi64(krng_next64(g), excl, &low);
            }
        }
        return hi;
    }
}

/* ---- normals: the ziggurat ---- */

/* -x when sign is 1: the sign bit flipped, which is IEEE negation exactly, without a branch
 * (the sign is a coin toss: a branch on it mispredicts half the time) */
static double flip_d(double x, uint64_t sign)
{
    uint64_t b;
    memcpy(&b, &x, sizeof b);
    b ^= sign << 63;
    memcpy(&x, &b, sizeof b);
    return x;
}

static float flip_f(float x, uint32_t sign)
{
    uint32_t b;
    memcpy(&b, &x, sizeof b);
    b ^= sign << 31;
    memcpy(&x, &b, sizeof b);
    return x;
}

static const double ZIG_R = 3.6541528853610087963519472518;
static const double ZIG_INV_R = 0.27366123732975827203338247596;
static const float ZIG_R_F = 3.6541528853610087963519472518f;
static const float ZIG_INV_R_F = 0.27366123732975827203338247596f;

double krng_normal(krng_t *g)
{
    for (;;) {
        uint64_t r = krng_next64(g), mag;
        int strip = (int)(r & 0xFF);
        double x;
        r >>= 8;
        mag = (r >> 1) & 0x000FFFFFFFFFFFFFu;
        x = flip_d((double)mag * kz_wi_d[strip], r & 1u);
        if (mag < kz_ki_d[strip]) {
            return x;
        }
        if (strip == 0) {
            krng_branches[0]++;
            for (;;) {
                double a = -ZIG_INV_R * log1p(-krng_double(g));
                double b = -log1p(-krng_double(g));
                if (b + b > a * a) {
                    return (mag >> 8) & 1u ? -(ZIG_R + a) : ZIG_R + a;
                }
            }
        }
        krng_branches[1]++;
        if ((kz_fi_d[strip - 1] - kz_fi_d[strip]) * krng_double(g) + kz_fi_d[strip] < exp(-0.5 * x * x)) {
            return x;
        }
    }
}

static float normal_f_rest(krng_t *g, uint32_t r);

static inline float normal_f(krng_t *g)
{
    uint32_t r = next32(g), mag = (r >> 9) & 0x7FFFFFu;
    int strip = (int)(r & 0xFF);
    float x = flip_f((float)mag * kz_wi_f[strip], (r >> 8) & 1u);
    if (mag < kz_ki_f[strip]) {
        return x;
    }
    return normal_f_rest(g, r);
}

/* normal_f from a draw r outside its strip's box: the tail, the wedge, or the draws after a
 * rejection. */
static float normal_f_rest(krng_t *g, uint32_t r)
{
    for (;;) {
        uint32_t mag = (r >> 9) & 0x7FFFFFu;
        int strip = (int)(r & 0xFF);
        float x = flip_f((float)mag * kz_wi_f[strip], (r >> 8) & 1u);
        if (mag < kz_ki_f[strip]) {
            return x;
        }
        if (strip == 0) {
            krng_branches[2]++;
            for (;;) {
                float a = -ZIG_INV_R_F * log1pf(-krng_float(g));
                float b = -log1pf(-krng_float(g));
                if (b + b > a * a) {
                    return (mag >> 8) & 1u ? -(ZIG_R_F + a) : ZIG_R_F + a;
                }
            }
        }
        krng_branches[3]++;
        if ((kz_fi_f[strip - 1] - kz_fi_f[strip]) * krng_float(g) + kz_fi_f[strip] < exp(-0.5 * x * x)) {
            return x;
        }
        r = next32(g);
    }
}

float krng_normal_f(krng_t *g)
{
    return normal_f(g);
}

void krng_normal_f_fill(krng_t *g, float *out, long n)
{
    /* The stream's state in scalar locals: the stores into out cannot alias them (they may alias
     * *g, for all the compiler knows), so the state stays in registers from draw to draw.  The
     * draws are normal_f's: next32 and the box test here, the rest (about 1 draw in 100) by
     * normal_f_rest on *g. */
#if defined(__SIZEOF_INT128__) && !defined(KRNG_NO_INT128)
    /* the LCG state as one 128-bit integer (as hi, lo pairs GCC moves it through vector registers) */
    u128 st = ((u128)g->hi << 64) | g->lo;
    const u128 mul = ((u128)MUL_HI << 64) | MUL_LO, inc = ((u128)g->inc_hi << 64) | g->inc_lo;
#define KRNG_FILL_STEP() (st = st * mul + inc, hi = (uint64_t)(st >> 64), lo = (uint64_t)st)
#define KRNG_FILL_SAVE() (g->hi = (uint64_t)(st >> 64), g->lo = (uint64_t)st)
#define KRNG_FILL_LOAD() (st = ((u128)g->hi << 64) | g->lo)
    uint64_t hi, lo;
#else
    uint64_t hi = g->hi, lo = g->lo;
    const uint64_t inc_hi = g->inc_hi, inc_lo = g->inc_lo;
#define KRNG_FILL_STEP() mul_add(&hi, &lo, MUL_HI, MUL_LO, inc_hi, inc_lo)
#define KRNG_FILL_SAVE() (g->hi = hi, g->lo = lo)
#define KRNG_FILL_LOAD() (hi = g->hi, lo = g->lo)
#endif
    int has32 = g->has32;
    uint32_t buf32 = g->buf32;
    long i;
    for (i = 0; i < n; i++) {
        uint32_t r, mag;
        int strip;
        float x;
        if (has32) { /* next32 */
            has32 = 0;
            r = buf32;
        } else {
            uint64_t v;
            unsigned rot;
            KRNG_FILL_STEP();
            v = hi ^ lo;
            rot = (unsigned)(hi >> 58);
            v = (v >> rot) | (v << ((64u - rot) & 63u));
            has32 = 1;
            buf32 = (uint32_t)(v >> 32);
            r = (uint32_t)v;
        }
        mag = (r >> 9) & 0x7FFFFFu;
        strip = (int)(r & 0xFF);
        x = flip_f((float)mag * kz_wi_f[strip], (r >> 8) & 1u);
        if (mag < kz_ki_f[strip]) {
            out[i] = x;
            continue;
        }
        KRNG_FILL_SAVE();
        g->has32 = has32;
        g->buf32 = buf32;
        out[i] = normal_f_rest(g, r);
        KRNG_FILL_LOAD();
        has32 = g->has32;
        buf32 = g->buf32;
    }
    KRNG_FILL_SAVE();
    g->has32 = has32;
    g->buf32 = buf32;
#undef KRNG_FILL_STEP
#undef KRNG_FILL_SAVE
#undef KRNG_FILL_LOAD
}

uint64_t krng_table_ki_d(int strip)
{
    return kz_ki_d[strip & 0xFF];
}

uint32_t krng_table_ki_f(int strip)
{
    return kz_ki_f[strip & 0xFF];
}
