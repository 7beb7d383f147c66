"""A dense, textbook Q(lambda) (Peng & Williams' update order): every SAP's trace and Q-value
is touched every step, O(|S||A|) a step. The reference the exactness tests compare against."""


from ..jit import compiled, inlined
from .common import C_ACTIONS, C_UPDATES, learning_rate, max_value
from .common import new_state as _layout

F_TRACE = 0
I_VISITS = 0
G_GAMMA, G_GAMMA_LAMBDA, G_ALPHA0, G_BETA = 0, 1, 2, 3
C_REPLACING = 2


def new_state(n_states, n_actions, *, gamma, lam, alpha0, beta, replacing, **_):
    return _layout(n_states, n_actions, float_fields=1, int_fields=1,
                   floats=[gamma, gamma * lam, alpha0, beta], ints=[int(replacing)])


@inlined
def prepare(Q, F, I, H, G, C, s):
    """Nothing is postponed."""


@inlined
def update(Q, F, I, H, G, C, s, a, r, s_next, terminal):
    n_actions = C[C_ACTIONS]
    node = s * n_actions + a
    I[node, I_VISITS] += 1
    alpha = learning_rate(G[G_ALPHA0], G[G_BETA], I[node, I_VISITS])
    target = r if terminal else r + G[G_GAMMA] * max_value(Q, s_next, n_actions)
    e_prime = target - Q[node]
    e = target - max_value(Q, s, n_actions)
    for n in range(Q.shape[0]):
        F[n, F_TRACE] *= G[G_GAMMA_LAMBDA]  # every trace decays ...
        Q[n] += alpha * e * F[n, F_TRACE]  # ... and every traced SAP moves by alpha e_t l
    Q[node] += alpha * e_prime  # the current SAP also gets its one-step error
    if C[C_REPLACING]:
        for b in range(n_actions):
            F[s * n_actions + b, F_TRACE] = 0.0
        F[node, F_TRACE] = 1.0
    else:
        F[node, F_TRACE] += 1.0
    if terminal:
        F[:, F_TRACE] = 0.0
    C[C_UPDATES] += Q.shape[0] + 1


@compiled
def settle(Q, F, I, H, G, C):
    """Nothing is postponed."""

