"""Fast Q(lambda) with the paper's eager rescale: the history list H and its sweeps
(rescale="sweep"; learners/fast.py makes the rescale lazy and is the default). Its sweeps
are the spikes of the paper's Figure 2 (jobs.figure2). The helpers it shares with fast.py
(the B and A layout, Local Update, the carry of s_{t+1}'s values, alpha_k) are fast.py's.

Globals: phi_t = (gamma lambda)^t and Delta = sum_i e_i phi_i, one Delta per trial so that
ending a trial is O(1) (amortised: see settle_ended_trials). Per SAP the paper keeps
Q(s, a), alpha_k(s, a), a scaled trace l'(s, a) (true trace l = phi_t l') and delta(s, a),
the Delta it was last brought up to; and its trial, the paper's visited(s, a) of the
multi-trial section.

Stored here in place of Q(s, a) and delta(s, a): the anchor B = Q - alpha_k l' delta and the
slope A = alpha_k l'. A Local Update leaves both as they are (LU line 1 adds A (Delta -
delta) to Q, LU line 2 sets delta to Delta), so the current Q(s, a) is B + A Delta_M, Delta_M
the Delta of the SAP's trial: a Local Update is that one multiply-add and stores nothing.
B and A change only where alpha_k or l' does: at GU lines 7-8, for (s_t, a_t) with its new
value, and where traces end or are rescaled (join_trial, replace_traces, rescale), with each
value kept.
Q holds the values of the state an action is selected in (see prepare and carry_four).

Deviations from the printed pseudo-code, each needed for exactness (NOTES.md, section 2):
- trap 1: rescale when phi < rescale_threshold (default 1e-6, chosen by measurement, see
  the README), not at the printed 1e-16;
- trap 3: replacing traces Local-Update every action of s_t before zeroing them;
- trap 4: membership of H has its own record (its position in H, counted from the
  trial's origin), not visited(s, a).
A SAP leaves H when its true trace is at most trace_floor (default rescale_threshold**2, so
a trace survives about two rescales); trace_floor = 0 drops only traces that are exactly 0.
H holds SAPs of the current trial only: end_trial empties it (the traces of the trial ended
with it, and their states settle when next updated, join_trial).
Per-trial Deltas live in a ring of TRIAL_RING slots; every TRIAL_RING - 1 trials the states
last seen in earlier trials are settled (settle_ended_trials), so no SAP can refer to an
overwritten Delta.

Layout and order, chosen for speed (README, Speed); none changes a result beyond rounding:
- B and A, not Q and delta: reading a SAP is two loads and a multiply-add, and GU line 1
  stores nothing (with Q and delta it stored four fields of each action of s_{t+1});
- a SAP's B and A sit together (fast's layout), so a state's actions are one run of memory
  (its l' are another, in a block of F after them; I holds k and the trial side by side);
  all actions of a state share one trial (join_trial);
- s_{t+1}'s values after line 5 are written as P + R V(s_{t+1}) (carry_four): one
  multiply-add between V(s_{t+1}) and the next action selection, which reads them;
- multiply-adds rounded once (fma), so a Local Update is one instruction;
- H is a dense array with each member's position (O(1) insert and delete, and a sweep that
  reads memory in order); positions count from an origin that end_trial moves past every
  position recorded so far, so emptying H is O(1) and a sweep has no trial to test;
- indices are unsigned and the hot path has one data-dependent branch, join_trial's, taken
  on a state's first update in a trial: whether s_{t+1} was last seen in this trial, or a
  SAP is already in H, is a coin flip a processor mispredicts, so those are selects.
"""

import numpy as np

from ..jit import compiled, inlined
from . import fast
from .common import C_ACTIONS, C_UPDATES
from .fast import (
    F_ANCHOR,
    F_SLOPE,
    F_WIDTH,
    G_RATIOS,
    RATE_TABLE,
    U,
    anchor,
    at,
    carry_values,
    fill_rates,
    fma,
    local_update,
    rate,
    value,
)

