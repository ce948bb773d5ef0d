/* kbt's host implementation of the kilolib API, and the world loop of
 * `kbt sim --controller firmware`.
 *
 * Compiled by kbt (kbt/firmware/host.py) with the system C compiler together
 * with a program from `kbt firmware` (controller.c, built with KBT_HOST) and
 * kbt's tree runtime into one shared library, loaded with ctypes.  Written
 * for kbt from kilolib's documented interface; no kilolib code.
 *
 * Many robots share the process, so every robot has its own program state
 * (the program keeps all of it in one struct, reached through kbt_me) and
 * its own kilolib state here; `select_robot` switches both, and sets the
 * kilolib globals (kilo_ticks, kilo_uid, the calibrated duties) to that
 * robot's values, before every call into the program (Kilombo's approach).
 *
 * The host's kilolib:
 *   - kilo_ticks is whatever the caller says (the world: simulated time);
 *     delay() returns at once;
 *   - get_ambientlight() reads the light of the region under the robot
 *     (kbt_host_set_light): a constant level per region, or a DLP colour
 *     wheel's pattern, sampled at the robot's own microsecond clock, which
 *     each conversion (208 us) and each kbt_host_wait_us advance;
 *   - set_motors / spinup_motors record the duties (the world turns them
 *     into motion: both motors forward, one motor a turn);
 *   - estimate_distance() returns the distance the world measured, in mm;
 *   - rand_soft() is xorshift32 on a per-robot state (top 8 bits), seeded by
 *     rand_seed(s) mixed with the robot's own seed; rand_hard() is the
 *     robot's own splitmix64 stream.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "kilolib.h"

#if defined(_WIN32)
#define KBT_EXPORT __declspec(dllexport)
#else
#define KBT_EXPORT __attribute__((visibility("default")))
#endif

/* ------------------------------------------------------- kilolib globals */

volatile uint32_t kilo_ticks;
volatile uint16_t kilo_tx_period = 3906;
uint16_t kilo_uid;
uint8_t kilo_turn_left, kilo_turn_right, kilo_straight_left, kilo_straight_right;
message_rx_t kilo_message_rx;
message_tx_t kilo_message_tx;
message_tx_success_t kilo_message_tx_success;

/* The program's side (controller.c with KBT_HOST). */
void *kbt_me;
extern const uint16_t kbt_state_bytes;
int kbt_program_main(void);
struct kbt_probe;
void kbt_probe(struct kbt_probe *out);
void kbt_counts(uint16_t *deliveries, uint16_t *pickups);

#define WHEEL_US 8333u   /* 120 Hz colour wheel */
#define CONVERSION_US 208u
#define LIGHT_BRIGHT 900
#define LIGHT_DARK 40

struct robot {
    void *state;
    uint32_t ticks;
    uint16_t uid;
    uint8_t cal[4]; /* straight left, straight right, turn left, turn right */
    uint8_t duty_l, duty_r;
    uint32_t spinups;
    uint8_t color;
    uint32_t rng;
    uint64_t seed, hard;
    message_rx_t rx;
    message_tx_t tx;
    void (*loop)(void);
    uint8_t region;
    uint32_t clock_us;
    uint16_t wheel_phase_us;
};

static struct robot *robots;
static int n_robots;
static struct robot *cur;
/* light: mode 0 a constant level per region, 1 a DLP pattern class per region */
static int light_mode;
static int16_t light_value[3] = {100, 500, 900};

