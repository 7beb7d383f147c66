"""Fast Q(lambda) (Wiering & Schmidhuber 1998, Sect. 3): every Q update is postponed until
the Q-value is needed, and so is the machine-precision rescale.

Globals: phi_t = (gamma lambda)^t and Delta = sum_i e_i phi_i since the last rescale. Per SAP
the paper keeps Q(s, a), alpha_k(s, a), a scaled trace l'(s, a) (true trace l = phi_t l') and
delta(s, a), the Delta it was last brought up to; and its trial, the paper's visited(s, a) of
the multi-trial section.

Stored here in place of Q(s, a) and delta(s, a): the anchor B = Q - alpha_k l' delta and the
slope A = alpha_k l'. A Local Update leaves both as they are (LU line 1 adds A (Delta -
delta) to Q, LU line 2 sets delta to Delta), so the current Q(s, a) is B + A Delta: a Local
Update is that one multiply-add and stores nothing. B and A change only where alpha_k or l'
does: at GU lines 7-8, for (s_t, a_t) with its new value, and where traces are rescaled or
end (join_epoch, replace_traces), with each value kept.

The rescale is lazy, as the paper makes the trial reset lazy. Time is cut into epochs: one
ends at every rescale (phi_t < rescale_threshold) and at every trial end. Each state carries
the epoch its B and A refer to. For epoch e the ring holds c_e and g_e: the Delta a SAP of
epoch e has collected in the epochs closed since, and the factor its trace has been scaled
by since (the phi of each rescale; 0 once a trial ended). So a SAP of epoch e reads Q = B +
A (c_e + g_e Delta), and the first update of its state in a later epoch re-anchors it there
(join_epoch: B += A c_e, A and l' times g_e), which is the addendum's Local Update, l' <- l'
phi and delta <- 0 for that state, done when it is next needed. Closing an epoch updates
the ring entries still live, a handful (close_epoch), and no SAP is visited: there is no
history list H and no sweep. (learners/fast_sweep.py is the paper's eager form, with H and
its sweeps, for the paper's Figure 2: rescale="sweep".)

Deviations from the printed pseudo-code, each needed for exactness (NOTES.md, section 2):
- trap 1: rescale when phi < rescale_threshold (default 1e-6, chosen by measurement, see
  the README), not at the printed 1e-16;
- trap 3: replacing traces Local-Update every action of s_t before zeroing them;
- trap 4 does not arise: there is no H, so no membership to record.
An epoch's traces are dropped (g_e <- 0) once every trace of it is at most trace_floor
(default rescale_threshold**2): g_e <= trace_floor rescale_threshold gamma lambda (1 - gamma
lambda), as a true trace l' phi is below 1 / (1 - gamma lambda) and l' below 1 / (phi (1 -
gamma lambda)) with phi >= rescale_threshold gamma lambda. trace_floor = 0 keeps a trace
until its factor is below 1e-280 (a product of subnormals would slow every step).
The ring has EPOCH_RING slots; every EPOCH_RING - 1 epochs every state is re-anchored
(settle_epochs), so no SAP can refer to an overwritten slot.

Layout and order, chosen for speed (README, Speed); none changes a result beyond rounding:
- B and A, not Q and delta: reading a SAP is two loads and a multiply-add, and GU line 1
  stores nothing;
- l' is not stored: it is A / alpha_k, and GU line 8 is A <- (alpha_k / alpha_{k-1}) A +
  alpha_k / phi_t (a table of the ratios; 1 with a constant alpha), since nothing else
  reads l' (the floor is an epoch's, see above); a SAP's B and A sit together in F, its k in
  I, as int32 (counting to 2**31 - 1), and the epoch is a state's (all its actions join an
  epoch together, join_epoch), so a state's four actions fill one 64-byte line of F and a
  quarter of one of I: memory counts, as the mazes' arrays do not fit a core's cache;
- s_{t+1}'s values after line 5 are written as P + R V(s_{t+1}) (carry_four): one
  multiply-add between V(s_{t+1}) and the next action selection, which reads them;
- multiply-adds rounded once (fma), so a Local Update is one instruction;
- indices are unsigned, and the hot path branches on data only in join_epoch, taken on a
  state's first update in an epoch; the epoch's (c, g) apply without one (g is 0 for a state
  of an ended trial, 1 and c 0 for one of this epoch).
"""

