/* kbt's own declarations of the kilolib API (the kilobot's C library).
 *
 * Written by kbt from kilolib's documented interface (names, types and
 * meanings only), so that the controller kbt generates can be compiled and
 * sized for the ATmega328P without a copy of kilolib, and built for the host
 * against kbt's host implementation (kilolib_host.c) for `kbt sim
 * --controller firmware`.  To build the program for real robots, compile
 * against kilolib's own kilolib.h and link its build/kilolib.a
 * (`make KILOLIB=/path/to/kilolib`).
 */
#ifndef KILOLIB_H
#define KILOLIB_H

#include <stdint.h>

/* message.h */
typedef struct {
    uint8_t data[9];
    uint8_t type;
    uint16_t crc;
} message_t;

#define NORMAL 0 /* user message types are 0..127 */

typedef struct {
    int16_t low_gain;
    int16_t high_gain;
} distance_measurement_t;

typedef void (*message_rx_t)(message_t *, distance_measurement_t *);
typedef message_t *(*message_tx_t)(void);
typedef void (*message_tx_success_t)(void);

uint16_t message_crc(const message_t *msg);

/* kilolib.h */
#define RGB(r, g, b) (uint8_t)(((r) & 3) | (((g) & 3) << 2) | (((b) & 3) << 4))
#define TICKS_PER_SEC 31

extern volatile uint32_t kilo_ticks;
extern volatile uint16_t kilo_tx_period;
extern uint16_t kilo_uid;
extern uint8_t kilo_turn_left;
extern uint8_t kilo_turn_right;
extern uint8_t kilo_straight_left;
extern uint8_t kilo_straight_right;
extern message_rx_t kilo_message_rx;
extern message_tx_t kilo_message_tx;
extern message_tx_success_t kilo_message_tx_success;

void kilo_init(void);
void kilo_start(void (*setup)(void), void (*loop)(void));
void delay(uint16_t ms);
uint8_t rand_hard(void);
uint8_t rand_soft(void);
void rand_seed(uint8_t seed);
int16_t get_ambientlight(void);
int16_t get_voltage(void);
int16_t get_temperature(void);
void set_motors(uint8_t left, uint8_t right);
void spinup_motors(void);
void set_color(uint8_t color);
uint8_t estimate_distance(const distance_measurement_t *d);

#endif