TRIAL_RING = 1024
I_WIDTH, I_VISITS, I_TRIAL = 2, 0, 1  # I: the occurrence count k and the trial of the SAP's
# state, side by side (int_at)
H_LIST, H_POSITION = 0, 1  # H[H_LIST, :length] the members; H[H_POSITION, node] a member's
# origin + position, below the origin for a SAP not in H (-1, or a record of an earlier trial)
G_GAMMA, G_GAMMA_LAMBDA, G_PHI, G_THRESHOLD, G_FLOOR = range(5)  # G_ALPHA0, G_BETA: fast's
G_RING = 7  # Delta_M of trial M: G[G_RING + M % TRIAL_RING]; alpha_k where fast has them
C_REPLACING, C_TRIAL, C_SYNCED, C_H_LENGTH, C_H_ORIGIN, C_TRACES = range(2, 8)
# F: fast's B and A of every SAP (fast.at), then the l' of every SAP from C[C_TRACES] on


def new_state(n_states, n_actions, *, gamma, lam, alpha0, beta, replacing,
              rescale_threshold, trace_floor, **_):
    """The six state arrays (learners/common.py): F and I are a single row (see fast.at),
    H has a spare member slot (join_history)."""
    if trace_floor is None:  # the default: a trace survives about two rescales
        trace_floor = rescale_threshold**2
    n_saps = n_states * n_actions
    F = np.zeros((1, (F_WIDTH + 1) * n_saps))
    H = np.zeros((2, n_saps + 1), dtype=np.int64)
    H[H_POSITION, :] = -1
    G = np.zeros(G_RATIOS + RATE_TABLE)  # fast's alpha_k tables after the ring
    G[:G_RING] = gamma, gamma * lam, 1.0, rescale_threshold, trace_floor, alpha0, beta
    fill_rates(G, alpha0, beta)
    C = np.array([n_actions, 0, int(replacing), 0, -1, 0, 0, F_WIDTH * n_saps],
                 dtype=np.int64)
    return np.zeros(n_saps), F, np.zeros((1, I_WIDTH * n_saps), dtype=np.int64), H, G, C


@inlined
def int_at(node, field):
    """Where a SAP's int field is in I's one row."""
    return U(I_WIDTH) * node + U(field)


@inlined
def trace_at(C, node):
    """Where a SAP's l' is in F's one row."""
    return U(C[C_TRACES]) + node


@inlined
def end_trace(F, C, node, delta):
    """fast.end_trace, and l' <- 0."""
    fast.end_trace(F, node, delta)
    F[0, trace_at(C, node)] = 0.0


@inlined
def replace_traces(F, C, s, current, delta_now, phi):
    """fast.replace_traces with this layout's l'."""
    n_actions = U(C[C_ACTIONS])
    for node in range(s * n_actions, (s + U(1)) * n_actions):
        if U(node) != current:
            end_trace(F, C, U(node), delta_now)  # LU lines 1-2, then l' <- 0
    C[C_UPDATES] += C[C_ACTIONS] - 1
    return 1.0 / phi


@inlined
def delta_slot(trial):
    return U(G_RING) + (U(trial) & U(TRIAL_RING - 1))


@inlined
def delta_of_state(I, G, base):
    """Delta_M of the trial M of the state whose first SAP is base."""
    return G[delta_slot(I[0, int_at(base, I_TRIAL)])]


@inlined
def evaluate_state(Q, F, I, G, C, s):
    """Q(s, a) for every action a of s, Local-Updated, into Q."""
    n_actions = U(C[C_ACTIONS])
    base = U(s) * n_actions
    delta = delta_of_state(I, G, base)
    for node in range(base, base + n_actions):
        Q[node] = local_update(F, U(node), delta)  # LU lines 1-2


@inlined
def join_trial(F, I, G, C, s):
    """Multi-trial, before (s_t, a_t) is updated: if s was last seen in an earlier trial, its
    traces ended with that trial. Each action's B takes its final value (LU line 1 with that
    trial's Delta), A and l' become 0, and s is of this trial."""
    n_actions = U(C[C_ACTIONS])
    base = U(s) * n_actions
    now = C[C_TRIAL]
    if I[0, int_at(base, I_TRIAL)] == now:
        return
    delta_then = delta_of_state(I, G, base)
    for node in range(base, base + n_actions):
        end_trace(F, C, U(node), delta_then)
        I[0, int_at(U(node), I_TRIAL)] = now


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
def step_error(G, target, v_s, phi, slot):
    """GU lines 3 and 5, given the target r_t + gamma V(s_{t+1}): the new Delta."""
    e_phi = (target - v_s) * phi  # GU line 3: e_t = r + gamma V(s_{t+1}) - V(s_t), times phi_t
    delta_now = G[slot] + e_phi
    G[slot] = delta_now  # GU line 5: Delta += e_t phi_t
    return delta_now


