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
- trap 4: membership of H has its own record (its position in H), not visited(s, a).
A SAP leaves H when its true trace is at most trace_floor (default rescale_threshold**2, so
a trace survives about two rescales); trace_floor = 0 drops only traces that are exactly 0.
Per-trial Deltas live in a ring of TRIAL_RING slots; a sweep settles H before a slot is
reused, so no SAP with a trace can refer to an overwritten Delta.

Layout and order, chosen for speed (README, Speed); none changes a result beyond rounding:
- the fields of a SAP sit together (F: alpha, l', delta; I: k and the trial), so a state's
  actions are one run of memory;
- all actions of a state are Local-Updated together, so they share one trial;
- GU line 1's Local Updates of s_{t+1} are finished after line 5 (see carry_four), which
  leaves s_{t+1} current for the next action selection: prepare has nothing to do there;
  with four actions (the mazes) s_{t+1}'s values stay in registers from line 1 to there;
- H is a dense array with each member's position (O(1) insert and delete, and a sweep that
  reads memory in order);
- indices are unsigned and the hot path has no data-dependent branch: whether a state was
  last seen in this trial, or a SAP is already in H, is a coin flip a processor mispredicts.
"""

import numpy as np
from numba import njit

from .common import C_ACTIONS, C_UPDATES, learning_rate

KIND = 2  # this learner's branch in qlambda.loop's kernels

TRIAL_RING = 1024
RATE_TABLE = 4096  # alpha_k for k < RATE_TABLE is looked up: k**beta costs more than a step
DEFAULT_RESCALE_THRESHOLD = 1e-6
U = np.uint64  # an unsigned index needs no negative-index wraparound code
# F and I are one row each, a SAP's fields side by side (see at): F holds alpha_k, l' and
# delta, I the occurrence count k and the trial of the SAP's last Local Update
F_WIDTH, F_ALPHA, F_TRACE, F_DELTA = 3, 0, 1, 2
I_WIDTH, I_VISITS, I_TRIAL = 2, 0, 1
H_LIST, H_POSITION = 0, 1  # H[H_LIST, :length] the members; H[H_POSITION, node] or -1
G_GAMMA, G_GAMMA_LAMBDA, G_PHI, G_THRESHOLD, G_FLOOR, G_ALPHA0, G_BETA, G_RING = range(8)
G_RATES = G_RING + TRIAL_RING  # Delta_M of trial M: G[G_RING + M % TRIAL_RING]
C_REPLACING, C_TRIAL, C_SWEPT_TRIAL, C_SYNCED, C_H_LENGTH = range(2, 7)


def new_state(n_states, n_actions, *, gamma, lam, alpha0, beta, replacing,
              rescale_threshold, trace_floor, **_):
    """The six arrays of qlambda.loop, with the dimensions and types every learner's have
    (the loop's kernels type every learner's branch): F and I are a single row (see at), H
    has a spare member slot (join_history)."""
    n_saps = n_states * n_actions
    F = np.zeros((1, F_WIDTH * n_saps))
    F[0, F_ALPHA::F_WIDTH] = alpha0
    H = np.zeros((2, n_saps + 1), dtype=np.int64)
    H[H_POSITION, :] = -1
    G = np.array([gamma, gamma * lam, 1.0, rescale_threshold, trace_floor, alpha0, beta]
                 + [0.0] * (TRIAL_RING + RATE_TABLE))
    fill_rates(G, alpha0, beta)
    C = np.array([n_actions, 0, int(replacing), 0, 0, -1, 0], dtype=np.int64)
    return np.zeros(n_saps), F, np.zeros((1, I_WIDTH * n_saps), dtype=np.int64), H, G, C


@njit(cache=True)
def fill_rates(G, alpha0, beta):
    """The table of alpha_k, computed by learning_rate itself, so a lookup is bit-identical."""
    for k in range(1, RATE_TABLE):
        G[G_RATES + k] = learning_rate(alpha0, beta, k)


@njit(cache=True, inline="always")
def rate(G, k):
    """alpha_k = alpha0 / k**beta."""
    if k < U(RATE_TABLE):
        return G[U(G_RATES) + k]
    return learning_rate(G[G_ALPHA0], G[G_BETA], k)


@njit(cache=True, inline="always")
def at(node, field):
    """Where a SAP's float field is in F's one row: a constant stride, so the index is one
    multiply-add (a row per SAP would cost a multiplication by a stride read from memory)."""
    return U(F_WIDTH) * node + U(field)


@njit(cache=True, inline="always")
def int_at(node, field):
    """Where a SAP's int field is in I's one row."""
    return U(I_WIDTH) * node + U(field)


@njit(cache=True, inline="always")
def delta_slot(trial):
    return U(G_RING) + (U(trial) & U(TRIAL_RING - 1))


@njit(cache=True, inline="always")
def pending(Q, F, node, delta_then):
    """LU line 1, not yet stored: Q(s, a) + alpha_k (Delta_M - delta(s, a)) l'(s, a), then
    alpha_k l'(s, a) and l'(s, a)."""
    trace = F[0, at(node, F_TRACE)]
    rate_trace = F[0, at(node, F_ALPHA)] * trace
    return Q[node] + rate_trace * (delta_then - F[0, at(node, F_DELTA)]), rate_trace, trace


@njit(cache=True, inline="always")
def brought_up(F, I, node, trace, keep, delta_now, now):
    """The rest of a Local Update: a trace of an earlier trial ended with it (keep = 0);
    LU line 2: delta(s, a) <- Delta; the SAP is now of this trial."""
    F[0, at(node, F_TRACE)] = trace * keep
    F[0, at(node, F_DELTA)] = delta_now
    I[0, int_at(node, I_TRIAL)] = now


@njit(cache=True, inline="always")
def trial_of(I, C, base):
    """The trial of state s (the trial of its first SAP, base) and 1.0 if it is now, else 0.0."""
    last = I[0, int_at(base, I_TRIAL)]
    return last, np.float64(last == C[C_TRIAL])


@njit(cache=True, inline="always")
def local_update_state(Q, F, I, G, C, s):
    """Local Update(s, a) for every action a of s, with the current trial's Delta."""
    n_actions = U(C[C_ACTIONS])
    base = U(s) * n_actions
    last, keep = trial_of(I, C, base)
    delta_then = G[delta_slot(last)]  # Delta_M of s's trial M (= Delta if M is now)
    delta_now = G[delta_slot(C[C_TRIAL])]
    for node in range(base, base + n_actions):
        Q[node], _, trace = pending(Q, F, U(node), delta_then)  # LU line 1
        brought_up(F, I, U(node), trace, keep, delta_now, C[C_TRIAL])  # LU line 2


