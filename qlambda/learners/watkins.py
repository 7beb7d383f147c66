"""Fast Watkins Q(lambda) (Watkins 1989; Sutton & Barto 1998, Fig. 7.14) made lazy with Fast
Q(lambda)'s machinery, O(|A|) a step, exact.

delta_t = r_t + gamma V(s_{t+1}) - Q(s_t, a_t) (r_t - Q(s_t, a_t) at a trial's end), and
every SAP moves by alpha_k(s, a) l(s, a) delta_t, the current SAP's trace incremented first
(accumulating) or set to 1 with its state's other actions' zeroed (replacing).

The cut, the rule: after the update of step t, if a_{t+1} is not greedy in s_{t+1}, every
trace is set to 0. a_{t+1} is greedy when Q(s_{t+1}, a_{t+1}) >= max_b Q(s_{t+1}, b) - TIE
max_b |Q(s_{t+1}, b)| (TIE = 1e-9), the values read before the update of step t (those the
selection of a_{t+1} saw): an action tied for the maximum counts as greedy, so an
exploratory draw that happens to pick a maximum does not cut. "Tied" is to 1e-9 relative,
not bit for bit: the lazy values B + A Delta carry rounding of order 1e-12 relative, and the
textbook's exact ties (a maze's -1 rewards make many: two actions each tried once) must
stay ties, or the lazy learner would cut where the dense one does not. The dense reference
(naive_sarsa.py) uses the same rule.

A cut is O(1): the epoch closes with factor 0, as at a trial's end (lazy_td.py step 6),
without a terminal; the SAP just updated keeps its value and loses its trace like every
other. The loop selects a_{t+1} before the update (loop.py, NEEDS_NEXT_ACTION). The dense
reference is learners/naive_sarsa.py with watkins=True.

The cut without a branch (four_actions_step: four actions, not a trial's end; lazy_td's
step elsewhere). Whether a_{t+1} is greedy is a coin flip to the branch predictor at high
exploration (a cut every 2.7 steps at 0.5), and a mispredicted cut threw away the next step's
work already under way: 25-30 ns a cut (docs/performance.md). So, while only the current
epoch is live (no rescale since the last cut: 88% of the bench's steps at lambda 0.5, 99.8%
at 0.95), the cut is arithmetic on kept = 1 (greedy) or 0: the epoch's (c, g) stay (0, 1) or
become (Delta, 0), Delta and phi go on or become 0 and 1, the epoch number moves by
1 - kept, and the next epoch's ring slot is made ready every step. The join of s_t is taken
every step without its branch as well (one of the current epoch joins with c = 0, g = 1: no
bit changes), since whether s_t needs one follows the last cut. After a rescale, a cut must
close the older epochs too (close_epoch), behind a branch: there cuts are rare, so it is
predicted. Every figure is lazy_td's step's, bit for bit (tests/test_watkins_step.py).

s_{t+1}'s values are read from Q when prepare left them there (the whole-run loop prepares
s_{t+1} for the selection of a_{t+1}), not recomputed: the same bits, as s_t's join, which
comes between, leaves them as they are (it moves a value's rounding only for a state of an
older live epoch, and then s_{t+1} = s_t is recomputed).
"""

import numpy as np

from ..jit import inlined
from .common import C_ACTIONS, C_UPDATES
from .fast import (
    C_EPOCH,
    C_LIVE,
    EPOCH_RING,
    G_DELTA,
    close_epoch,
    delta_seen,
    epoch_at,
    evaluate_state,
    ring_at,
    settle_epochs,
)
from .fast_common import (
    C_REPLACING,
    C_SYNCED,
    F_ANCHOR,
    F_SLOPE,
    G_GAMMA,
    G_GAMMA_LAMBDA,
    G_PHI,
    G_THRESHOLD,
    U,
    anchor,
    at,
    end_slope,
    fma,
    local_update,
    rate,
    rate_ratio,
)
from .lazy_td import C_PENDING, NEEDS_NEXT_ACTION, TIE, WATKINS, new_state, settle, td_update

__all__ = ["C_PENDING", "NEEDS_NEXT_ACTION", "new_state", "prepare", "settle", "update"]


@inlined
def prepare(Q, F, I, H, G, C, s):
    """s's current values into Q, for the selection of an action there (not counted: the
    update counts the reads of s_{t+1}); they stay current until the next update, which
    reads them if s is its s_{t+1} (C_SYNCED; settle skips s likewise)."""
    evaluate_state(Q, F, I, G, C, s)
    C[C_SYNCED] = s


@inlined
def update(Q, F, I, H, G, C, s, a, r, s_next, terminal, a_next):
    synced = C[C_SYNCED]
    C[C_SYNCED] = -1  # the update changes values
    if terminal or C[C_ACTIONS] != 4:  # a trial's end (rare), or not a maze
        td_update(Q, F, I, H, G, C, s, a, r, s_next, terminal, a_next, WATKINS)
    else:
        four_actions_step(Q, F, I, G, C, s, a, r, s_next, a_next, synced)


