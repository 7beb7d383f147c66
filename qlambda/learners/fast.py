"""Fast Q(lambda) (Wiering & Schmidhuber 1998, Sect. 3): every Q update is postponed until
the Q-value is needed, and so is the machine-precision rescale.

Globals: phi_t = (gamma lambda)^t and Delta = sum_i e_i phi_i since the last rescale. Per SAP
the paper keeps Q(s, a), alpha_k(s, a), a scaled trace l'(s, a) (true trace l = phi_t l') and
delta(s, a), the Delta it was last brought up to; and its trial, the paper's visited(s, a) of
the multi-trial section.

Stored in place of Q(s, a) and delta(s, a): the anchor B = Q - alpha_k l' delta and the slope
A = alpha_k l' (learners/fast_common.py, which also holds the skeleton of prepare, Global
Update and settle that this module and fast_sweep.py share; this module supplies the
epochs). The paper's lines in the paper's order are learners/fast_reference.py.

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
- s_{t+1}'s values after line 5 are written as P + R V(s_{t+1}) (fast_common.carry_values):
  one multiply-add between V(s_{t+1}) and the next action selection, which reads them;
- multiply-adds rounded once (fma), so a Local Update is one instruction;
- indices are unsigned, and the hot path branches on data only in join_epoch, taken on a
  state's first update in an epoch; the epoch's (c, g) apply without one (g is 0 for a state
  of an ended trial, 1 and c 0 for one of this epoch).
"""

import sys

import numpy as np

from ..jit import compiled, inlined
from .common import C_ACTIONS, C_UPDATES
from .fast_common import (
    C_OWN,
    C_SYNCED,
    F_ANCHOR,
    F_SLOPE,
    F_WIDTH,
    G_FLOOR,
    G_OWN,
    G_PHI,
    U,
    at,
    end_slope,
    fma,
    new_globals,
    new_ints,
    rate_ratio,
    skeleton,
    values_into,
)

EPOCH_RING = 1 << 16  # slots; a state's epoch is settled before its slot is reused
MAX_LIVE_EPOCHS = 128  # more, and every state is settled: closing an epoch stays O(128) (the
# default keeps ~4 live; trace_floor = 0 ~log(1e-280) / log(rescale_threshold), 47 at 1e-6)
NEGLIGIBLE_FACTOR = 1e-280  # an epoch's traces scaled below it are dropped, trace_floor or not

# The state (fast_common.py's layout, and):
#   F  one row: each SAP's B and A (fast_common.at); l' is not stored (it is A / alpha_k)
#   I  int32, one row: I[0, node] each SAP's k (of alpha_k); from C[C_EPOCHS] on, each
#      state's epoch (epoch_at)
#   H  unused
#   G  after fast_common's: Delta, then the ring: epoch e's c_e at ring_at(e), g_e after it
#   C  after fast_common's: the current epoch, the oldest epoch with g > 0, where the states'
#      epochs start in I
G_DELTA = G_OWN  # Delta since the current epoch began
G_RING = G_OWN + 1
G_END = G_RING + 2 * EPOCH_RING  # lazy_td.py's own floats start here
C_EPOCH, C_LIVE, C_EPOCHS = range(C_OWN, C_OWN + 3)
C_END = C_OWN + 3  # lazy_td.py's own ints start here


def new_state(n_states, n_actions, *, gamma, lam, alpha0, beta, replacing,
              rescale_threshold, trace_floor, **_):
    """The six state arrays (see above)."""
    if trace_floor is None:  # the default: a trace survives about two rescales
        trace_floor = rescale_threshold**2
    n_saps = n_states * n_actions
    gamma_lambda = gamma * lam
    negligible = max(trace_floor * rescale_threshold * gamma_lambda * (1.0 - gamma_lambda),
                     NEGLIGIBLE_FACTOR)
    G = new_globals(gamma=gamma, lam=lam, alpha0=alpha0, beta=beta,
                    rescale_threshold=rescale_threshold, floor=negligible, own=G_END - G_OWN)
    G[G_RING + 1] = 1.0  # epoch 0: c = 0, g = 1
    C = new_ints(n_actions, replacing, 0, 0, n_saps)
    assert C.shape[0] == C_END
    return (np.zeros(n_saps), zeros_on_lines(F_WIDTH * n_saps),
            np.zeros((1, n_saps + n_states), dtype=np.int32), np.zeros((2, 1), dtype=np.int64),
            G, C)


def zeros_on_lines(n):
    """A (1, n) row of float64 zeros starting on a 64-byte cache line, so that a state's four
    (B, A) pairs are one line."""
    padded = np.zeros(n + 8)
    skip = (-padded.ctypes.data % 64) // 8
    return padded[skip:skip + n].reshape(1, n)


@inlined
def epoch_at(C, s):
    """Where state s's epoch is in I's one row (a SAP's k is at its node)."""
    return U(C[C_EPOCHS]) + U(s)


@inlined
def ring_at(epoch):
    """Where c_e is (g_e follows); the low bits of an epoch that wrapped in int32 are kept."""
    return U(G_RING) + U(2) * (U(epoch) & U(EPOCH_RING - 1))


@inlined
def delta_seen(G, epoch):
    """The Delta a SAP of `epoch` is Local-Updated to: c_e + g_e Delta."""
    slot = ring_at(epoch)
    return fma(G[slot + U(1)], G[G_DELTA], G[slot])


@inlined
def evaluate_state(Q, F, I, G, C, s):
    """Q(s, a) for every action a of s, Local-Updated, into Q."""
    values_into(Q, F, C, s, delta_seen(G, I[0, epoch_at(C, s)]))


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


# --- the pieces fast_common.skeleton builds prepare, update and settle from -------------------


@inlined
def state_view(I, G, C, s):
    """The Delta s's SAPs see (c_e + g_e Delta, their epoch's view) and the share g_e of each
    later e_t phi_t they collect."""
    slot = ring_at(I[0, epoch_at(C, s)])
    factor = G[slot + U(1)]
    return fma(factor, G[G_DELTA], G[slot]), factor


@inlined
def delta_index(C):
    return U(G_DELTA)


join = join_epoch


@inlined
def visits_at(node):
    return node


@inlined
def end_trace(F, C, node, delta):
    """l' <- 0 with the value kept: A = alpha_k l' is l'."""
    end_slope(F, node, delta)


@inlined
def replaced_slope(F, C, node, alpha, phi):
    """GU line 8, replacing: l'(s_t, a_t) <- 1/phi_t, so A = alpha_k / phi_t."""
    return alpha * (1.0 / phi)


@inlined
def accumulated_slope(F, G, C, node, visits, alpha, phi):
    """GU line 8, accumulating: l' += 1/phi_t, as A = alpha_k l' with alpha_{k-1} l' stored:
    A <- (alpha_k / alpha_{k-1}) A + alpha_k / phi_t."""
    return fma(rate_ratio(G, visits, alpha), F[0, at(node, F_SLOPE)], alpha / phi)


@inlined
def remember(H, C, node):
    """The addendum's H: none here, the rescale is lazy."""


@inlined
def rescale(Q, F, I, H, G, C, phi):
    """The addendum, lazily: the epoch closes with factor phi_t."""
    close_epoch(F, I, G, C, phi)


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


prepare, update, settle = skeleton(sys.modules[__name__])
