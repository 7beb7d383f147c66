"""Fast Q(lambda) (Wiering & Schmidhuber 1998, Sect. 3): every Q update is postponed until
the Q-value is needed.

Globals: phi_t = (gamma lambda)^t and Delta = sum_i e_i phi_i, one Delta per trial so that
ending a trial is O(1). Per SAP: delta(s, a), the Delta it was last brought up to; a scaled
trace l'(s, a) with true trace l = phi_t l'; and its trial, the paper's visited(s, a) of the
multi-trial section.

Deviations from the printed pseudo-code, each needed for exactness (NOTES.md, section 2):
- trap 1: rescale when phi < rescale_threshold (default 1e-6, chosen by measurement, see
  the README), not at the printed 1e-16;
- trap 3: replacing traces Local-Update every action of s_t before zeroing them;
- trap 4: membership of H has its own record (H_POSITION), not visited(s, a).
A SAP leaves H when its true trace is at most trace_floor (default rescale_threshold**2, so
a trace survives about two rescales); trace_floor = 0 drops only traces that are exactly 0.
Per-trial Deltas live in a ring of TRIAL_RING slots; a sweep settles H before a slot is
reused, so no SAP with a trace can refer to an overwritten Delta.

Layout, chosen for speed (README, Speed): F holds one row per field, so the actions of a
state are side by side; all actions of a state are Local-Updated together (prepare), so they
share one trial; H is a dense array of the members with each member's position (O(1) insert
and delete, and a sweep that reads memory in order instead of chasing links).
"""

import numpy as np
from numba import njit

from .common import C_ACTIONS, C_UPDATES, learning_rate, max_value
from .common import new_state as _layout

KIND = 2  # this learner's branch in qlambda.loop's kernels

TRIAL_RING = 1024
RATE_TABLE = 4096  # alpha_k for k < RATE_TABLE is looked up: k**beta costs more than a step
DEFAULT_RESCALE_THRESHOLD = 1e-6
F_ALPHA, F_SCALED_TRACE, F_DELTA, F_TRIAL = 0, 1, 2, 3  # rows of F: alpha_k, l', delta, trial
I_VISITS = 0
H_LIST, H_POSITION = 0, 1  # H[H_LIST, :length] the members; H[H_POSITION, node] or -1
G_GAMMA, G_GAMMA_LAMBDA, G_PHI, G_THRESHOLD, G_FLOOR, G_ALPHA0, G_BETA, G_RING = range(8)
G_RATES = G_RING + TRIAL_RING  # Delta_M of trial M: G[G_RING + M % TRIAL_RING]
C_REPLACING, C_TRIAL, C_SWEPT_TRIAL, C_SYNCED, C_H_LENGTH = range(2, 7)


def new_state(n_states, n_actions, *, gamma, lam, alpha0, beta, replacing,
              rescale_threshold, trace_floor, **_):
    globals_ = [gamma, gamma * lam, 1.0, rescale_threshold, trace_floor, alpha0, beta]
    st = _layout(n_states, n_actions, float_fields=4, int_fields=1, fields_first=True,
                 floats=globals_ + [0.0] * (TRIAL_RING + RATE_TABLE),
                 ints=[int(replacing), 0, 0, -1, 0])
    st[1][F_ALPHA, :] = alpha0
    st[3][H_POSITION, :] = -1
    fill_rates(st[4], alpha0, beta)
    return st


@njit(cache=True)
def fill_rates(G, alpha0, beta):
    """The table of alpha_k, computed by learning_rate itself, so a lookup is bit-identical."""
    for k in range(1, RATE_TABLE):
        G[G_RATES + k] = learning_rate(alpha0, beta, k)


@njit(cache=True, inline="always")
def rate(G, k):
    """alpha_k = alpha0 / k**beta."""
    if k < RATE_TABLE:
        return G[G_RATES + k]
    return learning_rate(G[G_ALPHA0], G[G_BETA], k)


@njit(cache=True, inline="always")
def delta_slot(trial):
    return G_RING + (trial & (TRIAL_RING - 1))


