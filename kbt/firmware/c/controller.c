/* kbt firmware: the foraging controller of Jones et al. (DARS 2016) for the
 * kilobot, around a behaviour tree compiled by `kbt compile`.
 *
 * Written by `kbt firmware`.  The same file builds for the robot (avr-gcc,
 * kilolib) and for the host (KBT_HOST defined, kbt's kilolib_host.c), where
 * `kbt sim --controller firmware` runs one copy of this program per robot.
 *
 * What it does (kbt's REFERENCE, section 3, as `kbt sim` models it):
 *   - every kilo_tick the loop checks two schedules, counted from setup:
 *     region sensing at KBT_SENSE_HZ (8 Hz) and the control step at
 *     KBT_CONTROL_HZ (2 Hz); sample j is due at kilo_ticks >= j x 31 / 8,
 *     tick i at kilo_ticks >= i x 31 / 2 (integer arithmetic, no drift);
 *   - a sample classifies the light under the robot into nest / gap / food
 *     (KBT_CLASSIFIER: the DLP colour-wheel pattern, or an ambient threshold)
 *     into a ring of KBT_MEDIAN_WINDOW readings; a control step takes their
 *     median (codes ordered nest < gap < food);
 *   - messages received since the last step (on_rx) leave the best
 *     hop-count offer per gradient (fewest hops, then the shortest resulting
 *     distance), the signal flag, and each distinct sender's distance;
 *   - a control step: food pickup / delivery, hop counts and distances to
 *     food and nest, raw density, their moving averages over KBT_SMOOTHING
 *     steps and the changes of the averages, the blackboard (entries 3..9),
 *     one tick of the tree (kbt's runtime, bt.c), the motors from entry 0
 *     (spin-up when a motor starts from rest, the robot's calibrated duties),
 *     the outgoing message (signal flag from send_signal > 0.5).
 *
 * Units: distances are whole millimetres (estimate_distance's unit), hop
 * counts stop at KBT_HOP_LIMIT; on the blackboard distances and their
 * changes are metres and densities thousands of kilobots per m^2 (the units
 * the trees' constants were evolved for).
 *
 * Message payload (9 bytes): uid (2, little-endian), signal, hops to food,
 * distance to food (2, mm), hops to nest, distance to nest (2, mm).
 */
#include <stdint.h>
#include <string.h>

#include "kilolib.h"
#include "bt.h"
#include "kbt_config.h"
#include "bt_tree.h"

#if defined(__AVR__)
#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/delay.h>
#define KBT_ATOMIC_BEGIN { uint8_t kbt_sreg = SREG; cli();
#define KBT_ATOMIC_END SREG = kbt_sreg; }
#define KBT_WAIT_US(us) _delay_us(us)
#else
#define KBT_ATOMIC_BEGIN {
#define KBT_ATOMIC_END }
#endif

#ifdef KBT_HOST
void kbt_host_wait_us(uint16_t us);
#define KBT_WAIT_US(us) kbt_host_wait_us(us)
#endif

#define KBT_NEST 0
#define KBT_GAP 1
#define KBT_FOOD 2
#define KBT_NO_SAMPLE 0xFF

/* Motor codes on the blackboard (bt.h: 1 left, 2 right, 3 forward). */
#define KBT_OFF 0
#define KBT_LEFT 1
#define KBT_RIGHT 2
#define KBT_FORWARD 3

/* Everything this program remembers, in one struct (on the host, one per
 * robot, selected before every call: Kilombo's approach). */
