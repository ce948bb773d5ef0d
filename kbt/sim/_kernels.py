"""The simulator's per-step numba kernels: sensing, blackboards, messages, motion.

Everything a physics step needs besides pymunk and the tree runs in two
kernel calls, `before_tick` and `after_tick`, over every robot of every arena
of a batch.  At 250 robots a step must cost tens of microseconds besides
physics (benchmarks/sim_speed.py); numpy's per-call overhead alone would be
several times that, hence numba.

Kept in its own module so numba's on-disk cache (keyed by this file) is
reused across runs.  State lives in a few arrays, columns named below; see
`kbt.sim.engine.Batch` for how they are laid out and initialised.

Randomness that depends on events (message receptions, probm draws) comes
from a counter-based hash of (run key, stream, step, robot, other), so a
run's draws never depend on how many arenas share its batch, on which robots
happen to be in range, or on the order of evaluation.
"""

from __future__ import annotations

import math

import numba
import numpy as np

# ist: int64 state, one row per quantity (ist[I_PHASE, r] is robot r's phase)
I_PHASE, I_MOTOR, I_CARRY, I_HOPS_F, I_HOPS_N, I_SIG = 0, 1, 2, 3, 4, 5
I_SENSE_K, I_SENSE_NEXT, I_SENSE_PTR, I_HIST_PTR, I_TICKS = 6, 7, 8, 9, 10
NI = 11
# fst: float64 state, likewise
F_CX, F_CY, F_BIAS_V, F_BIAS_W, F_DIST_F, F_DIST_N = 0, 1, 2, 3, 4, 5
F_AVG_F, F_AVG_N, F_AVG_D = 6, 7, 8
F_ANGLE, F_COS, F_SIN = 9, 10, 11  # the heading the last drive used, and as a unit vector (`follow_heading`)
NF = 12
# inbox: float64, one row per robot (a reception touches one row): what it heard
# since its last tick.  The best hop-count offers, any message, any signal, then
# per sender the distance it was heard at (-1: not heard).
B_HOPS_F, B_DIST_F, B_HOPS_N, B_DIST_N, B_ANY, B_SIG = 0, 1, 2, 3, 4, 5
B_HEARD = 6
# P: float64 parameters
P_NEST2, P_FOOD2, P_RANGE2, P_RECEPT, P_HOP_LIMIT, P_FAR = 0, 1, 2, 3, 4, 5
P_MSG_STEPS, P_SENSE_RATIO, P_FWD, P_TURN, P_TURN_FWD, P_SIG_V, P_SIG_W = 6, 7, 8, 9, 10, 11, 12
P_N_LOCAL, P_DT, P_RECORD, P_N_KEYS, P_OFFSET, P_DAMP, P_INERTIA = 13, 14, 15, 16, 17, 18, 19
NP = 20
# Region codes, ordered by distance from the centre so a median is meaningful.
NEST, GAP, FOOD = 0, 1, 2
NO_HOPS = float(1 << 40)  # no offer yet
# Hash streams
S_MESSAGE, S_PROBM = 1, 2
# Records of pymunk.batch: pos = ANGLE | POSITION | VELOCITY | ANGULAR_VELOCITY,
# drive = FORCE | TORQUE (kbt.sim.engine checks pymunk's packing).  Headings are
# pymunk's: contacts (friction) turn robots as well as their motors do.
POS_A, POS_X, POS_Y, POS_VX, POS_VY, POS_W, POS_STRIDE = 0, 1, 2, 3, 4, 5, 6
DRIVE_FX, DRIVE_FY, DRIVE_T, DRIVE_STRIDE = 0, 1, 2, 3
# Motor codes (kbt.nodes)
M_OFF, M_LEFT, M_RIGHT, M_FORWARD = 0, 1, 2, 3

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S27, _S30, _S31, _S32 = np.uint64(27), np.uint64(30), np.uint64(31), np.uint64(32)
_S11, _S40 = np.uint64(11), np.uint64(40)


