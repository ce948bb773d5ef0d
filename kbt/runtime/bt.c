/* kbt behaviour-tree runtime: the semantics of kbt's reference interpreter
 * (kbt/interp.py, REFERENCE section 1) over a float blackboard, ticking the
 * memory image of bt.h in place.  C99, no malloc.
 *
 * Numbers: every value is a 32-bit float; comparisons compare stored floats
 * exactly, and the only arithmetic is probm's running sum, which must be
 * rounded to single precision after every addition, as kbt.interp.choose
 * does.  Where the compiler may keep floats in wider registers (x87:
 * FLT_EVAL_METHOD != 0, and gcc -std=gnu99 does not round on assignment),
 * the sum lives in a volatile float, which forces the rounding; on the AVR
 * and with SSE nothing changes.  Do not build with -ffast-math.
 *
 * Stack: tick_node is the only recursive function, and it keeps as few
 * values alive across its recursive call as possible; the leaf work (moves,
 * comparisons, set) and probm's draw are in separate functions so that their
 * registers are paid for once, at the deepest level, not at every level;
 * off the AVR a leaf child is ticked from its parent's tick_node (tick_child,
 * inlined), so a leaf costs no tick_node frame of its own (on the AVR that
 * would cost each level two bytes more of stack).
 */
#include "bt.h"

#include <float.h>
#include <string.h>

#if defined(__FAST_MATH__)
#error "bt.c needs IEEE single-precision comparisons: do not build it with -ffast-math"
#endif

/* The image stores IEEE-754 binary32 constants. */
typedef char bt_float_is_32_bits[(sizeof(float) == 4 && FLT_MANT_DIG == 24) ? 1 : -1];

#if defined(FLT_EVAL_METHOD) && FLT_EVAL_METHOD == 0
typedef float bt_sum_t;
#else
typedef volatile float bt_sum_t; /* a store and a load round to single precision */
#endif

#if defined(__GNUC__)
#define BT_NOINLINE __attribute__((noinline))
#define BT_INLINE static inline __attribute__((always_inline))
#else
#define BT_NOINLINE
#define BT_INLINE static
#endif

/* The tick in progress (see bt.h: one tree at a time). */
static uint8_t *bt_base;
static float *bt_bb;
static bt_draw_fn bt_draw;

static uint16_t rd16(const uint8_t *p)
{
    return (uint16_t)(p[0] | ((uint16_t)p[1] << 8));
}

