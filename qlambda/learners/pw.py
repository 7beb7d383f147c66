"""Peng & Williams' online Q(lambda), as printed in Wiering & Schmidhuber (1998), Sect. 2.

Every step touches each SAP in the history list H (the SAPs whose trace l(s, a) is still at
least the cutoff epsilon), so a step costs |H| + 1 updates, which grows toward
log(epsilon) / log(gamma lambda).

The learning rate: as printed, the rate of the *current* SAP, alpha_k(s_t, a_t), is applied
to every traced SAP (rate="current"); rate="own" applies each SAP's own rate, by Fast
Q(lambda)'s rule (NOTES.md, trap 2): a traced SAP's share of e_t is taken at the rate of its
latest occurrence before step t, so the revisited SAP (s_t, a_t) gets alpha_{k-1} on its old
trace's share of e_t (Fast's GU line 6, a Local Update with the stored alpha_{k-1} l'), and
its new alpha_k only from line 3 on (GU line 7, and every later step). With beta = 0 the two
rates are the same.
"""


from ..jit import compiled, inlined
from .common import (
    C_ACTIONS,
    C_UPDATES,
    H_MEMBER,
    H_NEXT,
    history_clear,
    history_insert,
    history_remove,
    learning_rate,
    max_value,
)
from .common import new_state as _layout

F_TRACE, F_ALPHA = 0, 1  # l(s, a); alpha_k(s, a) of its latest occurrence (rate="own")
I_VISITS = 0
G_GAMMA, G_GAMMA_LAMBDA, G_CUTOFF, G_ALPHA0, G_BETA = 0, 1, 2, 3, 4
C_REPLACING, C_OWN_RATE = 2, 3


def new_state(n_states, n_actions, *, gamma, lam, alpha0, beta, cutoff, replacing,
              pw_rate="current", **_):
    st = _layout(n_states, n_actions, float_fields=2, int_fields=1,
                 floats=[gamma, gamma * lam, cutoff, alpha0, beta],
                 ints=[int(replacing), int(pw_rate == "own")])
    st[1][:, F_ALPHA] = alpha0
    return st


@inlined
def prepare(Q, F, I, H, G, C, s):
    """PW updates every traced SAP at once: Q(s, .) is always current."""


@inlined
def update(Q, F, I, H, G, C, s, a, r, s_next, terminal):
    n_actions = C[C_ACTIONS]
    current = s * n_actions + a
    I[current, I_VISITS] += 1
    alpha = learning_rate(G[G_ALPHA0], G[G_BETA], I[current, I_VISITS])
    own_rate = C[C_OWN_RATE] != 0
    # PW line 1: e'_t = r_t + gamma V(s_{t+1}) - Q(s_t, a_t); e_t = r_t + gamma V(s_{t+1}) - V(s_t)
    target = r if terminal else r + G[G_GAMMA] * max_value(Q, s_next, n_actions)
    e_prime = target - Q[current]
    e = target - max_value(Q, s, n_actions)
    # PW line 2: for each (s, a) in H: decay its trace, update its Q, drop it below epsilon
    gamma_lambda, cutoff = G[G_GAMMA_LAMBDA], G[G_CUTOFF]
    head = H.shape[1] - 1
    node = H[H_NEXT, head]
    touched = 0
    while node != head:
        following = H[H_NEXT, node]
        F[node, F_TRACE] *= gamma_lambda
        Q[node] += (F[node, F_ALPHA] if own_rate else alpha) * e * F[node, F_TRACE]
        if F[node, F_TRACE] < cutoff:
            F[node, F_TRACE] = 0.0
            history_remove(H, node)  # visited(s, a) <- 0
        touched += 1
        node = following
    # PW line 3: Q(s_t, a_t) += alpha_k(s_t, a_t) e'_t; from here on (s_t, a_t)'s own rate
    # is alpha_k (rate="own": line 2 gave its old trace alpha_{k-1}, as Fast Q(lambda) does)
    Q[current] += alpha * e_prime
    F[current, F_ALPHA] = alpha
    # PW line 4: l(s_t, a_t) += 1 (accumulating); replacing: l(s_t, .) <- 0, l(s_t, a_t) <- 1
    if C[C_REPLACING]:
        for b in range(n_actions):
            F[s * n_actions + b, F_TRACE] = 0.0
        F[current, F_TRACE] = 1.0
    else:
        F[current, F_TRACE] += 1.0
    # PW line 5: if visited(s_t, a_t) = 0: visited(s_t, a_t) <- 1, insert (s_t, a_t) into H
    if not H[H_MEMBER, current]:
        history_insert(H, current)
    C[C_UPDATES] += touched + 1
    if terminal:
        end_trial(F, H)


@compiled
def end_trial(F, H):
    """A trial ended: every trace is reset (O(|H|))."""
    head = H.shape[1] - 1
    node = H[H_NEXT, head]
    while node != head:
        F[node, F_TRACE] = 0.0
        node = H[H_NEXT, node]
    history_clear(H)


@compiled
def settle(Q, F, I, H, G, C):
    """Nothing is postponed."""