import numpy as np
from numba.core import types
from numba.extending import intrinsic

from ..jit import compiled, inlined
from .common import C_ACTIONS, C_UPDATES, learning_rate

EPOCH_RING = 1 << 16  # slots; a state's epoch is settled before its slot is reused
MAX_LIVE_EPOCHS = 128  # more, and every state is settled: closing an epoch stays O(128) (the
# default keeps ~4 live; trace_floor = 0 ~log(1e-280) / log(rescale_threshold), 47 at 1e-6)
RATE_TABLE = 1 << 15  # alpha_k for k < RATE_TABLE is looked up: k**beta costs more than a step
# (a 5M-step maze run visits the SAPs of its path once a trial, up to ~16,000 times)
DEFAULT_RESCALE_THRESHOLD = 1e-6
NEGLIGIBLE_FACTOR = 1e-280  # an epoch's traces scaled below it are dropped, trace_floor or not
U = np.uint64  # an unsigned index needs no negative-index wraparound code
# F and I are one row each: F holds a SAP's B and A side by side (see at; l' is A / alpha_k),
# I each SAP's occurrence count k, then from C[C_EPOCHS] on each state's epoch (epoch_at)
F_WIDTH, F_ANCHOR, F_SLOPE = 2, 0, 1
G_GAMMA, G_GAMMA_LAMBDA, G_PHI, G_THRESHOLD, G_FLOOR, G_ALPHA0, G_BETA, G_DELTA = range(8)
G_RING = 8  # epoch e: c_e at G[G_RING + 2 (e % EPOCH_RING)], g_e next to it
G_RATES = G_RING + 2 * EPOCH_RING
G_RATIOS = G_RATES + RATE_TABLE  # alpha_k / alpha_{k-1}, for GU line 8
C_REPLACING, C_EPOCH, C_SYNCED, C_LIVE, C_EPOCHS = range(2, 7)  # C_LIVE: the oldest epoch with
# g > 0; C_EPOCHS: where the states' epochs start in I


def new_state(n_states, n_actions, *, gamma, lam, alpha0, beta, replacing,
              rescale_threshold, trace_floor, **_):
    """The six state arrays (learners/common.py): F and I are a single row (see at); H is
    unused."""
    if trace_floor is None:  # the default: a trace survives about two rescales
        trace_floor = rescale_threshold**2
    n_saps = n_states * n_actions
    gamma_lambda = gamma * lam
    negligible = max(trace_floor * rescale_threshold * gamma_lambda * (1.0 - gamma_lambda),
                     NEGLIGIBLE_FACTOR)
    G = np.zeros(G_RATIOS + RATE_TABLE)
    G[:G_RING] = (gamma, gamma_lambda, 1.0, rescale_threshold, negligible, alpha0, beta, 0.0)
    G[G_RING + 1] = 1.0  # epoch 0: c = 0, g = 1
    fill_rates(G, alpha0, beta)
    C = np.array([n_actions, 0, int(replacing), 0, -1, 0, n_saps], dtype=np.int64)
    return (np.zeros(n_saps), zeros_on_lines(F_WIDTH * n_saps),
            np.zeros((1, n_saps + n_states), dtype=np.int32), np.zeros((2, 1), dtype=np.int64),
            G, C)


def zeros_on_lines(n):
    """A (1, n) row of float64 zeros starting on a 64-byte cache line, so that a state's four
    (B, A) pairs are one line."""
    padded = np.zeros(n + 8)
    skip = (-padded.ctypes.data % 64) // 8
    return padded[skip:skip + n].reshape(1, n)


