"""The lazy core of Fast Sarsa(lambda), Fast Watkins Q(lambda) and lazy true online
Sarsa(lambda): Fast Q(lambda)'s machinery (learners/fast.py) with one TD error for every
traced SAP.

In Peng & Williams' Q(lambda) (fast.py) the current SAP takes e'_t and the traces e_t; in
these three learners every SAP, the current one included, moves by alpha times its trace
times one error, so the step is (with phi_t = (gamma lambda)^t and the true trace
l = phi_t l', as in fast.py):

1. join_epoch(s_t) (the rescales, trial ends and cuts since s_t was last updated apply
   to it) and read Q(s_t, a_t) = B + A Delta; read s_{t+1}'s value (Q(s_{t+1}, a_{t+1}),
   or V(s_{t+1}) for Watkins) at its epoch's view c_e + g_e Delta;
2. the error: delta_t = r_t + gamma Q(s_{t+1}, a_{t+1}) - Q(s_t, a_t) (Sarsa, true
   online), r_t + gamma V(s_{t+1}) - Q(s_t, a_t) (Watkins), r_t - Q(s_t, a_t) at a trial's
   end;
3. phi_t = gamma lambda phi_{t-1};
4. the current SAP's trace (A = alpha_k l'): accumulating A <- (alpha_k / alpha_{k-1}) A +
   alpha_k / phi_t; replacing: the other actions of s_t end their traces (l' <- 0, value
   kept: they do not collect delta_t, as the textbook zeroes them before the update) and
   A <- alpha_k / phi_t; dutch (true online, constant alpha): A <- (1 - alpha) A + alpha /
   phi_t; then B = Q(s_t, a_t) - A Delta, anchored at the Delta before this step;
5. Delta += x_t phi_t, where x_t = delta_t (Sarsa, Watkins) or delta_t + Q - Q_old (true
   online, whose current SAP also takes its local correction -alpha (Q - Q_old) in B):
   every SAP moves by alpha_k l' x_t phi_t = alpha_k l x_t at once;
6. a trial end (terminal), or for Watkins a cut, closes the epoch with factor 0 (fast.py's
   close_epoch: every live epoch collects its Delta, its traces times 0), O(the live
   epochs), not O(|S||A|); otherwise a rescale closes it with phi_t when phi_t falls below
   rescale_threshold, as in fast.py.

A closing changes no value (c_e += g_e Delta keeps B + A (c_e + g_e Delta)), so no SAP, the
one just updated included, is left with a stale value or trace: its state joins the new
epoch (its A times g_e = 0) when it is next updated. Each SAP keeps its own rate (fast.py's
rule: a trace's share of an error is taken at the rate of the SAP's latest occurrence).

The Q array holds, after prepare(s), s's current values (for the selection of an action);
the update reads what it needs from B and A itself (Watkins' step: from Q where prepare left
s_{t+1}'s values, the same bits), so it does not depend on which states were prepared, and
prepare counts no update: the update counts the |A| reads of s_{t+1} the selection of a_{t+1}
needs, so the step API, replay and the whole-run loop count alike.
"""

import numpy as np

