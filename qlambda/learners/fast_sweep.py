"""Fast Q(lambda) with the paper's eager rescale: the history list H and its sweeps
(rescale="sweep"; learners/fast.py makes the rescale lazy and is the default). Its sweeps
are the spikes of the paper's Figure 2 (jobs.figure2). What it shares with fast.py (the B
and A layout, alpha_k, Local Update, the carry of s_{t+1}'s values, and the skeleton of
prepare, Global Update and settle) is learners/fast_common.py; this module supplies the
trials and H. The paper's lines in the paper's order are learners/fast_reference.py.

Globals: phi_t = (gamma lambda)^t and Delta = sum_i e_i phi_i, one Delta per trial so that
ending a trial is O(1) (amortised: see settle_ended_trials). Per SAP the paper keeps
Q(s, a), alpha_k(s, a), a scaled trace l'(s, a) (true trace l = phi_t l') and delta(s, a),
the Delta it was last brought up to; and its trial, the paper's visited(s, a) of the
multi-trial section.

Stored in place of Q(s, a) and delta(s, a): the anchor B = Q - alpha_k l' delta and the slope
A = alpha_k l' (fast_common.py), so the current Q(s, a) is B + A Delta_M, Delta_M the Delta of
the SAP's trial; l' is stored too (the rescale scales it and tests it against the floor).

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
- s_{t+1}'s values after line 5 are written as P + R V(s_{t+1}) (fast_common.carry_values):
  one multiply-add between V(s_{t+1}) and the next action selection, which reads them;
- multiply-adds rounded once (fma), so a Local Update is one instruction;
- H is a dense array with each member's position (O(1) insert and delete, and a sweep that
  reads memory in order); positions count from an origin that end_trial moves past every
  position recorded so far, so emptying H is O(1) and a sweep has no trial to test;
- indices are unsigned and the hot path has one data-dependent branch, join_trial's, taken
  on a state's first update in a trial: whether s_{t+1} was last seen in this trial, or a
  SAP is already in H, is a coin flip a processor mispredicts, so those are selects.
"""

import sys

import numpy as np

from ..jit import compiled, inlined
from . import fast_common
from .common import C_ACTIONS, C_UPDATES
from .fast_common import C_SYNCED, F_ANCHOR, F_SLOPE, G_FLOOR, G_PHI, U, at, end_slope, local_update

TRIAL_RING = 1024

# The state (fast_common.py's layout, and):
#   F  one row: each SAP's B and A (fast_common.at), then from C[C_TRACES] on each SAP's l'
#   I  int64, one row: each SAP's k (of alpha_k) and the trial of its state, side by side
#      (int_at)
#   H  H[H_LIST, :length] the members; H[H_POSITION, node] a member's origin + position,
#      below the origin for a SAP not in H (-1, or a record of an earlier trial); a spare
#      member slot (join_history)
#   G  after fast_common's: the ring of per-trial Deltas, Delta_M at delta_slot(M)
#   C  after fast_common's: the current trial N, H's length and origin, where the l' start
I_WIDTH, I_VISITS, I_TRIAL = 2, 0, 1
H_LIST, H_POSITION = 0, 1
G_RING = fast_common.G_OWN
C_TRIAL, C_H_LENGTH, C_H_ORIGIN, C_TRACES = range(fast_common.C_OWN, fast_common.C_OWN + 4)


def new_state(n_states, n_actions, *, gamma, lam, alpha0, beta, replacing,
              rescale_threshold, trace_floor, **_):
    """The six state arrays (see above)."""
    if trace_floor is None:  # the default: a trace survives about two rescales
        trace_floor = rescale_threshold**2
    n_saps = n_states * n_actions
    width = fast_common.F_WIDTH
    F = np.zeros((1, (width + 1) * n_saps))
    H = np.zeros((2, n_saps + 1), dtype=np.int64)
    H[H_POSITION, :] = -1
    G = fast_common.new_globals(gamma=gamma, lam=lam, alpha0=alpha0, beta=beta,
                    rescale_threshold=rescale_threshold, floor=trace_floor, own=TRIAL_RING)
    C = fast_common.new_ints(n_actions, replacing, 0, 0, 0, width * n_saps)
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
def delta_slot(trial):
    return U(G_RING) + (U(trial) & U(TRIAL_RING - 1))


@inlined
def delta_of_state(I, G, base):
    """Delta_M of the trial M of the state whose first SAP is base."""
    return G[delta_slot(I[0, int_at(base, I_TRIAL)])]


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


# --- the pieces fast_common.skeleton builds prepare, update and settle from -------------------


@inlined
def state_view(I, G, C, s):
    """The Delta of s's trial, and whether s's SAPs collect later e_t phi_t (1: s is of this
    trial; 0: its traces ended with its trial)."""
    last = I[0, int_at(U(s) * U(C[C_ACTIONS]), I_TRIAL)]
    return G[delta_slot(last)], np.float64(last == C[C_TRIAL])


@inlined
def delta_index(C):
    return delta_slot(C[C_TRIAL])


join = join_trial


@inlined
def visits_at(node):
    return int_at(node, I_VISITS)


@inlined
def end_trace(F, C, node, delta):
    """A trace ends with its value kept (fast_common.end_slope), and l' <- 0."""
    end_slope(F, node, delta)
    F[0, trace_at(C, node)] = 0.0


@inlined
def replaced_slope(F, C, node, alpha, phi):
    """GU line 8, replacing: l'(s_t, a_t) <- 1/phi_t; returns A = alpha_k l'."""
    trace = 1.0 / phi
    F[0, trace_at(C, node)] = trace
    return alpha * trace


@inlined
def accumulated_slope(F, G, C, node, visits, alpha, phi):
    """GU line 8, accumulating: l'(s_t, a_t) += 1/phi_t; returns A = alpha_k l'."""
    trace = F[0, trace_at(C, node)] + 1.0 / phi
    F[0, trace_at(C, node)] = trace
    return alpha * trace


@inlined
def remember(H, C, node):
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
def rescale(Q, F, I, H, G, C, phi):
    """The machine-precision addendum: fold phi into every live l', restart Delta and phi.

    The products phi l' (the true traces) are unchanged; traces at most trace_floor leave H.
    Every member of H is of this trial (end_trial empties it). Without branches, and
    compacting H in the same pass.
    """
    floor = G[G_FLOOR]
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


prepare, update, settle = fast_common.skeleton(sys.modules[__name__])
