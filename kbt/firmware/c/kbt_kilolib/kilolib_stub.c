/* A stand-in for kilolib's library on the ATmega328P, written by kbt: every
 * function of kbt's kilolib.h with a body that does (almost) nothing, so that
 * the program links and avr-size can report its own flash and RAM without a
 * copy of kilolib (`make check`).  Not a working kilolib: a robot needs the
 * real one (`make KILOLIB=/path/to/kilolib`).  Its figures therefore leave
 * out kilolib's own code and variables. */
#include <stdint.h>
#include <util/crc16.h>

#include "kilolib.h"

volatile uint32_t kilo_ticks;
volatile uint16_t kilo_tx_period = 3906;
uint16_t kilo_uid;
uint8_t kilo_turn_left, kilo_turn_right, kilo_straight_left, kilo_straight_right;
message_rx_t kilo_message_rx;
message_tx_t kilo_message_tx;
message_tx_success_t kilo_message_tx_success;

static volatile uint8_t sink;
static volatile int16_t source;

void kilo_init(void) {}

void kilo_start(void (*setup)(void), void (*loop)(void))
{
    message_t m;
    distance_measurement_t d;
    setup();
    for (;;) {
        loop();
        if (kilo_message_tx) {
            message_t *out = kilo_message_tx();
            sink = out ? out->data[0] : 0;
        }
        if (kilo_message_rx) {
            m.type = (uint8_t)source;
            d.low_gain = source;
            d.high_gain = source;
            kilo_message_rx(&m, &d);
        }
    }
}

void delay(uint16_t ms) { sink = (uint8_t)ms; }
uint8_t rand_hard(void) { return (uint8_t)source; }
uint8_t rand_soft(void) { return (uint8_t)source; }
void rand_seed(uint8_t seed) { sink = seed; }
int16_t get_ambientlight(void) { return source; }
int16_t get_voltage(void) { return source; }
int16_t get_temperature(void) { return source; }
void set_motors(uint8_t left, uint8_t right) { sink = left; sink = right; }
void spinup_motors(void) { sink = 255; }
void set_color(uint8_t color) { sink = color; }
uint8_t estimate_distance(const distance_measurement_t *d) { return (uint8_t)d->high_gain; }

uint16_t message_crc(const message_t *msg)
{
    const uint8_t *p = (const uint8_t *)msg;
    uint16_t crc = 0xFFFF;
    uint8_t i;
    for (i = 0; i < 10; i++) {
        crc = _crc_ccitt_update(crc, p[i]);
    }
    return crc;
}