struct kbt_state {
    float bb[BT_ENTRIES];
    uint32_t start;      /* kilo_ticks at setup */
    uint32_t n_samples;  /* region samples due so far */
    uint32_t n_ticks;    /* control steps so far */
    /* region sensing */
    uint8_t sense[KBT_MEDIAN_WINDOW];
    uint8_t sense_ptr;
    /* gradients, raw (what this robot sends) */
    uint8_t hops_food, hops_nest;
    uint16_t dist_food, dist_nest; /* mm */
    uint8_t carrying;
    uint8_t motor;
    uint8_t sending; /* a message is ready (after the first control step) */
    /* moving averages: integer rings for distances (exact sums), float for density */
    uint16_t hist_food[KBT_SMOOTHING], hist_nest[KBT_SMOOTHING];
    float hist_density[KBT_SMOOTHING];
    uint8_t hist_ptr;
    uint32_t sum_food, sum_nest; /* the last step's sums, mm */
    float avg_density;
    /* inbox: what was heard since the last control step (written by on_rx) */
    uint8_t in_any, in_signal;
    uint8_t in_hops_food, in_hops_nest;
    uint16_t in_dist_food, in_dist_nest;
    uint8_t n_heard;
    uint16_t heard_uid[KBT_MAX_NEIGHBOURS];
    uint8_t heard_mm[KBT_MAX_NEIGHBOURS];
    /* the outgoing message */
    message_t msg;
    /* food delivered to the nest / picked up, for the experimenter */
    uint16_t deliveries, pickups;
    uint8_t dead; /* the tree image failed bt_init: never move */
#ifdef KBT_HOST
    uint8_t tree[BT_TREE_SIZE]; /* each robot's own copy of the tree's memory */
#endif
};

#ifdef KBT_HOST
extern void *kbt_me;
#define ME ((struct kbt_state *)kbt_me)
#define TREE (ME->tree)
const uint16_t kbt_state_bytes = sizeof(struct kbt_state);
#else
static struct kbt_state kbt_state_mem;
#define ME (&kbt_state_mem)
#define TREE bt_tree
#endif

/* ---------------------------------------------------------------- sensing */

#if KBT_CLASSIFIER == KBT_CLASSIFIER_DLP
/* The paper's region sensor: a DLP projector's colour wheel gives each
 * colour its own brightness pattern.  16 samples 520 us apart cover one
 * 8.3 ms wheel period; threshold them halfway between the extremes and
 * count the bright pulses (circularly): none (too little contrast): black;
 * one short pulse (about 1.2 ms): a primary colour; one long pulse (about
 * 3.5 ms): cyan or yellow; two pulses: magenta. */
static uint8_t dlp_class(void)
{
    int16_t s[16];
    int16_t lo = 32767, hi = -1, thr;
    uint8_t i, runs = 0, bright = 0, prev;
    for (i = 0; i < 16; i++) {
        int16_t v = get_ambientlight();
        if (v < 0) {
            return KBT_NO_SAMPLE; /* the receiver was busy: skip this sample */
        }
        s[i] = v;
        if (v < lo) {
            lo = v;
        }
        if (v > hi) {
            hi = v;
        }
        if (i < 15) {
            KBT_WAIT_US(KBT_DLP_WAIT_US);
        }
    }
    if (hi - lo < KBT_DLP_MIN_CONTRAST) {
        return KBT_DLP_BLACK;
    }
    thr = (int16_t)(lo + (hi - lo) / 2);
    prev = s[15] > thr;
    for (i = 0; i < 16; i++) {
        uint8_t b = s[i] > thr;
        bright += b;
        runs += b && !prev;
        prev = b;
    }
    if (runs >= 2) {
        return KBT_DLP_MAGENTA;
    }
    return bright <= KBT_DLP_SHORT_MAX ? KBT_DLP_PRIMARY : KBT_DLP_SECONDARY;
}

static uint8_t read_region(void)
{
    uint8_t c = dlp_class();
    if (c == KBT_NO_SAMPLE) {
        return c;
    }
    return c == KBT_DLP_NEST ? KBT_NEST : c == KBT_DLP_FOOD ? KBT_FOOD : KBT_GAP;
}
#else
/* A plain ambient-light threshold: dark nest, bright food (or as configured). */
static uint8_t read_region(void)
{
    int16_t v = get_ambientlight();
    if (v < 0) {
        return KBT_NO_SAMPLE;
    }
    if (v < KBT_AMBIENT_NEST_BELOW) {
        return KBT_NEST;
    }
    return v > KBT_AMBIENT_FOOD_ABOVE ? KBT_FOOD : KBT_GAP;
}
#endif