@intrinsic
def fma(typingctx, x, y, z):
    """x y + z rounded once (LLVM's fma: one instruction, half the latency of two; a processor
    without FMA gets the C library's fma, the same numbers, slower)."""
    def codegen(context, builder, signature, args):
        return builder.fma(*args)
    return types.float64(types.float64, types.float64, types.float64), codegen


@compiled
def fill_rates(G, alpha0, beta):
    """The tables of alpha_k, computed by learning_rate itself, so a lookup is bit-identical,
    and of alpha_k / alpha_{k-1} (1 for k = 1: A is 0 before a SAP's first occurrence)."""
    for k in range(1, RATE_TABLE):
        G[G_RATES + k] = learning_rate(alpha0, beta, k)
    G[G_RATIOS + 1] = 1.0
    for k in range(2, RATE_TABLE):
        G[G_RATIOS + k] = G[G_RATES + k] / G[G_RATES + k - 1]


@inlined
def rate(G, k):
    """alpha_k = alpha0 / k**beta."""
    if k < U(RATE_TABLE):
        return G[U(G_RATES) + k]
    return learning_rate(G[G_ALPHA0], G[G_BETA], k)


@inlined
def rate_ratio(G, k, alpha):
    """alpha_k / alpha_{k-1}, given alpha = alpha_k."""
    if k < U(RATE_TABLE):
        return G[U(G_RATIOS) + k]
    return alpha / learning_rate(G[G_ALPHA0], G[G_BETA], k - U(1))


@inlined
def at(node, field):
    """Where a SAP's float field is in F's one row: a constant stride, so the index is one
    multiply-add (a row per SAP would cost a multiplication by a stride read from memory)."""
    return U(F_WIDTH) * node + U(field)


@inlined
def epoch_at(C, s):
    """Where state s's epoch is in I's one row (a SAP's k is at its node)."""
    return U(C[C_EPOCHS]) + U(s)


@inlined
def ring_at(epoch):
    """Where c_e is (g_e follows); the low bits of an epoch that wrapped in int32 are kept."""
    return U(G_RING) + U(2) * (U(epoch) & U(EPOCH_RING - 1))


@inlined
def local_update(F, node, delta):
    """LU lines 1-2 for a SAP of this epoch: Q(s, a) + alpha_k (Delta - delta(s, a)) l'(s, a)
    = B + A Delta, and delta(s, a) <- Delta leaves B and A as they are."""
    return fma(F[0, at(node, F_SLOPE)], delta, F[0, at(node, F_ANCHOR)])


@inlined
def delta_seen(G, epoch):
    """The Delta a SAP of `epoch` is Local-Updated to: c_e + g_e Delta."""
    slot = ring_at(epoch)
    return fma(G[slot + U(1)], G[G_DELTA], G[slot])


@inlined
def anchor(F, node, q_value, slope, delta_now):
    """Store a SAP's new A and its B = Q - A delta with delta = Delta (LU line 2)."""
    F[0, at(node, F_SLOPE)] = slope
    F[0, at(node, F_ANCHOR)] = fma(-slope, delta_now, q_value)


@inlined
def end_trace(F, node, delta):
    """A SAP's trace ends (l' <- 0) with its value kept: B takes its value at delta (LU line 1)
    and A = alpha_k l' becomes 0."""
    F[0, at(node, F_ANCHOR)] = local_update(F, node, delta)  # LU line 1
    F[0, at(node, F_SLOPE)] = 0.0


@inlined
def evaluate_state(Q, F, I, G, C, s):
    """Q(s, a) for every action a of s, Local-Updated, into Q."""
    n_actions = U(C[C_ACTIONS])
    base = U(s) * n_actions
    delta = delta_seen(G, I[0, epoch_at(C, s)])
    for node in range(base, base + n_actions):
        Q[node] = local_update(F, U(node), delta)  # LU lines 1-2


