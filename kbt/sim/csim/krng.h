/* kbt's random stream: the draws numpy.random.Generator(PCG64(SeedSequence(entropy)))
 * makes, bit for bit, for the few distributions a run of kbt's simulator uses.
 *
 *   krng_seed     SeedSequence(entropy words) -> generate_state(4, uint64) -> PCG64
 *                 seeding (state and stream from the four words);
 *   krng_next64   PCG64: a 128-bit LCG, output XSL-RR of the new state;
 *   krng_next32   the low half of a 64-bit output, its high half kept for the next call
 *                 (as numpy's PCG64 buffers it; next64 leaves the buffer alone);
 *   krng_double   53 random bits / 2^53;  krng_float  24 bits / 2^24;
 *   krng_uniform  low + range * double  (Generator.uniform(low, low + range));
 *   krng_bounded  an integer in [0, rng], as Generator.integers draws it into int64/uint64:
 *                 rng < 2^32 - 1 Lemire's method on 32-bit draws, 2^32 - 1 a 32-bit draw,
 *                 2^64 - 1 a 64-bit draw, otherwise Lemire's on 64-bit draws;
 *   krng_normal, krng_normal_f  standard normals by the 256-strip ziggurat
 *                 (tables kzig.h, scripts/ziggurat_tables.py), double and float32.
 *
 * entropy: SeedSequence's words, each Python integer of the entropy list split into
 * 32-bit words, lowest first (0 is one word). */
#ifndef KBT_KRNG_H
#define KBT_KRNG_H

#include <stdint.h>

typedef struct {
    uint64_t hi, lo;       /* LCG state */
    uint64_t inc_hi, inc_lo;
    int has32;
    uint32_t buf32;
} krng_t;

void krng_seed(krng_t *g, const uint32_t *entropy, int n_entropy);
uint64_t krng_next64(krng_t *g);
uint32_t krng_next32(krng_t *g);
double krng_double(krng_t *g);
float krng_float(krng_t *g);
double krng_uniform(krng_t *g, double low, double range);
uint64_t krng_bounded(krng_t *g, uint64_t rng);
double krng_normal(krng_t *g);
float krng_normal_f(krng_t *g);
void krng_normal_f_fill(krng_t *g, float *out, long n); /* n krng_normal_f draws */

/* The ziggurats' ki tables (tests read them back). */
uint64_t krng_table_ki_d(int strip);
uint32_t krng_table_ki_f(int strip);

/* How often the ziggurats left their fast path since the library loaded:
 * [0] double tail, [1] double wedge, [2] float tail, [3] float wedge
 * (each counts the entries into the branch, not its retries). */
extern int64_t krng_branches[4];

#endif
