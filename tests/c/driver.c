/* Differential-test driver for the kbt C runtime (tests/test_runtime.py).
 *
 * Reads cases from stdin, ticks each with bt_tick, prints what happened, so
 * that the Python side can compare it with kbt.interp tick by tick.  All
 * floats travel as 8-hex-digit IEEE-754 bit patterns, so nothing is lost in
 * decimal conversion.  Input, whitespace separated:
 *
 *   ncases
 *   per case:  size hex-image     (size 0 and image "-": the array of the
 *                                  header given as -DBT_TREE_HEADER)
 *              nprobm (offset key)*nprobm      draw key of each probm
 *              ticks nkeys
 *              per tick: 7 input words (entries 3..9), nkeys draw words
 *
 * Output per case:
 *   I init-result hex-image        (after bt_init)
 *   per tick: status bb0 bb1 bb2 ndraws offset*ndraws
 *   S hex-image                    (after the last tick)
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bt.h"

#ifdef BT_TREE_HEADER
#include BT_TREE_HEADER
#endif

/* On the host each image gets a buffer of exactly its size, so that a
 * sanitizer build (-fsanitize=address) catches any read past its end. */
#ifdef __AVR__
#define MAX_IMAGE 1100
#define MAX_PROBM 32
static uint8_t image[MAX_IMAGE];
#else
#define MAX_IMAGE 65535
#define MAX_PROBM 4096
#endif

static uint16_t probm_off[MAX_PROBM];
static uint16_t probm_key[MAX_PROBM];
static float draws[MAX_PROBM];
static uint16_t n_probm;
static uint16_t drawn[MAX_PROBM];
static uint16_t n_drawn;

static void fail(const char *why)
{
    fprintf(stderr, "driver: %s\n", why);
    exit(2);
}

static unsigned long read_word(int hex)
{
    unsigned long v;
    if (scanf(hex ? "%lx" : "%lu", &v) != 1) {
        fail("malformed input");
    }
    return v;
}

static float bits_to_float(unsigned long bits)
{
    uint32_t u = (uint32_t)bits;
    float f;
    memcpy(&f, &u, sizeof f);
    return f;
}

static unsigned long float_bits(float f)
{
    uint32_t u;
    memcpy(&u, &f, sizeof u);
    return (unsigned long)u;
}

static float draw(uint16_t node)
{
    uint16_t i;
    if (n_drawn < MAX_PROBM) {
        drawn[n_drawn++] = node;
    }
    for (i = 0; i < n_probm; i++) {
        if (probm_off[i] == node) {
            return draws[probm_key[i]];
        }
    }
    fail("draw for an offset that is no probm");
    return 0.0f;
}

static void print_image(const uint8_t *tree, uint16_t size)
{
    uint16_t i;
    for (i = 0; i < size; i++) {
        printf("%02x", tree[i]);
    }
    printf("\n");
}

int main(void)
{
    unsigned long cases = read_word(0), c, t, ticks, nkeys, i;
    float bb[BT_ENTRIES];
    for (c = 0; c < cases; c++) {
        uint8_t *tree = NULL;
        unsigned long want = read_word(0);
        uint16_t size = (uint16_t)want;
        if (want == 0) {
#ifdef BT_TREE_HEADER
            tree = BT_TREE_NAME;
            size = (uint16_t)sizeof BT_TREE_NAME;
#else
            fail("no compiled-in tree");
#endif
            if (scanf(" -") != 0) {
                fail("malformed input");
            }
        } else {
            if (want > MAX_IMAGE) {
                fail("image too large");
            }
#ifdef __AVR__
            tree = image;
#else
            tree = malloc(size);
            if (tree == NULL) {
                fail("out of memory");
            }
#endif
            for (i = 0; i < size; i++) {
                unsigned int byte;
                if (scanf("%2x", &byte) != 1) {
                    fail("malformed image");
                }
                tree[i] = (uint8_t)byte;
            }
        }
        n_probm = (uint16_t)read_word(0);
        if (n_probm > MAX_PROBM) {
            fail("too many probm nodes");
        }
        for (i = 0; i < n_probm; i++) {
            probm_off[i] = (uint16_t)read_word(0);
            probm_key[i] = (uint16_t)read_word(0);
        }
        ticks = read_word(0);
        nkeys = read_word(0);
        if (nkeys > MAX_PROBM) {
            fail("too many draw keys");
        }
        for (i = 0; i < n_probm; i++) {
            if (probm_key[i] >= nkeys) {
                fail("probm key out of range");
            }
        }
        printf("I %u ", (unsigned)bt_init(tree, size));
        print_image(tree, size);
        for (i = 0; i < BT_ENTRIES; i++) {
            bb[i] = 0.0f;
        }
        for (t = 0; t < ticks; t++) {
            uint8_t status;
            for (i = 3; i < BT_ENTRIES; i++) {
                bb[i] = bits_to_float(read_word(1));
            }
            for (i = 0; i < nkeys; i++) {
                draws[i] = bits_to_float(read_word(1));
            }
            n_drawn = 0;
            status = bt_tick(tree, bb, draw);
            printf("%u %08lx %08lx %08lx %u", (unsigned)status, float_bits(bb[0]), float_bits(bb[1]),
                   float_bits(bb[2]), (unsigned)n_drawn);
            for (i = 0; i < n_drawn; i++) {
                printf(" %u", (unsigned)drawn[i]);
            }
            printf("\n");
        }
        printf("S ");
        print_image(tree, size);
#ifndef __AVR__
        if (want != 0) {
            free(tree);
        }
#endif
    }
    return 0;
}