@inlined
def join_epoch(F, I, G, C, s):
    """Before (s_t, a_t) is updated: if s was last anchored in an earlier epoch, the rescales
    and trial ends since apply to it. Each action takes the Delta collected since (B += A c_e:
    the addendum's Local Update, or the multi-trial one), and its trace the factor since (A =
    alpha_k l' times g_e: the addendum's l' <- l' phi, or l' <- 0 after a trial end); s is of
    this epoch."""
    n_actions = U(C[C_ACTIONS])
    base = U(s) * n_actions
    now = np.int32(C[C_EPOCH])  # as I stores it: wrapped past 2**31 (settle_epochs keeps
    then = I[0, epoch_at(C, s)]  # every stamp within EPOCH_RING epochs of now)
    if then == now:
        return
    slot = ring_at(then)
    collected, factor = G[slot], G[slot + U(1)]
    for node in range(base, base + n_actions):
        slope = F[0, at(U(node), F_SLOPE)]
        F[0, at(U(node), F_ANCHOR)] = fma(slope, collected, F[0, at(U(node), F_ANCHOR)])
        F[0, at(U(node), F_SLOPE)] = slope * factor  # A = alpha_k l', l' <- l' phi
    I[0, epoch_at(C, s)] = now
    C[C_UPDATES] += C[C_ACTIONS]


@inlined
def prepare(Q, F, I, H, G, C, s):
    """Local Update every action of s into Q: before an action is selected there, or V(s)
    is read.

    The state the last Global Update led to is already in Q (carry_four), and so is the
    state of the last prepare, so nothing is done there; their Local Updates were performed
    and counted once.
    """
    if s == C[C_SYNCED]:
        return
    evaluate_state(Q, F, I, G, C, s)
    C[C_UPDATES] += C[C_ACTIONS]
    C[C_SYNCED] = s  # current until the next update: a second prepare(s) does nothing


@inlined
def value(Q, base, n_actions):
    """V(s) = max_a Q(s, a), s's actions at base."""
    if n_actions == U(4):
        return max(max(Q[base], Q[base + U(1)]), max(Q[base + U(2)], Q[base + U(3)]))
    v = Q[base]
    for node in range(base + U(1), base + n_actions):
        v = max(v, Q[node])
    return v


@inlined
def step_error(G, target, v_s, phi):
    """GU lines 3 and 5, given the target r_t + gamma V(s_{t+1}): the new Delta."""
    e_phi = (target - v_s) * phi  # GU line 3: e_t = r + gamma V(s_{t+1}) - V(s_t), times phi_t
    delta_now = G[G_DELTA] + e_phi
    G[G_DELTA] = delta_now  # GU line 5: Delta += e_t phi_t
    return delta_now


@inlined
def carry_values(Q, F, base, delta_then, factor, r, v_s, phi, gamma):
    """GU line 1 for a state with four actions (the mazes), anchored at base, whose SAPs see
    delta_then now and take `factor` of each e_t phi_t; then s_{t+1}'s values after line 5
    into Q for the next selection there (line 1's Local Updates carried on to the new Delta).
    Returns r_t + gamma V(s_{t+1})."""
    b0, a0 = F[0, at(base, F_ANCHOR)], F[0, at(base, F_SLOPE)]
    b1, a1 = F[0, at(base + U(1), F_ANCHOR)], F[0, at(base + U(1), F_SLOPE)]
    b2, a2 = F[0, at(base + U(2), F_ANCHOR)], F[0, at(base + U(2), F_SLOPE)]
    b3, a3 = F[0, at(base + U(3), F_ANCHOR)], F[0, at(base + U(3), F_SLOPE)]
    # GU line 1: Local Update(s_{t+1}, a) for all a (LU lines 1-2: B + A Delta)
    q0, q1 = fma(a0, delta_then, b0), fma(a1, delta_then, b1)
    q2, q3 = fma(a2, delta_then, b2), fma(a3, delta_then, b3)
    v_next = max(max(q0, q1), max(q2, q3))  # V(s_{t+1})
    # After line 5 a value is B + A (delta_then + factor e_t phi_t). Written as P + R V(s_{t+1}),
    # the part known before V(s_{t+1}) computed first: one multiply-add between V and the next
    # selection.
    known = delta_then + factor * phi * (r - v_s)
    per_value = factor * phi * gamma
    p0, p1 = fma(a0, known, b0), fma(a1, known, b1)
    p2, p3 = fma(a2, known, b2), fma(a3, known, b3)
    Q[base] = fma(a0 * per_value, v_next, p0)
    Q[base + U(1)] = fma(a1 * per_value, v_next, p1)
    Q[base + U(2)] = fma(a2 * per_value, v_next, p2)
    Q[base + U(3)] = fma(a3 * per_value, v_next, p3)
    return fma(gamma, v_next, r)  # r_t + gamma V(s_{t+1})