from ..jit import compiled, inlined
from . import fast
from .common import C_ACTIONS, C_UPDATES
from .fast import G_DELTA, close_epoch, delta_seen, epoch_at, evaluate_state, join_epoch
from .fast import settle as settle
from .fast_common import (
    C_REPLACING,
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

NEEDS_NEXT_ACTION = True
SARSA, WATKINS, TRUE_ONLINE = 0, 1, 2  # the kind of learner: a constant at each call site
# The state: fast.py's, and G_Q_OLD (true online's Q_old) after fast's G, C_PENDING (the
# action selected in s_{t+1} and not yet taken, then its state: loop.py) after fast's C
G_Q_OLD = fast.G_END
TIE = 1e-9  # Watkins: a_{t+1} is greedy when Q(s_{t+1}, a_{t+1}) >= V(s_{t+1}) - TIE
# max_b |Q(s_{t+1}, b)| (watkins.py: the textbook's exact ties must stay ties here)
C_PENDING = fast.C_END


def new_state(n_states, n_actions, **params):
    """fast.py's six arrays, G with Q_old and C with the pending action (loop.py) added."""
    Q, F, I, H, G, C = fast.new_state(n_states, n_actions, **params)
    assert C.shape[0] == C_PENDING and G.shape[0] == G_Q_OLD
    return Q, F, I, H, np.append(G, 0.0), np.append(C, np.array([-1, -1], dtype=np.int64))


# settle is fast.py's: Sarsa and true online leave C_SYNCED at -1, so it evaluates every
# state; Watkins' prepare sets it, and its update clears it (watkins.py)


@inlined
def prepare(Q, F, I, H, G, C, s):
    """s's current values into Q, for the selection of an action there (not counted: the
    update counts the reads of s_{t+1})."""
    evaluate_state(Q, F, I, G, C, s)


@compiled
def cut(F, I, G, C):
    """Every trace ends (Watkins' cut, a trial's end): the epoch closes with factor 0."""
    close_epoch(F, I, G, C, 0.0)


@inlined
def td_update(Q, F, I, H, G, C, s, a, r, s_next, terminal, a_next, kind):
    """Steps 1-6 of the module docstring for the learner `kind` (SARSA, WATKINS or
    TRUE_ONLINE, a constant where it is called, so each learner compiles its own branch)."""
    n_actions = U(C[C_ACTIONS])
    base = U(s) * n_actions
    current = base + U(a)
    join_epoch(F, I, G, C, U(s))  # 1
    delta_before = G[G_DELTA]
    q_sa = local_update(F, current, delta_before)  # Q(s_t, a_t)
    greedy = True
    q_next = 0.0
    if terminal:
        target = r
    else:
        next_base = U(s_next) * n_actions
        seen = delta_seen(G, I[0, epoch_at(C, s_next)])  # s_{t+1}'s view of Delta
        q_next = local_update(F, next_base + U(a_next), seen)  # Q(s_{t+1}, a_{t+1})
        if kind == WATKINS:
            v_next = q_next
            size = abs(q_next)
            for node in range(next_base, next_base + n_actions):
                q_b = local_update(F, U(node), seen)
                v_next = max(v_next, q_b)
                size = max(size, abs(q_b))
            greedy = q_next >= v_next - TIE * size  # tied for the maximum counts as greedy
            target = fma(G[G_GAMMA], v_next, r)
        else:
            target = fma(G[G_GAMMA], q_next, r)
    error = target - q_sa  # 2: delta_t
    phi = G[G_PHI] * G[G_GAMMA_LAMBDA]  # 3
    G[G_PHI] = phi
    visits = I[0, current] + 1
    I[0, current] = visits
    alpha = rate(G, U(visits))
    value_now = q_sa
    collected = error
    if kind == TRUE_ONLINE:  # 4, dutch: e <- gamma lambda e + (1 - alpha e(s_t, a_t)) x
        slope = fma(1.0 - alpha, F[0, at(current, F_SLOPE)], alpha / phi)
        q_old = G[G_Q_OLD]
        collected = error + (q_sa - q_old)
        value_now = q_sa - alpha * (q_sa - q_old)  # the local correction -alpha (Q - Q_old)
        G[G_Q_OLD] = q_next  # 0 after a trial's end
    elif C[C_REPLACING]:  # 4, replacing: the other actions of s_t end their traces first
        for node in range(base, base + n_actions):
            if U(node) != current:
                end_slope(F, U(node), delta_before)
        C[C_UPDATES] += C[C_ACTIONS] - 1
        slope = alpha / phi
    else:  # 4, accumulating: l' += 1 / phi_t
        slope = fma(rate_ratio(G, U(visits), alpha), F[0, at(current, F_SLOPE)], alpha / phi)
    anchor(F, current, value_now, slope, delta_before)
    G[G_DELTA] = delta_before + collected * phi  # 5: every SAP moves by alpha_k l x_t
    C[C_UPDATES] += 2 if terminal else 2 + C[C_ACTIONS]
    if terminal or not greedy:  # 6: a trial's end, or Watkins' cut
        cut(F, I, G, C)
    elif phi < G[G_THRESHOLD]:  # the addendum's rescale (trap 1: not 1e-16)
        close_epoch(F, I, G, C, phi)
