"""Fast Q(lambda) (Wiering & Schmidhuber 1998, Sect. 3): every Q update is postponed until
the Q-value is needed.

Globals: phi_t = (gamma lambda)^t and Delta = sum_i e_i phi_i, one Delta per trial so that
ending a trial is O(1). Per SAP: delta(s, a), the Delta it was last brought up to; a scaled
trace l'(s, a) with true trace l = phi_t l'; trial(s, a), the trial of its last Local Update
(the paper's visited(s, a) of the multi-trial section). Membership of the history list H,
the SAPs with a live trace, has its own flag (NOTES.md, trap 4).

Deviations from the printed pseudo-code, each needed for exactness (NOTES.md, section 2):
- trap 1: rescale when phi < rescale_threshold (default 1e-6, chosen by measurement, see
  the README), not at the printed 1e-16;
- trap 3: replacing traces Local-Update every action of s_t before zeroing them;
- trap 4: H membership is a flag of its own, not visited(s, a).
A SAP leaves H when its true trace is at most trace_floor (default rescale_threshold**2, so
a trace survives about two rescales); trace_floor = 0 drops only traces that are exactly 0.
Per-trial Deltas live in a ring of TRIAL_RING slots; a sweep settles H before a slot is
reused, so no SAP can refer to an overwritten Delta.
"""

import numpy as np
from numba import njit

from .common import (
    C_ACTIONS,
    C_UPDATES,
    H_MEMBER,
    H_NEXT,
    history_insert,
    history_remove,
    learning_rate,
    max_value,
)
from .common import new_state as _layout

KIND = 2  # this learner's branch in qlambda.loop's kernels

TRIAL_RING = 1024
DEFAULT_RESCALE_THRESHOLD = 1e-6
# One row of F per SAP holds all a Local Update reads (one cache line, not four): alpha_k of
# its latest occurrence, l', delta, and its trial (a float: exact up to 2**53 trials).
F_ALPHA, F_SCALED_TRACE, F_DELTA, F_TRIAL = 0, 1, 2, 3
I_VISITS = 0
G_GAMMA, G_GAMMA_LAMBDA, G_PHI, G_THRESHOLD, G_FLOOR, G_ALPHA0, G_BETA, G_RING = range(8)
C_REPLACING, C_TRIAL, C_SWEPT_TRIAL, C_RESCALES = 2, 3, 4, 5


def new_state(n_states, n_actions, *, gamma, lam, alpha0, beta, replacing,
              rescale_threshold, trace_floor, **_):
    globals_ = [gamma, gamma * lam, 1.0, rescale_threshold, trace_floor, alpha0, beta]
    st = _layout(n_states, n_actions, float_fields=4, int_fields=1,
                 floats=globals_ + [0.0] * TRIAL_RING,  # Delta_M of trial M: G[G_RING + M % R]
                 ints=[int(replacing), 0, 0, 0])
    st[1][:, F_ALPHA] = alpha0
    return st


@njit(cache=True, inline="always")
def delta_slot(trial):
    return G_RING + (trial & (TRIAL_RING - 1))


@njit(cache=True, inline="always")
def local_update(Q, F, I, G, node, now, delta_now):
    """Local Update(s, a): bring Q(s, a) up to date with Delta (= delta_now in trial now).

    Written without branches (a SAP with no trace adds 0 and a stale trial is a select):
    whether a SAP has a trace is a coin flip the processor cannot predict.
    """
    last = np.int64(F[node, F_TRIAL])
    delta_then = G[delta_slot(last)]  # Delta_M of the SAP's trial M (= delta_now if M = now)
    scaled_trace = F[node, F_SCALED_TRACE]
    # LU line 1: Q(s, a) += alpha_k(s, a) (Delta_M - delta(s, a)) l'(s, a)
    Q[node] += F[node, F_ALPHA] * (delta_then - F[node, F_DELTA]) * scaled_trace
    # multi-trial: a trace from an earlier trial ended with it
    F[node, F_SCALED_TRACE] = scaled_trace if last == now else 0.0
    F[node, F_TRIAL] = now
    F[node, F_DELTA] = delta_now  # LU line 2: delta(s, a) <- Delta


@njit(cache=True, inline="always")
def local_update_now(Q, F, I, G, C, node):
    """Local Update(s, a) with the current trial's Delta."""
    now = C[C_TRIAL]
    local_update(Q, F, I, G, node, now, G[delta_slot(now)])


@njit(cache=True, inline="always")
def prepare(Q, F, I, H, G, C, s):
    """Local Update every action of s: before an action is selected there, or V(s) is read."""
    n_actions = C[C_ACTIONS]
    now = C[C_TRIAL]
    delta_now = G[delta_slot(now)]
    for node in range(s * n_actions, (s + 1) * n_actions):
        local_update(Q, F, I, G, node, now, delta_now)
    C[C_UPDATES] += n_actions