@inlined
def carry_four(Q, F, I, G, C, s_next, r, v_s, phi):
    """GU lines 1-5 for a state with four actions: carry_values with s_{t+1}'s epoch's view.
    Returns r_t + gamma V(s_{t+1}) and the new Delta."""
    base = U(4) * s_next
    slot = ring_at(I[0, epoch_at(C, s_next)])
    factor = G[slot + U(1)]
    delta_then = fma(factor, G[G_DELTA], G[slot])
    target = carry_values(Q, F, base, delta_then, factor, r, v_s, phi, G[G_GAMMA])
    return target, step_error(G, target, v_s, phi)


@inlined
def carry_any(Q, F, I, G, C, s_next, r, v_s, phi):
    """carry_four for any number of actions, through memory."""
    n_actions = U(C[C_ACTIONS])
    base = n_actions * s_next
    epoch = I[0, epoch_at(C, s_next)]
    delta_then = delta_seen(G, epoch)
    for node in range(base, base + n_actions):
        Q[node] = local_update(F, U(node), delta_then)  # GU line 1 (LU lines 1-2)
    target = fma(G[G_GAMMA], value(Q, base, n_actions), r)  # r_t + gamma V(s_{t+1})
    delta_now = step_error(G, target, v_s, phi)
    delta_next = delta_seen(G, epoch)  # s_{t+1}'s Delta now
    for node in range(base, base + n_actions):
        Q[node] = local_update(F, U(node), delta_next)
    return target, delta_now


@inlined
def update(Q, F, I, H, G, C, s, a, r, s_next, terminal):
    """Global Update(s_t, a_t, r_t, s_{t+1}); Q(s_t, .) must be current (call prepare first)."""
    n_actions = U(C[C_ACTIONS])
    base = U(s) * n_actions
    current = base + U(a)
    join_epoch(F, I, G, C, U(s))
    q_sa = Q[current]
    v_s = value(Q, base, n_actions)  # V(s_t)
    phi = G[G_PHI] * G[G_GAMMA_LAMBDA]  # GU line 4: phi_t = gamma lambda phi_{t-1}
    G[G_PHI] = phi
    if terminal:  # no bootstrap from the goal: V(s_{t+1}) counts as 0, nothing to update
        target = r
        delta_now = step_error(G, target, v_s, phi)
        C[C_SYNCED] = -1
    else:
        if n_actions == U(4):
            target, delta_now = carry_four(Q, F, I, G, C, U(s_next), r, v_s, phi)
        else:
            target, delta_now = carry_any(Q, F, I, G, C, U(s_next), r, v_s, phi)
        C[C_SYNCED] = s_next
    e_prime = target - q_sa  # GU line 2: e'_t = r_t + gamma V(s_{t+1}) - Q(s_t, a_t)
    q_line6 = local_update(F, current, delta_now)  # GU line 6: Local Update(s_t, a_t)
    visits = I[0, current] + 1
    I[0, current] = visits
    alpha = rate(G, U(visits))
    q_new = fma(alpha, e_prime, q_line6)  # GU line 7: Q(s_t, a_t) += alpha_k e'_t
    Q[current] = q_new  # s_t may be s_{t+1}, selected from next
    # lines 6 and 7, and line 1 with its carried-on Local Updates
    C[C_UPDATES] += 2 if terminal else 2 + 2 * C[C_ACTIONS]
    if C[C_REPLACING]:
        slope = alpha * replace_traces(F, C, U(s), current, delta_now, phi)
    else:  # GU line 8: l'(s_t, a_t) += 1/phi_t, as A = alpha_k l' with alpha_{k-1} l' stored
        slope = fma(rate_ratio(G, U(visits), alpha), F[0, at(current, F_SLOPE)], alpha / phi)
    anchor(F, current, q_new, slope, delta_now)  # the new alpha_k l', and LU line 2
    if phi < G[G_THRESHOLD]:  # addendum: phi_t < epsilon_m (trap 1: not 1e-16)
        close_epoch(F, I, G, C, phi)  # every trace times phi_t, Delta <- 0, phi <- 1
    if terminal:
        end_trial(Q, F, I, H, G, C)