# 1 / (k (k - 1)): the ratios of consecutive Taylor terms of cos (k even) and sin (k odd).
_C2, _C4, _C6, _C8, _C10, _C12 = (1.0 / (k * (k - 1)) for k in (2, 4, 6, 8, 10, 12))
_C3, _C5, _C7, _C9, _C11, _C13 = (1.0 / (k * (k - 1)) for k in (3, 5, 7, 9, 11, 13))


def _jit(f):
    try:
        return numba.njit(cache=True, nogil=True, error_model="numpy")(f)
    except RuntimeError:  # no writable cache directory: compile in memory
        return numba.njit(nogil=True, error_model="numpy")(f)


@_jit
def mix64(z):
    """splitmix64's finaliser: a bijective scramble of 64 bits."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@_jit
def hash_draw(key, stream, a, b, c):
    """64 random bits for event (stream, a, b, c) of the run with `key`."""
    h = mix64(key ^ (np.uint64(stream) * _GOLDEN))
    h = mix64(h ^ np.uint64(a))
    return mix64(h ^ ((np.uint64(b) << _S32) | np.uint64(c)))


@_jit
def uniform64(h):
    """[0, 1) from 53 bits."""
    return np.float64(h >> _S11) * (1.0 / 9007199254740992.0)


@_jit
def uniform32(h):
    """[0, 1) from 24 bits, exact in single precision (never rounds up to 1)."""
    return np.float32(np.float64(h >> _S40) * (1.0 / 16777216.0))


@_jit
def region_of(x, y, nest2, food2):
    r2 = x * x + y * y
    if r2 < nest2:
        return NEST
    if r2 > food2:
        return FOOD
    return GAP


@_jit
def median_region(sense, r):
    """The median of robot r's last samples (codes ordered nest < gap < food)."""
    w = sense.shape[1]
    n_nest = 0
    n_gap = 0
    for j in range(w):
        c = sense[r, j]
        if c == NEST:
            n_nest += 1
        elif c == GAP:
            n_gap += 1
    m = w // 2
    if n_nest > m:
        return NEST
    if n_nest + n_gap > m:
        return GAP
    return FOOD


@_jit
def clear_inbox(inbox, r):
    inbox[r, B_HOPS_F] = NO_HOPS
    inbox[r, B_DIST_F] = np.inf
    inbox[r, B_HOPS_N] = NO_HOPS
    inbox[r, B_DIST_N] = np.inf
    inbox[r, B_ANY] = 0.0
    inbox[r, B_SIG] = 0.0
    for j in range(B_HEARD, inbox.shape[1]):
        inbox[r, j] = -1.0


@_jit
def sense_all(step, pos, ist, fst, sense, P):
    """Take the region samples due at this step (8 Hz on a 10 Hz clock: the latest state)."""
    n = ist.shape[1]
    w = sense.shape[1]
    for r in range(n):
        while ist[I_SENSE_NEXT, r] == step:
            x = pos[r * POS_STRIDE + POS_X] - fst[F_CX, r]
            y = pos[r * POS_STRIDE + POS_Y] - fst[F_CY, r]
            p = ist[I_SENSE_PTR, r]
            sense[r, p] = region_of(x, y, P[P_NEST2], P[P_FOOD2])
            ist[I_SENSE_PTR, r] = (p + 1) % w
            k = ist[I_SENSE_K, r] + 1
            ist[I_SENSE_K, r] = k
            ist[I_SENSE_NEXT, r] = ist[I_PHASE, r] + np.int64(math.floor(k * P[P_SENSE_RATIO] + 1e-9))


@_jit
def gradient(in_region, any_msg, in_hops, in_dist, hop_limit, far):
    """(hops, distance) of one hop-count gradient this tick (REFERENCE section 3)."""
    if in_region:
        return 0, 0.0
    if any_msg and in_hops < hop_limit:
        return np.int64(in_hops) + 1, in_dist
    return hop_limit, far