@njit(cache=True, inline="always")
def local_update_current(Q, F, node, delta_now):
    """Local Update(s, a) of one SAP whose state is already in the current trial."""
    # LU line 1: Q(s, a) += alpha_k(s, a) (Delta - delta(s, a)) l'(s, a)
    Q[node] = pending(Q, F, node, delta_now)[0]
    F[0, at(node, F_DELTA)] = delta_now  # LU line 2: delta(s, a) <- Delta


@njit(cache=True, inline="always")
def prepare(Q, F, I, H, G, C, s):
    """Local Update every action of s: before an action is selected there, or V(s) is read.

    The state the last Global Update led to is already current (see carry_four), so nothing is
    done there; its Local Updates were performed and counted in that update.
    """
    if s == C[C_SYNCED]:
        return
    local_update_state(Q, F, I, G, C, s)
    C[C_UPDATES] += C[C_ACTIONS]


@njit(cache=True, inline="always")
def value(Q, base, n_actions):
    """V(s) = max_a Q(s, a), s's actions at base."""
    if n_actions == U(4):
        return max(max(Q[base], Q[base + U(1)]), max(Q[base + U(2)], Q[base + U(3)]))
    v = Q[base]
    for node in range(base + U(1), base + n_actions):
        v = max(v, Q[node])
    return v