@inlined
def replace_traces(F, C, s, current, delta_now, phi):
    """GU line 8, replacing: l'(s_t, .) <- 0, l'(s_t, a_t) <- 1/phi_t; first let the other
    actions collect this step's e_t phi_t, or it is lost (trap 3). Returns the new l'."""
    n_actions = U(C[C_ACTIONS])
    for node in range(s * n_actions, (s + U(1)) * n_actions):
        if U(node) != current:
            end_trace(F, U(node), delta_now)  # LU lines 1-2, then l' <- 0
    C[C_UPDATES] += C[C_ACTIONS] - 1
    return 1.0 / phi


@inlined
def close_epoch(F, I, G, C, factor):
    """The epoch ends: every live epoch e collects its Delta (c_e += g_e Delta) and its
    traces take `factor` (g_e *= factor: phi_t at a rescale, 0 at a trial end); an epoch
    whose traces are all negligible is dead. Then Delta <- 0, phi <- 1 (the addendum), in a
    new epoch."""
    delta, negligible = G[G_DELTA], G[G_FLOOR]
    now, live = C[C_EPOCH], C[C_LIVE]
    for epoch in range(live, now + 1):
        slot = ring_at(epoch)
        scaled = G[slot + U(1)] * factor
        G[slot] = fma(G[slot + U(1)], delta, G[slot])
        G[slot + U(1)] = scaled if scaled > negligible else 0.0
    while live <= now and G[ring_at(live) + U(1)] == 0.0:  # the oldest are the smallest
        live += 1
    now += 1
    C[C_EPOCH] = now
    slot = ring_at(now)
    G[slot], G[slot + U(1)] = 0.0, 1.0
    G[G_DELTA] = 0.0  # Delta <- 0
    G[G_PHI] = 1.0  # phi <- 1
    if now % (EPOCH_RING - 1) == 0 or now - live > MAX_LIVE_EPOCHS:  # then no state is of
        settle_epochs(F, I, G, C)  # an epoch whose slot the next EPOCH_RING - 1 epochs reuse,
        live = now  # and no epoch before this one is referred to any more
    C[C_LIVE] = live


@compiled
def settle_epochs(F, I, G, C):
    """Every state joins the current epoch (join_epoch), so no SAP refers to an earlier
    epoch's ring slot any more: once every EPOCH_RING - 1 epochs."""
    for s in range(U(I.shape[1]) - U(C[C_EPOCHS])):
        join_epoch(F, I, G, C, U(s))


@compiled
def end_trial(Q, F, I, H, G, C):
    """Multi-trial: phi <- 1, N <- N + 1, Delta_N <- 0, every trace reset: an epoch ends with
    factor 0, and states join the new one when next updated (join_epoch), so O(1): O(the live
    epochs), about log(trace_floor rescale_threshold gamma lambda (1 - gamma lambda)) /
    log(rescale_threshold), 4 by default, and at most MAX_LIVE_EPOCHS."""
    close_epoch(F, I, G, C, 0.0)
    C[C_SYNCED] = -1


@compiled
def settle(Q, F, I, H, G, C):
    """Every Q-value with its pending updates applied, into Q (what q_table() needs); reading
    Q is not learning, so these Local Updates are not counted. The state the last Global
    Update led to is in Q already (prepare)."""
    for s in range(Q.shape[0] // C[C_ACTIONS]):
        if s != C[C_SYNCED]:
            evaluate_state(Q, F, I, G, C, s)