static float rdf(const uint8_t *p)
{
    uint32_t u = (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
    float f;
    memcpy(&f, &u, sizeof f);
    return f;
}

/* probm's choice (kbt.interp.choose): the first child whose cumulative sum
 * of probabilities exceeds the draw, summed in single precision; the last
 * child takes the remainder. */
static BT_NOINLINE uint8_t choose(uint16_t off, uint8_t n)
{
    const uint8_t *p = bt_base + off + 3;
    bt_sum_t r = bt_draw(off);
    bt_sum_t acc = 0.0f;
    uint8_t i;
    for (i = 0; i + 1 < n; i++) {
        acc = acc + rdf(p + 4 * i);
        if (acc > r) {
            return i;
        }
    }
    return (uint8_t)(n - 1);
}

/* Moves, comparisons and set: the nodes without children. */
static BT_NOINLINE uint8_t tick_leaf(const uint8_t *n, uint8_t type)
{
    float x, y;
    const uint8_t *p;
    switch (type) {
    case BT_SUCCESSL:
        return BT_SUCCESS;
    case BT_FAILUREL:
        return BT_FAILURE;
    case BT_MF:
    case BT_ML:
    case BT_MR:
        if (bt_bb[BT_MOTORS] != 0.0f) {
            return BT_RUNNING; /* a move already ran this tick */
        }
        bt_bb[BT_MOTORS] = type == BT_MF ? 3.0f : type == BT_ML ? 1.0f : 2.0f;
        return BT_SUCCESS;
    case BT_SET:
        bt_bb[n[2]] = rdf(n + 3);
        return BT_SUCCESS;
    default: /* comparisons: bt_init let no other type through */
        p = n + 2;
        if (type & BT_LEFT_CONST) {
            x = rdf(p);
            p += 4;
        } else {
            x = bt_bb[*p++];
        }
        y = (type & BT_RIGHT_CONST) ? rdf(p) : bt_bb[*p];
        if ((type & 0xFC) == BT_IFGE) {
            return x >= y ? BT_SUCCESS : BT_FAILURE;
        }
        return x < y ? BT_SUCCESS : BT_FAILURE;
    }
}

static uint8_t tick_node(uint16_t off);

#if defined(__AVR__)
/* The kilobot: every child by tick_node (the leaf test below would cost each level of recursion
 * two bytes more of its stack). */
#define tick_child tick_node
#else
/* A child: a leaf's tick straight from its parent's (a leaf needs none of tick_node's saved
 * registers), any other node's by tick_node. */
BT_INLINE uint8_t tick_child(uint16_t off)
{
    uint8_t *n = bt_base + off;
    uint8_t type = n[0];
    uint8_t s;
    if (type > BT_FAILURED && !(type & BT_KIND_MASK)) {
        s = tick_leaf(n, type);
        n[1] = s;
        return s;
    }
    return tick_node(off);
}
#endif

static uint8_t tick_node(uint16_t off)
{
    uint8_t *n = bt_base + off;
    uint8_t type = n[0];
    uint8_t s, j;

    if (type & BT_KIND_MASK) {
        uint8_t count = type & BT_ARITY_MASK;
        j = n[2];
        if ((type & BT_KIND_MASK) == BT_PROBM) {
            if (j == BT_NO_CHILD) {
                j = choose(off, count);
            }
            s = tick_child(rd16(n + 3 + 4 * (count - 1) + 2 * j));
            n[2] = s == BT_RUNNING ? j : BT_NO_CHILD;
        } else {
            /* seqm stops at a FAILURE, selm at a SUCCESS; with every child
             * done the other status is returned.  Either way the next tick
             * starts again at child 0; a RUNNING child is resumed. */
            uint8_t stop = (type & BT_KIND_MASK) == BT_SEQM ? BT_FAILURE : BT_SUCCESS;
            for (;;) {
                if (j >= count) {
                    s = (uint8_t)(stop ^ 1);
                    j = 0;
                    break;
                }
                s = tick_child(rd16(n + 3 + 2 * j));
                if (s == BT_RUNNING) {
                    break;
                }
                if (s == stop) {
                    j = 0;
                    break;
                }
                j++;
            }
            n[2] = j;
        }
    } else if (type == BT_REPEAT) {
        if (n[3] == 0) {
            n[3] = n[2]; /* a fresh repeat: I successes to go */
        }
        s = tick_child(rd16(n + 4));
        if (s == BT_FAILURE) {
            n[3] = 0;
        } else if (s == BT_SUCCESS && --n[3] != 0) {
            s = BT_RUNNING;
        }
    } else if (type <= BT_FAILURED) {
        s = tick_child(rd16(n + 2));
        if (s != BT_RUNNING) {
            s = type == BT_SUCCESSD ? BT_SUCCESS : BT_FAILURE;
        }
    } else {
        s = tick_leaf(n, type);
    }
    n[1] = s;
    return s;
}

uint8_t bt_tick(uint8_t *tree, float *bb, bt_draw_fn draw)
{
    bt_base = tree;
    bt_bb = bb;
    bt_draw = draw;
    bb[BT_MOTORS] = 0.0f;
    return tick_node(0);
}

uint16_t bt_node_size(const uint8_t *node)
{
    uint8_t t = node[0];
    uint8_t k = t & BT_ARITY_MASK;
    switch (t & BT_KIND_MASK) {
    case BT_SEQM:
    case BT_SELM:
        return k >= 2 ? (uint16_t)(3 + 2 * k) : 0;
    case BT_PROBM:
        return k >= 2 ? (uint16_t)(3 + 4 * (k - 1) + 2 * k) : 0;
    default:
        break;
    }
    if (t == BT_REPEAT) {
        return 6;
    }
    if (t == BT_SUCCESSD || t == BT_FAILURED) {
        return 4;
    }
    if (t >= BT_SUCCESSL && t <= BT_MR) {
        return 2;
    }
    if (t == BT_SET) {
        return 7;
    }
    if (t >= BT_IFLT && t <= (BT_IFGE | BT_LEFT_CONST | BT_RIGHT_CONST)) {
        return (uint16_t)(2 + ((t & BT_LEFT_CONST) ? 4 : 1) + ((t & BT_RIGHT_CONST) ? 4 : 1));
    }
    return 0;
}

/* Children of a node of known type, and the offset of its first child
 * reference within the node. */
static uint8_t n_children(const uint8_t *n)
{
    if (n[0] & BT_KIND_MASK) {
        return n[0] & BT_ARITY_MASK;
    }
    return n[0] <= BT_FAILURED ? 1 : 0;
}

static uint16_t first_ref(const uint8_t *n)
{
    uint8_t t = n[0];
    if ((t & BT_KIND_MASK) == BT_PROBM) {
        return (uint16_t)(3 + 4 * ((t & BT_ARITY_MASK) - 1));
    }
    if (t & BT_KIND_MASK) {
        return 3;
    }
    return t == BT_REPEAT ? 4 : 2;
}

/* Where the subtree at `off` ends, following the pre-order tiling; 0 if it
 * runs past the array.  Iterative: validation must not need more stack
 * than ticking. */
static uint16_t subtree_end(const uint8_t *tree, uint16_t size, uint16_t off)
{
    uint16_t pending = 1;
    while (pending) {
        if (off >= size) {
            return 0;
        }
        pending = (uint16_t)(pending - 1 + n_children(tree + off));
        off = (uint16_t)(off + bt_node_size(tree + off));
    }
    return off;
}

uint16_t bt_init(uint8_t *tree, uint16_t size)
{
    uint16_t off, len, ref, k;
    uint8_t *n;

    if (size == 0) {
        return 1;
    }
    /* Pass 1: the nodes tile the array; fields in range; memory reset. */
    for (off = 0; off < size; off = (uint16_t)(off + len)) {
        n = tree + off;
        len = bt_node_size(n);
        if (len == 0 || len > size - off) {
            return (uint16_t)(off + 1);
        }
        n[1] = BT_IDLE;
        if ((n[0] & BT_KIND_MASK) == BT_PROBM) {
            n[2] = BT_NO_CHILD;
        } else if (n[0] & BT_KIND_MASK) {
            n[2] = 0;
        } else if (n[0] == BT_REPEAT) {
            if (n[2] == 0) {
                return (uint16_t)(off + 1);
            }
            n[3] = 0;
        } else if (n[0] == BT_SET) {
            if (n[2] != BT_SCRATCHPAD && n[2] != BT_SEND_SIGNAL) {
                return (uint16_t)(off + 1);
            }
        } else if (n[0] >= BT_IFLT) {
            if ((!(n[0] & BT_LEFT_CONST) && n[2] >= BT_ENTRIES) ||
                (!(n[0] & BT_RIGHT_CONST) && n[len - 1] >= BT_ENTRIES)) {
                return (uint16_t)(off + 1);
            }
        }
    }
    /* Pass 2: one tree in pre-order, each child reference pointing exactly
     * where that child's subtree starts (no sharing, no cycles, no gaps). */
    if (subtree_end(tree, size, 0) != size) {
        return 1;
    }
    for (off = 0; off < size; off = (uint16_t)(off + len)) {
        n = tree + off;
        len = bt_node_size(n);
        ref = (uint16_t)(off + len);
        for (k = 0; k < n_children(n); k++) {
            if (ref == 0 || rd16(n + first_ref(n) + 2 * k) != ref) {
                return (uint16_t)(off + 1);
            }
            ref = subtree_end(tree, size, ref);
        }
    }
    return 0;
}