@inlined
def carry_four(Q, F, I, G, C, s_next, r, v_s, phi, slot):
    """GU lines 1-5 for a state with four actions (fast.carry_values): a state of an earlier
    trial takes none of e_t phi_t (its traces ended). Returns r_t + gamma V(s_{t+1}) and the
    new Delta."""
    base = U(4) * s_next
    last = I[0, int_at(base, I_TRIAL)]
    keep = np.float64(last == C[C_TRIAL])
    target = carry_values(Q, F, base, G[delta_slot(last)], keep, r, v_s, phi, G[G_GAMMA])
    return target, step_error(G, target, v_s, phi, slot)

@inlined
def carry_any(Q, F, I, G, C, s_next, r, v_s, phi, slot):
    """carry_four for any number of actions, through memory."""
    n_actions = U(C[C_ACTIONS])
    base = n_actions * s_next
    last = I[0, int_at(base, I_TRIAL)]
    delta_then = G[delta_slot(last)]
    for node in range(base, base + n_actions):
        Q[node] = local_update(F, U(node), delta_then)  # GU line 1 (LU lines 1-2)
    target = fma(G[G_GAMMA], value(Q, base, n_actions), r)  # r_t + gamma V(s_{t+1})
    delta_now = step_error(G, target, v_s, phi, slot)
    delta_next = delta_now if last == C[C_TRIAL] else delta_then  # s_{t+1}'s Delta now
    for node in range(base, base + n_actions):
        Q[node] = local_update(F, U(node), delta_next)
    return target, delta_now


@inlined
def update(Q, F, I, H, G, C, s, a, r, s_next, terminal):
    """Global Update(s_t, a_t, r_t, s_{t+1}); Q(s_t, .) must be current (call prepare first)."""
    n_actions = U(C[C_ACTIONS])
    base = U(s) * n_actions
    current = base + U(a)
    join_trial(F, I, G, C, U(s))
    q_sa = Q[current]
    v_s = value(Q, base, n_actions)  # V(s_t)
    phi = G[G_PHI] * G[G_GAMMA_LAMBDA]  # GU line 4: phi_t = gamma lambda phi_{t-1}
    G[G_PHI] = phi
    slot = delta_slot(C[C_TRIAL])
    if terminal:  # no bootstrap from the goal: V(s_{t+1}) counts as 0, nothing to update
        target = r
        delta_now = step_error(G, target, v_s, phi, slot)
        C[C_SYNCED] = -1
    else:
        if n_actions == U(4):
            target, delta_now = carry_four(Q, F, I, G, C, U(s_next), r, v_s, phi, slot)
        else:
            target, delta_now = carry_any(Q, F, I, G, C, U(s_next), r, v_s, phi, slot)
        C[C_SYNCED] = s_next
    e_prime = target - q_sa  # GU line 2: e'_t = r_t + gamma V(s_{t+1}) - Q(s_t, a_t)
    q_line6 = local_update(F, current, delta_now)  # GU line 6: Local Update(s_t, a_t)
    visits = I[0, int_at(current, I_VISITS)] + 1
    I[0, int_at(current, I_VISITS)] = visits
    alpha = rate(G, U(visits))
    q_new = fma(alpha, e_prime, q_line6)  # GU line 7: Q(s_t, a_t) += alpha_k e'_t
    Q[current] = q_new  # s_t may be s_{t+1}, selected from next
    # lines 6 and 7, and line 1 with its carried-on Local Updates
    C[C_UPDATES] += 2 if terminal else 2 + 2 * C[C_ACTIONS]
    if C[C_REPLACING]:
        trace = replace_traces(F, C, U(s), current, delta_now, phi)
    else:
        trace = F[0, trace_at(C, current)] + 1.0 / phi  # GU line 8: l'(s_t, a_t) += 1/phi_t
    F[0, trace_at(C, current)] = trace
    anchor(F, current, q_new, alpha * trace, delta_now)  # the new alpha_k l', and LU line 2
    join_history(H, C, current)
    if phi < G[G_THRESHOLD]:  # addendum: phi_t < epsilon_m (trap 1: not 1e-16)
        rescale(Q, F, I, H, G, C)
    if terminal:
        end_trial(Q, F, I, H, G, C)


