/* kbt's own simulator core for the foraging world (physics = "kbt").
 *
 * Two entry points, both plain C99 over caller-owned arrays, loaded by
 * kbt/sim/native.py with ctypes (compiled on first use, see there):
 *
 *   ksim_run      one whole run of the foraging experiment: physics, region
 *                 sensing, messages, gradients, the tree (ticked by kbt's C
 *                 runtime, kbt/runtime/bt.c) and the fitness counts, with no
 *                 Python between steps;
 *   ksim_arena_*  the physics of one arena alone: discs driven toward goal
 *                 velocities, for running other controllers against kbt's
 *                 world.
 *
 * Physics (one arena: unit-mass discs of radius P_RADIUS inside four walls):
 * the contact model of Chipmunk2D, which pymunk (the reference engine)
 * wraps, re-implemented for circles and segments only: at each step,
 * positions are integrated with the velocities of the last step (plus the
 * position-correction velocities), contacts are found at the new positions
 * among a list of nearby pairs (rebuilt through a uniform grid once a robot
 * has moved far enough), the drive forces are integrated into the
 * velocities, last step's impulses are applied again (warm start), then
 * P_ITERS rounds of sequential impulses with Coulomb friction clamp each
 * contact's accumulated normal impulse at >= 0 and its friction at
 * |jt| <= mu jn; overlap beyond P_SLOP is removed by a separate bias
 * velocity of P_BIAS_COEF x overlap / dt.  Contacts that break and form again
 * within three steps keep their accumulated impulses but are not warm
 * started (Chipmunk's arbiter cache).  Everything in double precision;
 * build without -ffast-math and with -ffp-contract=off so that results are
 * the same on every x86-64 and AArch64 host.
 */
#ifndef KBT_KSIM_H
#define KBT_KSIM_H

#include <stdint.h>

/* Parameters: a double array indexed by these (kbt/sim/native.py fills it). */
enum {
    P_HALF_W, P_HALF_H, P_RADIUS, P_DT, P_SLOP, P_BIAS_COEF, P_ITERS, P_MU_RR, P_MU_RW,
    P_INERTIA, P_DAMP, P_CELL,
    P_NEST2, P_FOOD2, P_RANGE2, P_RECEPT, P_HOP_LIMIT, P_FAR, P_SENSE_RATIO,
    P_FWD, P_TURN, P_TURN_FWD, P_OFFSET, P_SIG_V, P_SIG_W,
    P_TICK_STEPS, P_MSG_STEPS, P_MEDIAN, P_SMOOTH, P_N_STEPS,
    /* kilobox's model (world parameters of the same names; 0 = the paper's): the kilobot
     * clock's period (0: none), kilo ticks between tree ticks and region samples, the
     * message period on that clock (s), the majority region filter, the density the
     * average starts at (blackboard units), distance truncation (m), first-heard ties,
     * hop counts kept through a tick without messages */
    P_KILOTICK, P_CTRL_KT, P_SENSE_KT, P_MSG_PERIOD, P_MAJORITY, P_INIT_DENS, P_DIST_RES, P_TIES_FIRST,
    P_KEEP_HOPS,
    /* restitution of contacts, applied as Box2D does: only to approach speeds above the threshold */
    P_RESTITUTION, P_REST_THRESHOLD,
    /* ksim_run_seeded's draws: motor bias scales, the kilobox clock's rate sd and offset bound (s) */
    P_LIN_BIAS, P_ANG_BIAS, P_CLOCK_SD, P_CLOCK_OFFSET,
    P_COUNT
};

/* ksim_run's records (each NULL unless recording), per robot tick t and robot r:
 * rec_f[(t*n + r)*4 + {0,1,2,3}] = time, x, y, heading; rec_i[(t*n + r)*2 + {0,1}]
 * = motor, carrying; rec_bb[(t*n + r)*10 + e] = blackboard entry e before the
 * tick; rec_draws[(t*n + r)*n_keys + k] = probm draw of stream k at the tick. */
typedef struct {
    double *rec_f;
    int8_t *rec_i;
    float *rec_bb;
    float *rec_draws;
} ksim_records;