@_jit
def before_tick(step, group, pos, ist, fst, sense, hist, inbox, bb, draws, keys, counts, P):
    """Sense, then build the blackboards of the robots in `group`, which tick this step."""
    sense_all(step, pos, ist, fst, sense, P)
    n_local = np.int64(P[P_N_LOCAL])
    hop_limit = np.int64(P[P_HOP_LIMIT])
    far = P[P_FAR]
    n_keys = np.int64(P[P_N_KEYS])  # the tree's probm streams (draws has at least one column)
    s_win = hist.shape[2]
    for q in range(group.shape[0]):
        r = group[q]
        region = median_region(sense, r)
        in_food = region == FOOD
        in_nest = region == NEST
        arena = r // n_local
        carry = ist[I_CARRY, r]
        if carry == 0 and in_food:
            carry = 1
            counts[arena, 1] += 1
        elif carry == 1 and in_nest:
            carry = 0
            counts[arena, 0] += 1
        ist[I_CARRY, r] = carry
        any_msg = inbox[r, B_ANY] != 0.0
        hf, df = gradient(in_food, any_msg, inbox[r, B_HOPS_F], inbox[r, B_DIST_F], hop_limit, far)
        hn, dn = gradient(in_nest, any_msg, inbox[r, B_HOPS_N], inbox[r, B_DIST_N], hop_limit, far)
        ist[I_HOPS_F, r] = hf
        ist[I_HOPS_N, r] = hn
        fst[F_DIST_F, r] = df
        fst[F_DIST_N, r] = dn
        # Raw density, kilobots per m^2 over distinct senders, in units of 1000 per m^2.
        dens = 0.0
        for j in range(B_HEARD, inbox.shape[1]):
            d = inbox[r, j]
            if d >= 0.0:
                d = max(d, 1e-6)
                dens += 1.0 / (math.pi * d * d)
        dens /= 1000.0
        p = ist[I_HIST_PTR, r]
        hist[r, 0, p] = df
        hist[r, 1, p] = dn
        hist[r, 2, p] = dens
        ist[I_HIST_PTR, r] = (p + 1) % s_win
        # Plain sums in a fixed order (never running sums): a steady input gives a delta of exactly 0.
        sf = 0.0
        sn = 0.0
        sd = 0.0
        for j in range(s_win):
            sf += hist[r, 0, j]
            sn += hist[r, 1, j]
            sd += hist[r, 2, j]
        af = sf / s_win
        an = sn / s_win
        ad = sd / s_win
        bb[r, 3] = np.float32(inbox[r, B_SIG])
        bb[r, 4] = np.float32(1.0 if in_food else 0.0)
        bb[r, 5] = np.float32(carry)
        bb[r, 6] = np.float32(ad)
        bb[r, 7] = np.float32(ad - fst[F_AVG_D, r])
        bb[r, 8] = np.float32(af - fst[F_AVG_F, r])
        bb[r, 9] = np.float32(an - fst[F_AVG_N, r])
        fst[F_AVG_F, r] = af
        fst[F_AVG_N, r] = an
        fst[F_AVG_D, r] = ad
        clear_inbox(inbox, r)
        ticks = ist[I_TICKS, r]
        local = r % n_local
        for k in range(n_keys):
            draws[r, k] = uniform32(hash_draw(keys[r], S_PROBM, ticks, local, k))