@inlined
def join_without_branch(F, I, G, C, s, now):
    """join_epoch(s) for four actions, taken whether or not s is of an earlier epoch (one of
    the current epoch has c = 0, g = 1: no bit changes); returns the Local Updates it counts
    (join_epoch's)."""
    base = U(s) * U(4)
    where = epoch_at(C, s)
    then = I[0, where]
    slot = ring_at(then)
    collected, factor = G[slot], G[slot + U(1)]
    b0, a0 = F[0, at(base, F_ANCHOR)], F[0, at(base, F_SLOPE)]
    b1, a1 = F[0, at(base + U(1), F_ANCHOR)], F[0, at(base + U(1), F_SLOPE)]
    b2, a2 = F[0, at(base + U(2), F_ANCHOR)], F[0, at(base + U(2), F_SLOPE)]
    b3, a3 = F[0, at(base + U(3), F_ANCHOR)], F[0, at(base + U(3), F_SLOPE)]
    F[0, at(base, F_ANCHOR)], F[0, at(base, F_SLOPE)] = fma(a0, collected, b0), a0 * factor
    F[0, at(base + U(1), F_ANCHOR)] = fma(a1, collected, b1)
    F[0, at(base + U(1), F_SLOPE)] = a1 * factor
    F[0, at(base + U(2), F_ANCHOR)] = fma(a2, collected, b2)
    F[0, at(base + U(2), F_SLOPE)] = a2 * factor
    F[0, at(base + U(3), F_ANCHOR)] = fma(a3, collected, b3)
    F[0, at(base + U(3), F_SLOPE)] = a3 * factor
    I[0, where] = np.int32(now)
    return np.int64(4) * np.int64(then != np.int32(now))


@inlined
def next_values(Q, F, I, G, C, s_next, a_next, synced):
    """Q(s_{t+1}, a_{t+1}) and Q(s_{t+1}, b) for its four actions b: from Q if prepare left
    them there, else Local Updated (the same bits)."""
    base = U(s_next) * U(4)
    if synced == s_next:
        return (Q[base + U(a_next)],
                Q[base], Q[base + U(1)], Q[base + U(2)], Q[base + U(3)])
    seen = delta_seen(G, I[0, epoch_at(C, s_next)])
    return (local_update(F, base + U(a_next), seen),
            local_update(F, base, seen), local_update(F, base + U(1), seen),
            local_update(F, base + U(2), seen), local_update(F, base + U(3), seen))


@inlined
def close_or_go_on(F, I, G, C, kept, delta_now, phi, now):
    """Step 6 as arithmetic, only the current epoch being live: kept = 1 goes on (Delta and
    phi stored), kept = 0 is close_epoch(0) (its (c, g) = (0, 1) become (Delta, 0), Delta <- 0,
    phi <- 1, the next epoch begins, and it is the only one live)."""
    ended = np.int64(1) - np.int64(kept)
    slot = ring_at(now)
    G[slot] = (1.0 - kept) * delta_now  # c_e += g_e Delta
    G[slot + U(1)] = kept  # g_e *= 0
    G[ring_at(now + 1)] = 0.0  # the next epoch's c and g, ready before any cut needs them
    G[ring_at(now + 1) + U(1)] = 1.0
    G[G_DELTA] = kept * delta_now
    G[G_PHI] = fma(kept, phi, 1.0 - kept)
    C[C_EPOCH] = now + ended
    C[C_LIVE] = now + ended
    if (now + 1) % (EPOCH_RING - 1) == 0 and ended:  # close_epoch's settle, as rare
        settle_epochs(F, I, G, C)


@inlined
def four_actions_step(Q, F, I, G, C, s, a, r, s_next, a_next, synced):
    """lazy_td's steps 1-6 for Watkins with four actions, not at a trial's end; the cut
    without a branch when only the current epoch is live (the module docstring)."""
    now = C[C_EPOCH]
    only_current = C[C_LIVE] == now  # no rescale since the last cut
    base = U(s) * U(4)
    current = base + U(a)
    joined = join_without_branch(F, I, G, C, U(s), now)  # 1
    delta_before = G[G_DELTA]
    q_sa = local_update(F, current, delta_before)  # Q(s_t, a_t)
    if not only_current and s_next == s:  # s_t's join may have moved its values' rounding
        synced = -1
    q_next, q0, q1, q2, q3 = next_values(Q, F, I, G, C, s_next, a_next, synced)
    v_next = max(max(q0, q1), max(q2, q3))
    size = max(max(abs(q0), abs(q1)), max(abs(q2), abs(q3)))
    kept = np.float64(q_next >= v_next - TIE * size)  # a_{t+1} greedy: the traces go on
    error = fma(G[G_GAMMA], v_next, r) - q_sa  # 2: delta_t
    phi = G[G_PHI] * G[G_GAMMA_LAMBDA]  # 3
    visits = I[0, current] + 1
    I[0, current] = visits
    alpha = rate(G, U(visits))
    if C[C_REPLACING]:  # 4, replacing: the other actions of s_t end their traces first
        for node in range(base, base + U(4)):  # (s_t, a_t)'s too: anchor rewrites it
            end_slope(F, U(node), delta_before)
        joined += 3
        slope = alpha / phi
    else:  # 4, accumulating: l' += 1 / phi_t
        slope = fma(rate_ratio(G, U(visits), alpha), F[0, at(current, F_SLOPE)], alpha / phi)
    anchor(F, current, q_sa, slope, delta_before)
    delta_now = delta_before + error * phi  # 5: every SAP moves by alpha_k l delta_t
    C[C_UPDATES] += 6 + joined
    if only_current and phi >= G[G_THRESHOLD]:  # 6: Watkins' cut, or not, without a branch
        close_or_go_on(F, I, G, C, kept, delta_now, phi, now)
    else:  # older epochs to close too (a cut after a rescale), or the addendum's rescale:
        G[G_PHI] = phi  # both rare where exploration is high, so the branch is predicted
        G[G_DELTA] = delta_now
        if kept == 0.0 or phi < G[G_THRESHOLD]:
            close_epoch(F, I, G, C, phi * kept)  # factor 0 at a cut, phi at a rescale