@njit(cache=True, inline="always")
def step_error(G, target, v_s, phi, slot):
    """GU lines 3 and 5, given the target r_t + gamma V(s_{t+1}): e_t phi_t and the new Delta."""
    e_phi = (target - v_s) * phi  # GU line 3: e_t = r + gamma V(s_{t+1}) - V(s_t), times phi_t
    delta_now = G[slot] + e_phi
    G[slot] = delta_now  # GU line 5: Delta += e_t phi_t
    return e_phi, delta_now


@njit(cache=True, inline="always")
def carry_four(Q, F, I, G, C, s_next, r, v_s, phi, slot):
    """GU line 1 for a state with four actions (the mazes) with the values in registers,
    then lines 2-5, then the Local Updates of s_{t+1} carried on to the new Delta: since line
    1, Delta - delta(s_{t+1}, a) is exactly e_t phi_t, so s_{t+1} is current afterwards."""
    base = U(4) * s_next
    last, keep = trial_of(I, C, base)
    delta_then = G[delta_slot(last)]
    # GU line 1: Local Update(s_{t+1}, a) for all a (LU line 1, stored below)
    q0, m0, l0 = pending(Q, F, base, delta_then)
    q1, m1, l1 = pending(Q, F, base + U(1), delta_then)
    q2, m2, l2 = pending(Q, F, base + U(2), delta_then)
    q3, m3, l3 = pending(Q, F, base + U(3), delta_then)
    target = r + G[G_GAMMA] * max(max(q0, q1), max(q2, q3))  # r_t + gamma V(s_{t+1})
    e_phi, delta_now = step_error(G, target, v_s, phi, slot)
    carried = keep * e_phi  # a trace of an earlier trial ended with it: nothing to carry
    now = C[C_TRIAL]  # read once: the stores below might alias C, for all the compiler knows
    Q[base] = q0 + m0 * carried
    Q[base + U(1)] = q1 + m1 * carried
    Q[base + U(2)] = q2 + m2 * carried
    Q[base + U(3)] = q3 + m3 * carried
    brought_up(F, I, base, l0, keep, delta_now, now)
    brought_up(F, I, base + U(1), l1, keep, delta_now, now)
    brought_up(F, I, base + U(2), l2, keep, delta_now, now)
    brought_up(F, I, base + U(3), l3, keep, delta_now, now)
    return target, delta_now


@njit(cache=True, inline="always")
def carry_any(Q, F, I, G, C, s_next, r, v_s, phi, slot):
    """carry_four for any number of actions, through memory."""
    n_actions = U(C[C_ACTIONS])
    base = n_actions * s_next
    last, keep = trial_of(I, C, base)
    delta_then = G[delta_slot(last)]
    for node in range(base, base + n_actions):
        Q[node] = pending(Q, F, U(node), delta_then)[0]  # GU line 1 (LU line 1)
    target = r + G[G_GAMMA] * value(Q, base, n_actions)  # r_t + gamma V(s_{t+1})
    e_phi, delta_now = step_error(G, target, v_s, phi, slot)
    for node in range(base, base + n_actions):
        trace = F[0, at(node, F_TRACE)]
        Q[node] += F[0, at(node, F_ALPHA)] * trace * (keep * e_phi)
        brought_up(F, I, U(node), trace, keep, delta_now, C[C_TRIAL])
    return target, delta_now