/* The median of the last KBT_MEDIAN_WINDOW readings. */
static uint8_t median_region(void)
{
    uint8_t i, n_nest = 0, n_gap = 0;
    for (i = 0; i < KBT_MEDIAN_WINDOW; i++) {
        n_nest += ME->sense[i] == KBT_NEST;
        n_gap += ME->sense[i] == KBT_GAP;
    }
    if (n_nest > KBT_MEDIAN_WINDOW / 2) {
        return KBT_NEST;
    }
    return n_nest + n_gap > KBT_MEDIAN_WINDOW / 2 ? KBT_GAP : KBT_FOOD;
}

/* --------------------------------------------------------------- messages */

static void clear_inbox(void)
{
    ME->in_any = 0;
    ME->in_signal = 0;
    ME->in_hops_food = 0xFF;
    ME->in_hops_nest = 0xFF;
    ME->in_dist_food = 0xFFFF;
    ME->in_dist_nest = 0xFFFF;
    ME->n_heard = 0;
}

static uint16_t rd16(const uint8_t *p)
{
    return (uint16_t)(p[0] | ((uint16_t)p[1] << 8));
}

static void offer(uint8_t *best_hops, uint16_t *best_dist, uint8_t hops, uint16_t dist, uint8_t d)
{
    uint32_t cand = (uint32_t)dist + d;
    if (cand > 0xFFFE) {
        cand = 0xFFFE;
    }
    if (hops < *best_hops || (hops == *best_hops && cand < *best_dist)) {
        *best_hops = hops;
        *best_dist = (uint16_t)cand;
    }
}

static void on_rx(message_t *m, distance_measurement_t *dm)
{
    uint8_t d = estimate_distance(dm);
    uint16_t uid;
    uint8_t i;
    if (m->type != NORMAL) {
        return;
    }
    uid = rd16(m->data);
    ME->in_any = 1;
    if (m->data[2]) {
        ME->in_signal = 1;
    }
    offer(&ME->in_hops_food, &ME->in_dist_food, m->data[3], rd16(m->data + 4), d);
    offer(&ME->in_hops_nest, &ME->in_dist_nest, m->data[6], rd16(m->data + 7), d);
    /* density: one distance per distinct sender, the latest */
    for (i = 0; i < ME->n_heard; i++) {
        if (ME->heard_uid[i] == uid) {
            ME->heard_mm[i] = d;
            return;
        }
    }
    if (ME->n_heard < KBT_MAX_NEIGHBOURS) {
        ME->heard_uid[ME->n_heard] = uid;
        ME->heard_mm[ME->n_heard] = d;
        ME->n_heard++;
    }
}

static message_t *on_tx(void)
{
    return ME->sending ? &ME->msg : 0;
}

static void compose_message(void)
{
    KBT_ATOMIC_BEGIN
    ME->msg.type = NORMAL;
    ME->msg.data[0] = (uint8_t)kilo_uid;
    ME->msg.data[1] = (uint8_t)(kilo_uid >> 8);
    ME->msg.data[2] = ME->bb[BT_SEND_SIGNAL] > 0.5f ? 1 : 0;
    ME->msg.data[3] = ME->hops_food;
    ME->msg.data[4] = (uint8_t)ME->dist_food;
    ME->msg.data[5] = (uint8_t)(ME->dist_food >> 8);
    ME->msg.data[6] = ME->hops_nest;
    ME->msg.data[7] = (uint8_t)ME->dist_nest;
    ME->msg.data[8] = (uint8_t)(ME->dist_nest >> 8);
    ME->msg.crc = message_crc(&ME->msg);
    ME->sending = 1;
    KBT_ATOMIC_END
}

/* ----------------------------------------------------------------- motors */

static void drive(uint8_t motor)
{
    uint8_t was = ME->motor;
    /* a motor starting from rest needs a burst at full power */
    uint8_t left_starts = (motor == KBT_FORWARD || motor == KBT_LEFT) && !(was == KBT_FORWARD || was == KBT_LEFT);
    uint8_t right_starts = (motor == KBT_FORWARD || motor == KBT_RIGHT) && !(was == KBT_FORWARD || was == KBT_RIGHT);
    if (motor == was) {
        return;
    }
    if (left_starts || right_starts) {
        spinup_motors();
    }
    switch (motor) {
    case KBT_FORWARD:
        set_motors(kilo_straight_left, kilo_straight_right);
        break;
    case KBT_LEFT:
        set_motors(kilo_turn_left, 0);
        break;
    case KBT_RIGHT:
        set_motors(0, kilo_turn_right);
        break;
    default:
        set_motors(0, 0);
        break;
    }
    ME->motor = motor;
}