@inlined
def join_history(H, C, node):
    """Addendum: (s_t, a_t) joins H unless it is in it, by its own record (trap 4): its
    position plus the trial's origin, so a record below the origin is not a member (it left
    H, or its trial ended). Written without a branch: the member slot past the end is always
    written (hence the spare slot)."""
    length = C[C_H_LENGTH]
    origin = C[C_H_ORIGIN]
    position = H[H_POSITION, node]
    joins = position < origin
    H[H_LIST, U(length)] = node
    H[H_POSITION, node] = origin + length if joins else position
    C[C_H_LENGTH] = length + np.int64(joins)


@compiled
def rescale(Q, F, I, H, G, C):
    """The machine-precision addendum: fold phi into every live l', restart Delta and phi.

    The products phi l' (the true traces) are unchanged; traces at most trace_floor leave H.
    Every member of H is of this trial (end_trial empties it). Without branches, and
    compacting H in the same pass.
    """
    phi, floor = G[G_PHI], G[G_FLOOR]
    slot = delta_slot(C[C_TRIAL])
    delta_now = G[slot]
    length = C[C_H_LENGTH]
    origin = C[C_H_ORIGIN]
    kept = 0
    for i in range(U(length)):
        node = U(H[H_LIST, i])
        q_value = local_update(F, node, delta_now)  # Local Update (LU lines 1-2)
        scaled_trace = F[0, trace_at(C, node)] * phi  # l'(s, a) <- l'(s, a) phi
        live = scaled_trace > floor  # a negligible trace leaves H
        F[0, trace_at(C, node)] = scaled_trace if live else 0.0
        F[0, at(node, F_SLOPE)] = F[0, at(node, F_SLOPE)] * phi if live else 0.0
        F[0, at(node, F_ANCHOR)] = q_value  # delta(s, a) <- Delta <- 0: B = Q
        H[H_LIST, U(kept)] = node
        H[H_POSITION, node] = origin + kept if live else -1
        kept += np.int64(live)
    C[C_H_LENGTH] = kept
    C[C_UPDATES] += length
    G[slot] = 0.0  # Delta <- 0
    G[G_PHI] = 1.0  # phi <- 1


@compiled
def end_trial(Q, F, I, H, G, C):
    """Multi-trial: phi <- 1, N <- N + 1, Delta_N <- 0; traces reset lazily (join_trial) and
    H emptied, so O(1), except once every TRIAL_RING - 1 trials (settle_ended_trials)."""
    if C[C_TRIAL] % (TRIAL_RING - 1) == 0:  # then no state is of a trial whose ring slot
        settle_ended_trials(F, I, G, C)  # the next TRIAL_RING - 1 trials reuse
    C[C_H_ORIGIN] += H.shape[1]  # every position recorded so far is below it: H is empty
    C[C_H_LENGTH] = 0
    C[C_TRIAL] += 1
    G[delta_slot(C[C_TRIAL])] = 0.0
    G[G_PHI] = 1.0
    C[C_SYNCED] = -1


@compiled
def settle_ended_trials(F, I, G, C):
    """Every state last seen in an earlier trial takes its final values (join_trial), so no
    SAP refers to an earlier trial's Delta any more: once every TRIAL_RING - 1 trials."""
    for s in range(U(I.shape[1]) // (U(I_WIDTH) * U(C[C_ACTIONS]))):
        join_trial(F, I, G, C, U(s))


@compiled
def settle(Q, F, I, H, G, C):
    """Every Q-value with its pending updates applied, into Q (what q_table() needs); reading
    Q is not learning, so these Local Updates are not counted. The state the last Global
    Update led to is in Q already (prepare)."""
    for s in range(Q.shape[0] // C[C_ACTIONS]):
        if s != C[C_SYNCED]:
            evaluate_state(Q, F, I, G, C, s)