@njit(cache=True, inline="always")
def update(Q, F, I, H, G, C, s, a, r, s_next, terminal):
    """Global Update(s_t, a_t, r_t, s_{t+1}); Q(s_t, .) must be current (call prepare first)."""
    n_actions = C[C_ACTIONS]
    current = s * n_actions + a
    if not terminal:
        prepare(Q, F, I, H, G, C, s_next)  # GU line 1: Local Update(s_{t+1}, a) for all a
    target = r if terminal else r + G[G_GAMMA] * max_value(Q, s_next, n_actions)
    e_prime = target - Q[current]  # GU line 2: e'_t = r_t + gamma V(s_{t+1}) - Q(s_t, a_t)
    e = target - max_value(Q, s, n_actions)  # GU line 3: e_t = r_t + gamma V(s_{t+1}) - V(s_t)
    phi = G[G_PHI] * G[G_GAMMA_LAMBDA]  # GU line 4: phi_t = gamma lambda phi_{t-1}
    G[G_PHI] = phi
    G[delta_slot(C[C_TRIAL])] += e * phi  # GU line 5: Delta += e_t phi_t
    local_update_now(Q, F, I, G, C, current)  # GU line 6: Local Update(s_t, a_t)
    I[current, I_VISITS] += 1
    F[current, F_ALPHA] = learning_rate(G[G_ALPHA0], G[G_BETA], I[current, I_VISITS])
    Q[current] += F[current, F_ALPHA] * e_prime  # GU line 7: Q(s_t, a_t) += alpha_k e'_t
    C[C_UPDATES] += 2  # lines 6 and 7 (prepare counted line 1)
    if C[C_REPLACING]:
        # GU line 8, replacing: l'(s_t, .) <- 0, l'(s_t, a_t) <- 1/phi_t; first let the other
        # actions collect this step's e_t phi_t, or it is lost (trap 3)
        for b in range(n_actions):
            if b != a:
                local_update_now(Q, F, I, G, C, s * n_actions + b)
            F[s * n_actions + b, F_SCALED_TRACE] = 0.0
        C[C_UPDATES] += n_actions - 1
        F[current, F_SCALED_TRACE] = 1.0 / phi
    else:
        F[current, F_SCALED_TRACE] += 1.0 / phi  # GU line 8: l'(s_t, a_t) += 1/phi_t
    if not H[H_MEMBER, current]:  # addendum: (s_t, a_t) joins H, by its own flag (trap 4)
        history_insert(H, current)
    if phi < G[G_THRESHOLD]:  # addendum: phi_t < epsilon_m (trap 1: not 1e-16)
        rescale(Q, F, I, H, G, C)
    if terminal:
        end_trial(Q, F, I, H, G, C)


@njit(cache=True)
def rescale(Q, F, I, H, G, C):
    """The machine-precision addendum: fold phi into every live l', restart Delta and phi.

    The products phi l' (the true traces) are unchanged; traces at most trace_floor leave H.
    """
    phi, floor = G[G_PHI], G[G_FLOOR]
    head = H.shape[1] - 1
    node = H[H_NEXT, head]
    while node != head:
        following = H[H_NEXT, node]
        local_update_now(Q, F, I, G, C, node)  # Local Update(s, a)
        C[C_UPDATES] += 1
        F[node, F_SCALED_TRACE] *= phi  # l'(s, a) <- l'(s, a) phi
        if F[node, F_SCALED_TRACE] <= floor:  # a negligible trace leaves H
            F[node, F_SCALED_TRACE] = 0.0
            history_remove(H, node)
        F[node, F_DELTA] = 0.0  # delta(s, a) <- 0
        node = following
    G[delta_slot(C[C_TRIAL])] = 0.0  # Delta <- 0
    G[G_PHI] = 1.0  # phi <- 1
    C[C_SWEPT_TRIAL] = C[C_TRIAL]
    C[C_RESCALES] += 1


@njit(cache=True)
def end_trial(Q, F, I, H, G, C):
    """Multi-trial: phi <- 1, N <- N + 1, Delta_N <- 0; traces reset lazily, so O(1)."""
    if C[C_TRIAL] - C[C_SWEPT_TRIAL] >= TRIAL_RING - 1:
        rescale(Q, F, I, H, G, C)  # settle H before the ring slot of its oldest trial is reused
    C[C_TRIAL] += 1
    G[delta_slot(C[C_TRIAL])] = 0.0
    G[G_PHI] = 1.0


@njit(cache=True)
def settle(Q, F, I, H, G, C):
    """Apply every pending update (what q_table() needs); reading Q is not learning, so
    these Local Updates are not counted."""
    for node in range(Q.shape[0]):
        local_update_now(Q, F, I, G, C, node)