/* ----------------------------------------------------------- control step */

static float draw(uint16_t node)
{
    uint16_t hi = rand_soft();
    uint16_t lo = rand_soft();
    (void)node;
    return (float)(uint16_t)((hi << 8) | lo) / 65536.0f; /* 16 bits, in [0, 1) */
}

static void gradient(uint8_t in_region, uint8_t any, uint8_t in_hops, uint16_t in_dist,
                     uint8_t *hops, uint16_t *dist)
{
    if (in_region) {
        *hops = 0;
        *dist = 0;
    } else if (any && in_hops < KBT_HOP_LIMIT) {
        *hops = (uint8_t)(in_hops + 1);
        *dist = in_dist;
    } else {
        *hops = KBT_HOP_LIMIT;
        *dist = KBT_FAR_MM;
    }
}

static void control_step(void)
{
    uint8_t region = median_region();
    uint8_t in_food = region == KBT_FOOD, in_nest = region == KBT_NEST;
    uint8_t any, sig, hf, hn, n, i, p;
    uint16_t df, dn;
    uint8_t mm[KBT_MAX_NEIGHBOURS];
    float dens = 0.0f, sd = 0.0f, ad;
    uint32_t sf = 0, sn = 0;

    if (!ME->carrying && in_food) {
        ME->carrying = 1;
        ME->pickups++;
    } else if (ME->carrying && in_nest) {
        ME->carrying = 0;
        ME->deliveries++;
    }
    KBT_ATOMIC_BEGIN
    any = ME->in_any;
    sig = ME->in_signal;
    hf = ME->in_hops_food;
    df = ME->in_dist_food;
    hn = ME->in_hops_nest;
    dn = ME->in_dist_nest;
    n = ME->n_heard;
    memcpy(mm, ME->heard_mm, n);
    clear_inbox();
    KBT_ATOMIC_END
    gradient(in_food, any, hf, df, &ME->hops_food, &ME->dist_food);
    gradient(in_nest, any, hn, dn, &ME->hops_nest, &ME->dist_nest);
    /* raw density, kilobots per m^2 over distinct senders, in thousands:
     * 1 / (pi (d / 1000)^2) / 1000 = 1000 / (pi d^2), d in mm */
    for (i = 0; i < n; i++) {
        float d = mm[i] ? (float)mm[i] : 1.0f;
        dens += 1000.0f / (3.14159265f * d * d);
    }
    p = ME->hist_ptr;
    ME->hist_food[p] = ME->dist_food;
    ME->hist_nest[p] = ME->dist_nest;
    ME->hist_density[p] = dens;
    ME->hist_ptr = (uint8_t)((p + 1) % KBT_SMOOTHING);
    for (i = 0; i < KBT_SMOOTHING; i++) {
        sf += ME->hist_food[i];
        sn += ME->hist_nest[i];
        sd += ME->hist_density[i];
    }
    ad = sd / KBT_SMOOTHING;
    ME->bb[BT_RECEIVED_SIGNAL] = sig ? 1.0f : 0.0f;
    ME->bb[BT_DETECTED_FOOD] = in_food ? 1.0f : 0.0f;
    ME->bb[BT_CARRYING_FOOD] = ME->carrying ? 1.0f : 0.0f;
    ME->bb[BT_DENSITY] = ad;
    ME->bb[BT_DELTA_DENSITY] = ad - ME->avg_density;
    /* changes of the averages from the exact integer sums: one rounding */
    ME->bb[BT_DELTA_DIST_FOOD] = (float)((int32_t)sf - (int32_t)ME->sum_food) / (KBT_SMOOTHING * 1000.0f);
    ME->bb[BT_DELTA_DIST_NEST] = (float)((int32_t)sn - (int32_t)ME->sum_nest) / (KBT_SMOOTHING * 1000.0f);
    ME->avg_density = ad;
    ME->sum_food = sf;
    ME->sum_nest = sn;

    bt_tick(TREE, ME->bb, draw);
    drive((uint8_t)ME->bb[BT_MOTORS]);
    set_color(ME->carrying ? RGB(0, 1, 0) : RGB(0, 0, 0));
    compose_message();
}

