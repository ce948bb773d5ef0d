/* kbt behaviour-tree runtime for the kilobot (ATmega328P) and any C99 host.
 *
 * A tree is the uint8_t array that `kbt compile` writes: the nodes in
 * pre-order, each a type byte, a status byte and its payload (child references
 * as 16-bit little-endian byte offsets into the array, constants as 32-bit
 * little-endian IEEE-754 floats, blackboard entries as 1-byte indices).  The
 * array is ticked in place: each node keeps its memory (seqm/selm resume
 * index, probm running child, repeat counter) in its own payload bytes, so
 * the tree needs no RAM beyond its array and sizeof(array) is kbt size's
 * tr_size.  No malloc, no recursion state outside the C stack.
 *
 * Use (once per control step, 2 Hz on the kilobot):
 *
 *     #include "bt.h"
 *     #include "bt_tree.h"            // from `kbt compile tree.bt`
 *     static float bb[BT_ENTRIES];    // the blackboard, zero at start
 *     static float draw(uint16_t node) { return rand_soft() / 256.0f; }
 *
 *     setup:  if (bt_init(bt_tree, sizeof bt_tree) != 0) { ...bad image... }
 *     loop:   bb[BT_DETECTED_FOOD] = ...; ...   // sensors, entries 3..9
 *             bt_tick(bt_tree, bb, draw);
 *             switch ((uint8_t)bb[BT_MOTORS]) { ... }
 *
 * bt_tick is not reentrant (it keeps the tree, blackboard and draw hook in
 * file-scope variables so that each level of recursion costs as little stack
 * as possible); tick one tree at a time.
 */
#ifndef KBT_BT_H
#define KBT_BT_H

#include <stdint.h>

#define BT_FORMAT 1 /* version of the memory image layout */

/* Node status (kbt.nodes.Status); BT_IDLE is the status byte of a node not
 * ticked since bt_init. */
#define BT_SUCCESS 0
#define BT_FAILURE 1
#define BT_RUNNING 2
#define BT_IDLE 3

/* The blackboard (REFERENCE section 2): bb[BT_MOTORS] is zeroed by every
 * bt_tick; moves write 1 left, 2 right, 3 forward. */
#define BT_ENTRIES 10
#define BT_MOTORS 0
#define BT_SCRATCHPAD 1
#define BT_SEND_SIGNAL 2
#define BT_RECEIVED_SIGNAL 3
#define BT_DETECTED_FOOD 4
#define BT_CARRYING_FOOD 5
#define BT_DENSITY 6
#define BT_DELTA_DENSITY 7
#define BT_DELTA_DIST_FOOD 8
#define BT_DELTA_DIST_NEST 9

/* Type bytes (kbt.nodes.SPECS).  Composites carry their child count N
 * (2..63) in the low 6 bits. */
#define BT_KIND_MASK 0xC0
#define BT_ARITY_MASK 0x3F
#define BT_SEQM 0x40     /* | N: status, index, N child refs            */
#define BT_SELM 0x80     /* | N: status, index, N child refs            */
#define BT_PROBM 0xC0    /* | N: status, running, N-1 floats, N refs    */
#define BT_REPEAT 0x01   /* status, count, counter, child ref           */
#define BT_SUCCESSD 0x02 /* status, child ref                           */
#define BT_FAILURED 0x03 /* status, child ref                           */
#define BT_SUCCESSL 0x04 /* status                                      */
#define BT_FAILUREL 0x05 /* status                                      */
#define BT_MF 0x06       /* status                                      */
#define BT_ML 0x07       /* status                                      */
#define BT_MR 0x08       /* status                                      */
#define BT_SET 0x09      /* status, entry, float                        */
/* Comparisons: BT_IFLT or BT_IFGE plus the operand layout bits; the
 * operands follow the status byte, left first: an entry byte, or a float
 * where the layout bit says constant. */
#define BT_IFLT 0x10         /* ifltvar; | BT_RIGHT_CONST: ifltcon      */
#define BT_IFGE 0x14         /* ifgevar; | BT_RIGHT_CONST: ifgecon      */
#define BT_RIGHT_CONST 0x01
#define BT_LEFT_CONST 0x02

/* The memory byte of a probm that is not running a child. */
#define BT_NO_CHILD 0xFF

/* The random draw of a probm making a fresh choice: r in [0, 1).
 * `node` is the probm's byte offset in the array (kbt compile lists the
 * offsets of the probm nodes in the header it writes). */
typedef float (*bt_draw_fn)(uint16_t node);

/* Check that `tree` (size bytes) is a well-formed image of this format and
 * reset every node's memory.  Returns 0 if so, else 1 + the byte offset of
 * the first bad node (nothing may be ticked then).  Call it once before the
 * first bt_tick, and again to restart the tree from scratch. */
uint16_t bt_init(uint8_t *tree, uint16_t size);

/* One control step: zero bb[BT_MOTORS], tick the root, return its status.
 * `tree` must have passed bt_init.  `bb` has BT_ENTRIES floats. */
uint8_t bt_tick(uint8_t *tree, float *bb, bt_draw_fn draw);

/* Bytes of the node at `node`, from its type byte alone; 0 for a type byte
 * this runtime does not know. */
uint16_t bt_node_size(const uint8_t *node);

#endif
