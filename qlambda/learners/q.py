"""One-step Q-learning (Watkins): Q(s_t, a_t) += alpha_k e'_t."""


from ..jit import compiled, small_inlined
from .common import C_ACTIONS, C_UPDATES, learning_rate, max_value
from .common import new_state as _layout

I_VISITS = 0  # k of alpha_k per SAP
G_GAMMA, G_ALPHA0, G_BETA = 0, 1, 2


def new_state(n_states, n_actions, *, gamma, alpha0, beta, **_):
    return _layout(n_states, n_actions, float_fields=0, int_fields=1,
                   floats=[gamma, alpha0, beta])


@small_inlined
def prepare(Q, F, I, H, G, C, s):
    """Nothing is postponed, so Q(s, .) is always current."""


@small_inlined
def update(Q, F, I, H, G, C, s, a, r, s_next, terminal):
    n_actions = C[C_ACTIONS]
    node = s * n_actions + a
    I[node, I_VISITS] += 1
    alpha = learning_rate(G[G_ALPHA0], G[G_BETA], I[node, I_VISITS])
    target = r if terminal else r + G[G_GAMMA] * max_value(Q, s_next, n_actions)
    Q[node] += alpha * (target - Q[node])  # e'_t = r + gamma V(s_{t+1}) - Q(s_t, a_t)
    C[C_UPDATES] += 1


@compiled
def settle(Q, F, I, H, G, C):
    """Nothing to apply."""