@njit(cache=True, inline="always")
def update(Q, F, I, H, G, C, s, a, r, s_next, terminal):
    """Global Update(s_t, a_t, r_t, s_{t+1}); Q(s_t, .) must be current (call prepare first)."""
    n_actions = U(C[C_ACTIONS])
    base = U(s) * n_actions
    current = base + U(a)
    q_sa = Q[current]
    v_s = value(Q, base, n_actions)  # V(s_t)
    phi = G[G_PHI] * G[G_GAMMA_LAMBDA]  # GU line 4: phi_t = gamma lambda phi_{t-1}
    G[G_PHI] = phi
    slot = delta_slot(C[C_TRIAL])
    if terminal:  # no bootstrap from the goal: V(s_{t+1}) counts as 0, nothing to update
        target = r
        delta_now = step_error(G, target, v_s, phi, slot)[1]
        C[C_SYNCED] = -1
    else:
        if n_actions == U(4):
            target, delta_now = carry_four(Q, F, I, G, C, U(s_next), r, v_s, phi, slot)
        else:
            target, delta_now = carry_any(Q, F, I, G, C, U(s_next), r, v_s, phi, slot)
        C[C_SYNCED] = s_next
    e_prime = target - q_sa  # GU line 2: e'_t = r_t + gamma V(s_{t+1}) - Q(s_t, a_t)
    local_update_current(Q, F, current, delta_now)  # GU line 6: Local Update(s_t, a_t)
    visits = I[0, int_at(current, I_VISITS)] + 1
    I[0, int_at(current, I_VISITS)] = visits
    alpha = rate(G, U(visits))
    F[0, at(current, F_ALPHA)] = alpha
    Q[current] += alpha * e_prime  # GU line 7: Q(s_t, a_t) += alpha_k e'_t
    # lines 6 and 7, and line 1 with its carried-on Local Updates
    C[C_UPDATES] += 2 if terminal else 2 + 2 * C[C_ACTIONS]
    if C[C_REPLACING]:
        replace_traces(Q, F, C, U(s), current, delta_now, phi)
    else:
        F[0, at(current, F_TRACE)] += 1.0 / phi  # GU line 8: l'(s_t, a_t) += 1/phi_t
    join_history(H, C, current)
    if phi < G[G_THRESHOLD]:  # addendum: phi_t < epsilon_m (trap 1: not 1e-16)
        rescale(Q, F, I, H, G, C)
    if terminal:
        end_trial(Q, F, I, H, G, C)


@njit(cache=True, inline="always")
def replace_traces(Q, F, C, s, current, delta_now, phi):
    """GU line 8, replacing: l'(s_t, .) <- 0, l'(s_t, a_t) <- 1/phi_t; first let the other
    actions collect this step's e_t phi_t, or it is lost (trap 3)."""
    n_actions = U(C[C_ACTIONS])
    for node in range(s * n_actions, (s + U(1)) * n_actions):
        if U(node) != current:
            local_update_current(Q, F, U(node), delta_now)
        F[0, at(node, F_TRACE)] = 0.0
    C[C_UPDATES] += C[C_ACTIONS] - 1
    F[0, at(current, F_TRACE)] = 1.0 / phi


@njit(cache=True, inline="always")
def join_history(H, C, node):
    """Addendum: (s_t, a_t) joins H unless it is in it, by its own record (trap 4). Written
    without a branch: the member slot past the end is always written (hence the spare slot)."""
    length = C[C_H_LENGTH]
    position = H[H_POSITION, node]
    joins = position < 0
    H[H_LIST, U(length)] = node
    H[H_POSITION, node] = length if joins else position
    C[C_H_LENGTH] = length + np.int64(joins)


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
    for i in range(U(length)):
        node = U(H[H_LIST, i])
        last = I[0, int_at(node, I_TRIAL)]
        Q[node], _, trace = pending(Q, F, node, G[delta_slot(last)])  # Local Update (LU line 1)
        scaled_trace = trace * phi  # l'(s, a) <- l'(s, a) phi
        live = (scaled_trace > floor) & (last == now)  # a negligible or ended trace leaves H
        F[0, at(node, F_TRACE)] = scaled_trace if live else 0.0
        F[0, at(node, F_DELTA)] = 0.0  # delta(s, a) <- 0 (irrelevant once the trace is 0)
        H[H_LIST, U(kept)] = node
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
        local_update_state(Q, F, I, G, C, s)