static uint64_t mix64(uint64_t z)
{
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

static void select_robot(int r)
{
    cur = &robots[r];
    kbt_me = cur->state;
    kilo_ticks = cur->ticks;
    kilo_uid = cur->uid;
    kilo_straight_left = cur->cal[0];
    kilo_straight_right = cur->cal[1];
    kilo_turn_left = cur->cal[2];
    kilo_turn_right = cur->cal[3];
    kilo_message_rx = cur->rx;
    kilo_message_tx = cur->tx;
}

/* ------------------------------------------------------- the kilolib API */

void kilo_init(void) {}

void kilo_start(void (*setup)(void), void (*loop)(void))
{
    cur->rx = kilo_message_rx;
    cur->tx = kilo_message_tx;
    cur->loop = loop;
    setup();
}

void delay(uint16_t ms) { (void)ms; }

void kbt_host_wait_us(uint16_t us) { cur->clock_us += us; }

uint8_t rand_hard(void)
{
    cur->hard = mix64(cur->hard + 0x9E3779B97F4A7C15ull);
    return (uint8_t)(cur->hard >> 56);
}

void rand_seed(uint8_t seed)
{
    uint32_t s = (uint32_t)mix64(cur->seed ^ ((uint64_t)seed << 56) ^ 0x5EEDull);
    cur->rng = s ? s : 1u;
}

uint8_t rand_soft(void)
{
    uint32_t x = cur->rng;
    x ^= x << 13;
    x ^= x >> 17;
    x ^= x << 5;
    cur->rng = x;
    return (uint8_t)(x >> 24);
}

static int dlp_bright(uint8_t cls, uint32_t t)
{
    switch (cls) {
    case 1: /* a primary colour: one pulse of 1.2 ms */
        return t < 1200;
    case 2: /* cyan or yellow: one pulse of 3.5 ms */
        return t < 3500;
    case 3: /* magenta: two pulses of 1.2 ms, 2 ms apart */
        return t < 1200 || (t >= 3200 && t < 4400);
    default: /* black */
        return 0;
    }
}

int16_t get_ambientlight(void)
{
    int16_t v;
    if (light_mode == 0) {
        v = light_value[cur->region];
    } else {
        uint32_t t = (cur->clock_us + cur->wheel_phase_us) % WHEEL_US;
        v = dlp_bright((uint8_t)light_value[cur->region], t) ? LIGHT_BRIGHT : LIGHT_DARK;
    }
    cur->clock_us += CONVERSION_US;
    return v;
}

int16_t get_voltage(void) { return 700; }
int16_t get_temperature(void) { return 300; }

void set_motors(uint8_t left, uint8_t right)
{
    cur->duty_l = left;
    cur->duty_r = right;
}

void spinup_motors(void)
{
    cur->duty_l = 255;
    cur->duty_r = 255;
    cur->spinups++;
}

void set_color(uint8_t color) { cur->color = color; }

uint8_t estimate_distance(const distance_measurement_t *d) { return (uint8_t)d->high_gain; }

/* CRC-16/CCITT (polynomial 0x1021, reflected as avr-libc's _crc_ccitt_update)
 * over the 9 data bytes and the type. */
uint16_t message_crc(const message_t *msg)
{
    const uint8_t *p = (const uint8_t *)msg;
    uint16_t crc = 0xFFFF;
    uint8_t i;
    for (i = 0; i < 10; i++) {
        uint8_t data = p[i];
        data ^= (uint8_t)(crc & 0xFF);
        data ^= (uint8_t)(data << 4);
        crc = (uint16_t)((((uint16_t)data << 8) | (crc >> 8)) ^ (uint8_t)(data >> 4) ^ ((uint16_t)data << 3));
    }
    return crc;
}

/* --------------------------------------------- the host API (ctypes side) */

KBT_EXPORT void kbt_host_free(void)
{
    int r;
    for (r = 0; r < n_robots; r++) {
        free(robots[r].state);
    }
    free(robots);
    robots = 0;
    n_robots = 0;
    cur = 0;
}

/* n robots, not yet booted; their regions 1 (gap) until set. */
KBT_EXPORT int kbt_host_new(int n, uint64_t seed)
{
    int r;
    kbt_host_free();
    robots = calloc((size_t)n, sizeof *robots);
    if (!robots) {
        return 1;
    }
    n_robots = n;
    for (r = 0; r < n; r++) {
        struct robot *b = &robots[r];
        uint64_t h = mix64(seed ^ mix64((uint64_t)r + 1));
        b->state = calloc(1, kbt_state_bytes);
        if (!b->state) {
            return 1;
        }
        b->uid = (uint16_t)r;
        b->cal[0] = b->cal[1] = b->cal[2] = b->cal[3] = 70;
        b->seed = h;
        b->hard = mix64(h ^ 0x4841524Bull);
        b->rng = 1;
        b->region = 1;
        b->wheel_phase_us = (uint16_t)(mix64(h ^ 0x57484545ull) % WHEEL_US);
    }
    return 0;
}

KBT_EXPORT uint16_t kbt_host_state_bytes(void) { return kbt_state_bytes; }

KBT_EXPORT void kbt_host_set_light(int mode, int16_t nest, int16_t gap, int16_t food)
{
    light_mode = mode;
    light_value[0] = nest;
    light_value[1] = gap;
    light_value[2] = food;
}

KBT_EXPORT void kbt_host_set_region(int r, int region) { robots[r].region = (uint8_t)region; }

KBT_EXPORT void kbt_host_set_wheel_phase(int r, uint16_t us) { robots[r].wheel_phase_us = (uint16_t)(us % WHEEL_US); }

/* Run the program's main (kilo_init, callbacks, kilo_start: setup) for robot r. */
KBT_EXPORT void kbt_host_boot(int r, uint32_t ticks)
{
    robots[r].ticks = ticks;
    select_robot(r);
    kbt_program_main();
}

KBT_EXPORT void kbt_host_loop(int r, uint32_t ticks)
{
    robots[r].ticks = ticks;
    select_robot(r);
    cur->loop();
}

/* The message robot r would send now (12 bytes: data, type, crc); 0 if none. */
KBT_EXPORT int kbt_host_tx(int r, uint8_t *out)
{
    message_t *m;
    select_robot(r);
    m = cur->tx ? cur->tx() : 0;
    if (!m) {
        return 0;
    }
    if (m->crc != message_crc(m)) {
        return -1;
    }
    memcpy(out, m->data, 9);
    out[9] = m->type;
    out[10] = (uint8_t)m->crc;
    out[11] = (uint8_t)(m->crc >> 8);
    return 1;
}

static void deliver(int r, const message_t *m, uint8_t mm)
{
    message_t copy = *m;
    distance_measurement_t dm;
    dm.low_gain = -1;
    dm.high_gain = mm;
    select_robot(r);
    if (cur->rx) {
        cur->rx(&copy, &dm);
    }
}

/* Robot r receives the 9 payload bytes with type, measured at mm millimetres. */
KBT_EXPORT void kbt_host_rx(int r, const uint8_t *data, uint8_t type, uint8_t mm)
{
    message_t m;
    memcpy(m.data, data, 9);
    m.type = type;
    m.crc = message_crc(&m);
    deliver(r, &m, mm);
}

KBT_EXPORT void kbt_host_probe(int r, void *out)
{
    select_robot(r);
    kbt_probe((struct kbt_probe *)out);
}

/* duty left, duty right, spin-ups so far, LED colour */
KBT_EXPORT void kbt_host_motors(int r, uint32_t *out)
{
    out[0] = robots[r].duty_l;
    out[1] = robots[r].duty_r;
    out[2] = robots[r].spinups;
    out[3] = robots[r].color;
}

KBT_EXPORT uint32_t kbt_host_rand_state(int r) { return robots[r].rng; }

KBT_EXPORT void kbt_host_counts(uint16_t *deliveries, uint16_t *pickups)
{
    int r;
    for (r = 0; r < n_robots; r++) {
        select_robot(r);
        kbt_counts(&deliveries[r], &pickups[r]);
    }
}

/* ------------------------------------------------------- the world loop */

/* World parameters (kbt/firmware/sim.py fills them, in this order). */
enum {
    W_NEST2, W_FOOD2, W_RANGE2, W_RECEPT, W_DT, W_MSG_STEPS, W_FWD, W_TURN, W_TURN_FWD, W_OFFSET,
    W_SIG_V, W_SIG_W, W_DAMP, W_DAMP_I, W_N_LOCAL, W_TICKS_PER_STEP, W_N_STEPS, W_LAYOUT, W_N
};
static double W[W_N];

/* Two layouts of the bodies' state, 6 doubles a robot (W_LAYOUT):
 *   0: pymunk.batch records (kbt/sim/_kernels.py): angle, x, y, vx, vy, w; the output is
 *      the drive itself, force x, y and torque (kbt sim's pymunk engine);
 *   1: kbt's engine (kbt.sim.native.Arena): x, y, angle, vx, vy, w; the output is the goal
 *      velocities vx, vy, w, which the arena turns into the same force and torque. */
#define POS_STRIDE 6
#define DRIVE_STRIDE 3
static int pos_a = 0, pos_x = 1, pos_y = 2;

KBT_EXPORT void kbt_world_config(const double *params)
{
    memcpy(W, params, sizeof W);
    if (W[W_LAYOUT] == 1.0) {
        pos_x = 0;
        pos_y = 1;
        pos_a = 2;
    } else {
        pos_a = 0;
        pos_x = 1;
        pos_y = 2;
    }
}

static uint8_t region_at(double x, double y)
{
    double r2 = x * x + y * y;
    return r2 < W[W_NEST2] ? 0 : r2 > W[W_FOOD2] ? 2 : 1;
}

/* The robot's kilo_ticks at the start of its m-th physics step after its start. */
static uint32_t ticks_at(int64_t m) { return (uint32_t)ceil((double)m * W[W_TICKS_PER_STEP] - 1e-9); }

static uint8_t motor_code(const struct robot *b)
{
    return (uint8_t)((b->duty_l ? 1 : 0) | (b->duty_r ? 2 : 0)); /* 1 left, 2 right, 3 forward */
}

/* Boot every robot (setup at kilo_ticks 0), reading the region under it. */
KBT_EXPORT void kbt_world_boot(const double *pos, const double *cx)
{
    int r;
    for (r = 0; r < n_robots; r++) {
        robots[r].region = region_at(pos[r * POS_STRIDE + pos_x] - cx[r], pos[r * POS_STRIDE + pos_y]);
        kbt_host_boot(r, 0);
    }
}

/* One physics step: every started robot's loop at each kilo_tick of the step
 * (the region under it at the step's pose), then the messages of the robots
 * whose message period starts now (after their loops, as in kbt's model:
 * a message sent this step is consumed at the receiver's next control
 * step), then every robot's drive (a force and a torque toward the goal
 * velocities of its motors, noise and bias included, as kbt sim drives
 * bodies).  Reception draws hash (key, step, sender, receiver) as kbt sim's
 * kernels do. */
KBT_EXPORT void kbt_world_step(int64_t step, const double *pos, const double *cx, const int64_t *phase,
                               const double *bias_v, const double *bias_w, const float *noise,
                               const uint64_t *keys, double *drive)
{
    int n_local = (int)W[W_N_LOCAL];
    int64_t msg_steps = (int64_t)W[W_MSG_STEPS];
    int64_t n_steps = (int64_t)W[W_N_STEPS];
    double dt = W[W_DT];
    int r, t;
    for (r = 0; r < n_robots; r++) {
        int64_t m = step - phase[r];
        uint32_t k, k0, k1;
        if (m < 0) {
            continue;
        }
        robots[r].region = region_at(pos[r * POS_STRIDE + pos_x] - cx[r], pos[r * POS_STRIDE + pos_y]);
        k0 = ticks_at(m);
        k1 = ticks_at(m + 1);
        for (k = k0; k < k1; k++) {
            kbt_host_loop(r, k);
        }
    }
    for (r = 0; r < n_robots; r++) {
        int64_t m = step - phase[r];
        int arena = r / n_local, me = r % n_local, other;
        message_t *msg;
        uint64_t h0;
        double x, y;
        if (m < 0 || m % msg_steps != 0) {
            continue;
        }
        select_robot(r);
        msg = cur->tx ? cur->tx() : 0;
        if (!msg || msg->crc != message_crc(msg)) {
            continue;
        }
        h0 = mix64(mix64(mix64(keys[r] ^ (1ull * 0x9E3779B97F4A7C15ull)) ^ (uint64_t)step) ^ ((uint64_t)me << 32));
        x = pos[r * POS_STRIDE + pos_x];
        y = pos[r * POS_STRIDE + pos_y];
        for (other = 0; other < n_local; other++) {
            double dx, dy, d2, u, mm;
            if (other == me) {
                continue;
            }
            t = arena * n_local + other;
            dx = pos[t * POS_STRIDE + pos_x] - x;
            dy = pos[t * POS_STRIDE + pos_y] - y;
            d2 = dx * dx + dy * dy;
            if (d2 > W[W_RANGE2]) {
                continue;
            }
            u = (double)(mix64(h0 + (uint64_t)(other + 1) * 0x9E3779B97F4A7C15ull) >> 11) * (1.0 / 9007199254740992.0);
            if (!(u < W[W_RECEPT])) {
                continue;
            }
            mm = floor(sqrt(d2) * 1000.0 + 0.5);
            deliver(t, msg, (uint8_t)(mm > 255.0 ? 255.0 : mm));
        }
    }
    for (r = 0; r < n_robots; r++) {
        const double *p = pos + r * POS_STRIDE;
        double *out = drive + r * DRIVE_STRIDE;
        int arena = r / n_local, local = r % n_local;
        uint8_t code = motor_code(&robots[r]);
        double v = 0.0, w = 0.0, a, c, s, side, vx, vy;
        if (code != 0) {
            const float *z = noise + (((int64_t)arena * n_steps + step) * n_local + local) * 2;
            v = (code == 3 ? W[W_FWD] : W[W_TURN_FWD]) + W[W_SIG_V] * z[0] + bias_v[r];
            w = (code == 1 ? W[W_TURN] : code == 2 ? -W[W_TURN] : 0.0) + W[W_SIG_W] * z[1] + bias_w[r];
        }
        a = p[pos_a] + p[5] * dt; /* the heading when the drive acts */
        c = cos(a);
        s = sin(a);
        side = W[W_OFFSET] * w;
        vx = v * c - side * s;
        vy = v * s + side * c;
        if (W[W_LAYOUT] == 1.0) {
            out[0] = vx;
            out[1] = vy;
            out[2] = w;
        } else {
            out[0] = (vx - p[3]) * W[W_DAMP];
            out[1] = (vy - p[4]) * W[W_DAMP];
            out[2] = (w - p[5]) * W[W_DAMP_I];
        }
    }
}
