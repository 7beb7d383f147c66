"""One-step Sarsa: Q(s_t, a_t) += alpha_k (r_t + gamma Q(s_{t+1}, a_{t+1}) - Q(s_t, a_t)).
What Fast Sarsa(lambda) and true online Sarsa(lambda) run when gamma lambda is 0 (or too
small for phi's reciprocal), as Fast Q(0) runs Q-learning."""

from ..jit import compiled, small_inlined
from .common import C_ACTIONS, C_UPDATES, learning_rate
from .common import new_state as _layout

NEEDS_NEXT_ACTION = True
C_PENDING = 2  # the action selected in s_{t+1} and not yet taken, then its state (loop.py)
I_VISITS = 0
G_GAMMA, G_ALPHA0, G_BETA = 0, 1, 2


def new_state(n_states, n_actions, *, gamma, alpha0, beta, **_):
    return _layout(n_states, n_actions, float_fields=0, int_fields=1,
                   floats=[gamma, alpha0, beta], ints=[-1, -1])


@small_inlined
def prepare(Q, F, I, H, G, C, s):
    """Nothing is postponed."""


@small_inlined
def update(Q, F, I, H, G, C, s, a, r, s_next, terminal, a_next):
    n_actions = C[C_ACTIONS]
    node = s * n_actions + a
    I[node, I_VISITS] += 1
    alpha = learning_rate(G[G_ALPHA0], G[G_BETA], I[node, I_VISITS])
    target = r if terminal else r + G[G_GAMMA] * Q[s_next * n_actions + a_next]
    Q[node] += alpha * (target - Q[node])
    C[C_UPDATES] += 1


@compiled
def settle(Q, F, I, H, G, C):
    """Nothing to apply."""