@_jit
def send(r, step, pos, ist, fst, inbox, keys, P):
    """Robot r broadcasts; each robot of its arena in range receives with probability P_RECEPT.

    A reception updates the receiver's inbox, which its next tick consumes:
    the best hop-count offer per gradient (fewest hops, then the shortest
    resulting distance), the signal flag, and the distance per distinct sender.
    """
    n_local = np.int64(P[P_N_LOCAL])
    arena = r // n_local
    me = r - arena * n_local
    x = pos[r * POS_STRIDE + POS_X]
    y = pos[r * POS_STRIDE + POS_Y]
    range2 = P[P_RANGE2]
    recept = P[P_RECEPT]
    hf = ist[I_HOPS_F, r]
    hn = ist[I_HOPS_N, r]
    df = fst[F_DIST_F, r]
    dn = fst[F_DIST_N, r]
    sig = ist[I_SIG, r]
    # One hash per broadcast, then splitmix64's sequence from it: one mix per receiver.
    h0 = hash_draw(keys[r], S_MESSAGE, step, me, 0)
    for other in range(n_local):
        if other == me:
            continue
        t = arena * n_local + other
        dx = pos[t * POS_STRIDE + POS_X] - x
        dy = pos[t * POS_STRIDE + POS_Y] - y
        d2 = dx * dx + dy * dy
        if d2 > range2:
            continue
        if not uniform64(mix64(h0 + np.uint64(other + 1) * _GOLDEN)) < recept:
            continue
        d = math.sqrt(d2)
        inbox[t, B_HEARD + me] = d
        inbox[t, B_ANY] = 1.0
        if sig != 0:
            inbox[t, B_SIG] = 1.0
        cand = df + d
        if hf < inbox[t, B_HOPS_F] or (hf == inbox[t, B_HOPS_F] and cand < inbox[t, B_DIST_F]):
            inbox[t, B_HOPS_F] = hf
            inbox[t, B_DIST_F] = cand
        cand = dn + d
        if hn < inbox[t, B_HOPS_N] or (hn == inbox[t, B_HOPS_N] and cand < inbox[t, B_DIST_N]):
            inbox[t, B_HOPS_N] = hn
            inbox[t, B_DIST_N] = cand


@_jit
def after_tick(step, group, senders, pos, ist, fst, inbox, bb, keys, noise, drive, rec_f, rec_i, P):
    """Take the ticked robots' motors and signal, let `senders` broadcast, and drive every robot."""
    record = P[P_RECORD] != 0.0
    dt = P[P_DT]
    for q in range(group.shape[0]):
        r = group[q]
        motor = np.int64(bb[r, 0])
        ist[I_MOTOR, r] = motor
        ist[I_SIG, r] = 1 if bb[r, 2] > np.float32(0.5) else 0
        t = ist[I_TICKS, r]
        if record:
            rec_f[t, r, 0] = step * dt
            rec_f[t, r, 1] = pos[r * POS_STRIDE + POS_X] - fst[F_CX, r]
            rec_f[t, r, 2] = pos[r * POS_STRIDE + POS_Y] - fst[F_CY, r]
            rec_f[t, r, 3] = pos[r * POS_STRIDE + POS_A]
            rec_i[t, r, 0] = motor
            rec_i[t, r, 1] = ist[I_CARRY, r]
        ist[I_TICKS, r] = t + 1
        # Once a tick, the heading vector afresh from the angle (`follow_heading` between ticks).
        a = pos[r * POS_STRIDE + POS_A] + pos[r * POS_STRIDE + POS_W] * dt
        fst[F_ANGLE, r] = a
        fst[F_COS, r] = math.cos(a)
        fst[F_SIN, r] = math.sin(a)
    for q in range(senders.shape[0]):
        r = senders[q]
        if step >= ist[I_PHASE, r]:  # a robot's first message follows its first tick
            send(r, step, pos, ist, fst, inbox, keys, P)
    # Goal velocities per motor code, in the robot's frame (x ahead, y to its left):
    # two-wheel kinematics, as the authors' simulator (kilobox) had them.  Both
    # motors: forward.  One motor: half the forward speed ahead while turning.
    # The body turns about a point P_OFFSET behind its centre, so the centre also
    # moves sideways at offset x omega, for whatever omega the motors give (noise
    # and bias included, as in kilobox).  A kilobot's noise and bias come from its
    # vibrating motors, so none while stopped.
    v_cmd = (0.0, P[P_TURN_FWD], P[P_TURN_FWD], P[P_FWD])
    w_cmd = (0.0, P[P_TURN], -P[P_TURN], 0.0)
    offset = P[P_OFFSET]
    sig_v = P[P_SIG_V]
    sig_w = P[P_SIG_W]
    damp = P[P_DAMP]
    damp_i = damp * P[P_INERTIA]
    n_local = noise.shape[2]
    for arena in range(noise.shape[0]):
        for local in range(n_local):
            r = arena * n_local + local
            motor = ist[I_MOTOR, r]
            if motor == M_OFF:
                v = 0.0
                w = 0.0
            else:
                v = v_cmd[motor] + sig_v * noise[arena, step, local, 0] + fst[F_BIAS_V, r]
                w = w_cmd[motor] + sig_w * noise[arena, step, local, 1] + fst[F_BIAS_W, r]
            # The heading the body will have when the force acts: pymunk integrates
            # positions at the start of its step, Box2D (the authors') at the end.
            c, s = follow_heading(fst, r, pos[r * POS_STRIDE + POS_A] + pos[r * POS_STRIDE + POS_W] * dt)
            side = offset * w
            drive_velocity(drive, r, pos, v * c - side * s, v * s + side * c, w, damp, damp_i)