/* One run.  n robots start at xy[2r], xy[2r+1] with angle heading[r]; phase[r]
 * in [0, tick_steps); bias[2r], bias[2r+1] the linear and angular motor biases;
 * clock[2r], clock[2r+1] robot r's clock rate and offset (s), read only when
 * P_KILOTICK > 0: then at step s (0-based; kilobox updates its robots before
 * each physics step, at t = (s + 1) dt) robot r's local time is
 * L = ((s + 1) dt + offset) rate and its kilo tick count K = floor(L / P_KILOTICK);
 * it sends when L exceeds its last send by more than P_MSG_PERIOD, samples the
 * region when K exceeds its last sample's by at least P_SENSE_KT and ticks
 * when K exceeds its last tick's by at least P_CTRL_KT (all starting at 0), in
 * that order within a step; phase is then unused;
 * noise[(s*n + r)*2 + {0,1}] standard normals for step s; key the run's
 * 64-bit event key.  image: the tree's memory image (kbt.encode), image_len
 * bytes; key_of[off] the draw stream of the probm at byte offset off (-1
 * elsewhere), n_keys the number of streams.  counts[0] = food delivered,
 * counts[1] = pickups, counts[2] = contacts solved summed over the steps, counts[3] = messages
 * received (sends heard, summed over the run).  Returns 0, 1 for a bad image, 2 for no memory. */
int ksim_run(const double *P, int n, const double *xy, const double *heading, const int32_t *phase,
             const double *bias, const double *clock, const float *noise, uint64_t key, const uint8_t *image, int image_len,
             const int32_t *key_of, int n_keys, int64_t *counts, const ksim_records *rec);

/* ksim_run with its randomness drawn in the core, as kbt.sim.native.run drew it from
 * numpy.random.Generator(PCG64(SeedSequence(entropy))) (krng.h, bit for bit): start
 * headings uniform in [-pi, pi), phases integers in [0, tick_steps), linear then angular
 * biases (normals x P_LIN_BIAS, x P_ANG_BIAS), the event key (a 64-bit draw), then each
 * step's 2n float normals as the step comes, and, when P_KILOTICK > 0, after all of those,
 * the clock rates (1 + normal x P_CLOCK_SD) and offsets (uniform in [0, P_CLOCK_OFFSET)).
 * pose_heading: start headings that replace the drawn ones (NULL: the drawn). */
int ksim_run_seeded(const double *P, int n, const double *xy, const double *pose_heading, const uint32_t *entropy,
                    int n_entropy, const uint8_t *image, int image_len, const int32_t *key_of, int n_keys,
                    int64_t *counts, const ksim_records *rec);

/* The stream alone, for tests: seeded from entropy (or started at state), ops[3o..3o+2] = (kind, count, arg)
 * writes count draws to out: 0 next64, 1 next32, 2 double, 3 uniform(args[2o], range
 * args[2o+1]), 4 bounded(arg), 5 normal, 6 float normal, 7 float (doubles and floats as
 * their bits).  branches: krng_branches' increments.  Returns the draws written (-1: bad op). */
int ksim_rng_fill(const uint32_t *entropy, int n_entropy, const uint64_t *state, const int64_t *ops, int n_ops,
                  const double *args, uint64_t *out, int64_t *branches);
/* state: NULL, or the PCG64 state to start from instead of the seeded one (high and low words
 * of the LCG state, then of the increment).  ksim_zig_table: out[0..255] = the ziggurat's ki
 * for doubles (which 0) or floats (1). */
int ksim_zig_table(int which, uint64_t *out);

/* Physics only.  new: n discs at xy with angles a, at rest (NULL: no memory).
 * step: pull each body toward goal[3r..3r+2] = (vx, vy, w) (world frame) by a
 * force m P_DAMP (goal_v - v) and a torque I P_DAMP (goal_w - w), then one
 * step.  get: state[6r..6r+5] = x, y, angle, vx, vy, w.  contacts: the
 * number of contacts the last step solved (-1: the arena ran out of memory,
 * its steps since are wrong).  quad_contacts: the contacts solved four at a time
 * (AVX2 lanes, in crowds), summed over the steps (tests).  free: release. */
typedef struct ksim_arena ksim_arena;
ksim_arena *ksim_arena_new(const double *P, int n, const double *xy, const double *a);
void ksim_arena_step(ksim_arena *arena, const double *goal);
void ksim_arena_get(const ksim_arena *arena, double *state);
int ksim_arena_contacts(const ksim_arena *arena);
int64_t ksim_arena_quad_contacts(const ksim_arena *arena);
void ksim_arena_free(ksim_arena *arena);

#endif
