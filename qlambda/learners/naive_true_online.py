"""Dense true online Sarsa(lambda) (van Seijen et al., JMLR 2016, the algorithm box "true
online Sarsa(lambda)", with tabular features x = the indicator of (s, a)), O(|S||A|) a step,
written from the paper and sharing no code with the lazy learner:

    Q = w(s, a); Q' = w(s', a') (0 if terminal); delta = r + gamma Q' - Q
    e <- gamma lambda e + (1 - alpha gamma lambda e(s, a)) x
    w <- w + alpha (delta + Q - Q_old) e - alpha (Q - Q_old) x
    Q_old <- Q';  at a trial's end e <- 0 and Q_old <- 0
Constant alpha (alpha0).
"""

from ..jit import compiled, inlined
from .common import C_ACTIONS, C_UPDATES
from .common import new_state as _layout

NEEDS_NEXT_ACTION = True
F_TRACE = 0
G_GAMMA, G_GAMMA_LAMBDA, G_ALPHA, G_Q_OLD = 0, 1, 2, 3
C_PENDING = 2


def new_state(n_states, n_actions, *, gamma, lam, alpha0, **_):
    return _layout(n_states, n_actions, float_fields=1, int_fields=1,
                   floats=[gamma, gamma * lam, alpha0, 0.0], ints=[-1, -1])


@inlined
def prepare(Q, F, I, H, G, C, s):
    """Nothing is postponed."""


@inlined
def update(Q, F, I, H, G, C, s, a, r, s_next, terminal, a_next):
    n = C[C_ACTIONS]
    node = s * n + a
    alpha, gamma_lambda = G[G_ALPHA], G[G_GAMMA_LAMBDA]
    q = Q[node]
    q_next = 0.0 if terminal else Q[s_next * n + a_next]
    delta = r + G[G_GAMMA] * q_next - q
    e_x = F[node, F_TRACE]  # e . x, before the decay
    for i in range(Q.shape[0]):
        F[i, F_TRACE] *= gamma_lambda
    F[node, F_TRACE] += 1.0 - alpha * gamma_lambda * e_x
    q_old = G[G_Q_OLD]
    for i in range(Q.shape[0]):
        Q[i] += alpha * (delta + q - q_old) * F[i, F_TRACE]
    Q[node] -= alpha * (q - q_old)
    G[G_Q_OLD] = q_next
    if terminal:
        F[:, F_TRACE] = 0.0
        G[G_Q_OLD] = 0.0
    C[C_UPDATES] += Q.shape[0]


@compiled
def settle(Q, F, I, H, G, C):
    """Nothing is postponed."""