@_jit
def follow_heading(fst, r, a):
    """Robot r's heading vector (cos a, sin a), updated from the angle it had at the last step.

    Rotating the vector by the step's change of angle spares a cos and a sin
    per robot per step (they cost as much as the rest of the motion update).
    The series is exact to rounding for |d| <= 0.25 (a step turns by about
    0.06 here); `after_tick` resets the vector from the angle at every tick.
    """
    c = fst[F_COS, r]
    s = fst[F_SIN, r]
    d = a - fst[F_ANGLE, r]
    if d == 0.0:
        return c, s
    fst[F_ANGLE, r] = a
    if abs(d) > 0.25:
        cd = math.cos(d)
        sd = math.sin(d)
    else:
        # Horner forms of the Taylor series to d^12 and d^13, multiplications only
        # (a division per term costs more than the cos and sin it replaces).
        d2 = d * d
        cd = 1.0 - d2 * _C2 * (1.0 - d2 * _C4 * (1.0 - d2 * _C6 * (1.0 - d2 * _C8 * (
            1.0 - d2 * _C10 * (1.0 - d2 * _C12)))))
        sd = d * (1.0 - d2 * _C3 * (1.0 - d2 * _C5 * (1.0 - d2 * _C7 * (1.0 - d2 * _C9 * (
            1.0 - d2 * _C11 * (1.0 - d2 * _C13))))))
    c, s = c * cd - s * sd, s * cd + c * sd
    fst[F_COS, r] = c
    fst[F_SIN, r] = s
    return c, s


@_jit
def drive_velocity(drive, r, pos, vx, vy, w, damp, damp_i):
    """Pull robot r toward velocity (vx, vy) and angular velocity w: a force and a torque.

    As in the authors' Box2D code: force = m x damp x (goal - v), torque =
    I x damp x (goal - omega), so one step removes the fraction damp x dt of
    each error (kilobox: 5 /s at 10 Hz, half).  Through forces, not by
    writing velocities: pymunk moves bodies with the velocities its solver
    leaves, so a velocity written between steps would skip the contacts and
    let robots sink into each other, and an angular velocity written so would
    turn a robot against the friction that holds it (two robots pressed
    together would slip apart where Box2D's would stay locked).  Bodies have
    unit mass; damp_i = damp x I.
    """
    base = r * POS_STRIDE
    out = r * DRIVE_STRIDE
    drive[out + DRIVE_FX] = (vx - pos[base + POS_VX]) * damp
    drive[out + DRIVE_FY] = (vy - pos[base + POS_VY]) * damp
    drive[out + DRIVE_T] = (w - pos[base + POS_W]) * damp_i