@njit(cache=True, inline="always")
def local_update_state(Q, F, G, C, s):
    """Local Update(s, a) for every action a of s, with the current trial's Delta.

    Written without branches: whether s was last seen in this trial is a coin flip the
    processor cannot predict.
    """
    n_actions = C[C_ACTIONS]
    now = C[C_TRIAL]
    base = s * n_actions
    last = F[F_TRIAL, base]  # every action of s has the trial of its last Local Update
    same_trial = last == now
    delta_now = G[delta_slot(now)]
    delta_then = G[delta_slot(np.int64(last))]  # Delta_M of s's trial M (= Delta if M = now)
    for node in range(base, base + n_actions):
        scaled_trace = F[F_SCALED_TRACE, node]
        # LU line 1: Q(s, a) += alpha_k(s, a) (Delta_M - delta(s, a)) l'(s, a)
        Q[node] += F[F_ALPHA, node] * (delta_then - F[F_DELTA, node]) * scaled_trace
        # multi-trial: a trace from an earlier trial ended with it
        F[F_SCALED_TRACE, node] = scaled_trace if same_trial else 0.0
        F[F_TRIAL, node] = now
        F[F_DELTA, node] = delta_now  # LU line 2: delta(s, a) <- Delta


@njit(cache=True, inline="always")
def local_update_current(Q, F, node, delta_now):
    """Local Update(s, a) of one SAP whose state is already in the current trial."""
    # LU line 1: Q(s, a) += alpha_k(s, a) (Delta - delta(s, a)) l'(s, a)
    Q[node] += F[F_ALPHA, node] * (delta_now - F[F_DELTA, node]) * F[F_SCALED_TRACE, node]
    F[F_DELTA, node] = delta_now  # LU line 2: delta(s, a) <- Delta


@njit(cache=True, inline="always")
def prepare(Q, F, I, H, G, C, s):
    """Local Update every action of s: before an action is selected there, or V(s) is read.

    The state the last Global Update led to is already current (see update), so nothing is
    done there; its Local Updates were performed and counted in that update.
    """
    if s == C[C_SYNCED]:
        return
    local_update_state(Q, F, G, C, s)
    C[C_UPDATES] += C[C_ACTIONS]


@njit(cache=True, inline="always")
def update(Q, F, I, H, G, C, s, a, r, s_next, terminal):
    """Global Update(s_t, a_t, r_t, s_{t+1}); Q(s_t, .) must be current (call prepare first)."""
    n_actions = C[C_ACTIONS]
    current = s * n_actions + a
    slot = delta_slot(C[C_TRIAL])
    next_base = s_next * n_actions
    if not terminal:
        local_update_state(Q, F, G, C, s_next)  # GU line 1: Local Update(s_{t+1}, a) for all a
    target = r if terminal else r + G[G_GAMMA] * max_value(Q, s_next, n_actions)
    e_prime = target - Q[current]  # GU line 2: e'_t = r_t + gamma V(s_{t+1}) - Q(s_t, a_t)
    e = target - max_value(Q, s, n_actions)  # GU line 3: e_t = r_t + gamma V(s_{t+1}) - V(s_t)
    phi = G[G_PHI] * G[G_GAMMA_LAMBDA]  # GU line 4: phi_t = gamma lambda phi_{t-1}
    G[G_PHI] = phi
    e_phi = e * phi
    delta_now = G[slot] + e_phi
    G[slot] = delta_now  # GU line 5: Delta += e_t phi_t
    if terminal:
        C[C_SYNCED] = -1
    else:
        # The Local Updates of s_{t+1} that the next selection needs, done now while alpha
        # and l' are at hand: since line 1, Delta - delta(s_{t+1}, a) is exactly e_t phi_t.
        for node in range(next_base, next_base + n_actions):
            Q[node] += F[F_ALPHA, node] * F[F_SCALED_TRACE, node] * e_phi  # LU line 1
            F[F_DELTA, node] = delta_now  # LU line 2
        C[C_SYNCED] = s_next
    local_update_current(Q, F, current, delta_now)  # GU line 6: Local Update(s_t, a_t)
    visits = I[current, I_VISITS] + 1
    I[current, I_VISITS] = visits
    alpha = rate(G, visits)
    F[F_ALPHA, current] = alpha
    Q[current] += alpha * e_prime  # GU line 7: Q(s_t, a_t) += alpha_k e'_t
    C[C_UPDATES] += 2 + (0 if terminal else 2 * n_actions)  # lines 6, 7; line 1 and the next
    if C[C_REPLACING]:
        # GU line 8, replacing: l'(s_t, .) <- 0, l'(s_t, a_t) <- 1/phi_t; first let the other
        # actions collect this step's e_t phi_t, or it is lost (trap 3)
        for node in range(s * n_actions, (s + 1) * n_actions):
            if node != current:
                local_update_current(Q, F, node, delta_now)
            F[F_SCALED_TRACE, node] = 0.0
        C[C_UPDATES] += n_actions - 1
        F[F_SCALED_TRACE, current] = 1.0 / phi
    else:
        F[F_SCALED_TRACE, current] += 1.0 / phi  # GU line 8: l'(s_t, a_t) += 1/phi_t
    if H[H_POSITION, current] < 0:  # addendum: (s_t, a_t) joins H, by its own record (trap 4)
        length = C[C_H_LENGTH]
        H[H_LIST, length] = current
        H[H_POSITION, current] = length
        C[C_H_LENGTH] = length + 1
    if phi < G[G_THRESHOLD]:  # addendum: phi_t < epsilon_m (trap 1: not 1e-16)
        rescale(Q, F, I, H, G, C)
    if terminal:
        end_trial(Q, F, I, H, G, C)