/* ------------------------------------------------------------ setup, loop */

static void setup(void)
{
    uint8_t i, r;
    memset(ME, 0, sizeof *ME);
#ifdef KBT_HOST
    memcpy(ME->tree, bt_tree, BT_TREE_SIZE);
#endif
    if (bt_init(TREE, BT_TREE_SIZE) != 0) {
        set_color(RGB(3, 0, 0)); /* a bad tree image: red, and never move */
        ME->dead = 1;
        return;
    }
    rand_seed(rand_hard());
    ME->hops_food = KBT_HOP_LIMIT;
    ME->hops_nest = KBT_HOP_LIMIT;
    ME->dist_food = KBT_FAR_MM;
    ME->dist_nest = KBT_FAR_MM;
    for (i = 0; i < KBT_SMOOTHING; i++) {
        ME->hist_food[i] = KBT_FAR_MM;
        ME->hist_nest[i] = KBT_FAR_MM;
    }
    ME->sum_food = (uint32_t)KBT_FAR_MM * KBT_SMOOTHING;
    ME->sum_nest = (uint32_t)KBT_FAR_MM * KBT_SMOOTHING;
    clear_inbox();
    /* the median filter starts full of the region the robot starts in */
    do {
        r = read_region();
    } while (r == KBT_NO_SAMPLE);
    for (i = 0; i < KBT_MEDIAN_WINDOW; i++) {
        ME->sense[i] = r;
    }
    ME->start = kilo_ticks;
}

static void loop(void)
{
    uint32_t now = kilo_ticks - ME->start;
    if (ME->dead) {
        return;
    }
    if (now * KBT_SENSE_HZ >= ME->n_samples * TICKS_PER_SEC) {
        uint8_t r = read_region();
        ME->n_samples++;
        if (r != KBT_NO_SAMPLE) {
            ME->sense[ME->sense_ptr] = r;
            ME->sense_ptr = (uint8_t)((ME->sense_ptr + 1) % KBT_MEDIAN_WINDOW);
        }
    }
    if (now * KBT_CONTROL_HZ >= ME->n_ticks * TICKS_PER_SEC) {
        ME->n_ticks++;
        control_step();
    }
}

#ifdef KBT_HOST
/* What the host (tests, kbt sim) reads of one robot's state. */
struct kbt_probe {
    float bb[BT_ENTRIES];
    uint32_t n_ticks, n_samples;
    uint16_t dist_food, dist_nest, deliveries, pickups;
    uint8_t hops_food, hops_nest, carrying, motor, region, n_heard;
};

void kbt_probe(struct kbt_probe *out)
{
    memcpy(out->bb, ME->bb, sizeof out->bb);
    out->n_ticks = ME->n_ticks;
    out->n_samples = ME->n_samples;
    out->dist_food = ME->dist_food;
    out->dist_nest = ME->dist_nest;
    out->deliveries = ME->deliveries;
    out->pickups = ME->pickups;
    out->hops_food = ME->hops_food;
    out->hops_nest = ME->hops_nest;
    out->carrying = ME->carrying;
    out->motor = ME->motor;
    out->region = median_region();
    out->n_heard = ME->n_heard;
}

void kbt_counts(uint16_t *deliveries, uint16_t *pickups)
{
    *deliveries = ME->deliveries;
    *pickups = ME->pickups;
}
#define main kbt_program_main
int kbt_program_main(void);
#endif

int main(void)
{
    kilo_init();
    kilo_message_rx = on_rx;
    kilo_message_tx = on_tx;
    kilo_message_tx_success = 0;
    kilo_start(setup, loop);
    return 0;
}