@njit(cache=True)
def rescale(Q, F, I, H, G, C):
    """The machine-precision addendum: fold phi into every live l', restart Delta and phi.

    The products phi l' (the true traces) are unchanged; traces at most trace_floor leave H,
    and so do traces of an earlier trial (they ended with it). Without branches, and
    compacting H in the same pass.
    """
    phi, floor = G[G_PHI], G[G_FLOOR]
    now = C[C_TRIAL]
    length = C[C_H_LENGTH]
    kept = 0
    for i in range(length):
        node = H[H_LIST, i]
        last = F[F_TRIAL, node]
        same_trial = last == now
        delta_then = G[delta_slot(np.int64(last))]
        scaled_trace = F[F_SCALED_TRACE, node]
        # Local Update(s, a) (LU line 1; line 2 is delta(s, a) <- 0 below)
        Q[node] += F[F_ALPHA, node] * (delta_then - F[F_DELTA, node]) * scaled_trace
        scaled_trace = scaled_trace * phi if same_trial else 0.0  # l'(s, a) <- l'(s, a) phi
        live = scaled_trace > floor  # a negligible trace leaves H
        F[F_SCALED_TRACE, node] = scaled_trace if live else 0.0
        F[F_DELTA, node] = 0.0  # delta(s, a) <- 0 (irrelevant once the trace is 0)
        H[H_LIST, kept] = node
        H[H_POSITION, node] = kept if live else -1
        kept += np.int64(live)
    C[C_H_LENGTH] = kept
    C[C_UPDATES] += length
    G[delta_slot(now)] = 0.0  # Delta <- 0
    G[G_PHI] = 1.0  # phi <- 1
    C[C_SWEPT_TRIAL] = now


@njit(cache=True)
def end_trial(Q, F, I, H, G, C):
    """Multi-trial: phi <- 1, N <- N + 1, Delta_N <- 0; traces reset lazily, so O(1)."""
    if C[C_TRIAL] - C[C_SWEPT_TRIAL] >= TRIAL_RING - 1:
        rescale(Q, F, I, H, G, C)  # settle H before the ring slot of its oldest trial is reused
    C[C_TRIAL] += 1
    G[delta_slot(C[C_TRIAL])] = 0.0
    G[G_PHI] = 1.0
    C[C_SYNCED] = -1


@njit(cache=True)
def settle(Q, F, I, H, G, C):
    """Apply every pending update (what q_table() needs); reading Q is not learning, so
    these Local Updates are not counted."""
    for s in range(Q.shape[0] // C[C_ACTIONS]):
        local_update_state(Q, F, G, C, s)
