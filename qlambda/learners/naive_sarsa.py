"""Dense, textbook Sarsa(lambda) and Watkins' Q(lambda) (Sutton & Barto 1998, Figs. 7.11 and
7.14): every SAP's trace and Q-value is touched every step, O(|S||A|). The references the
differential tests (tests/test_beyond.py) compare Fast Sarsa(lambda) and Fast Watkins
Q(lambda) against; written from the textbook, sharing no code with the lazy learners.

Per step, given (s, a, r, s', a'):
    watkins: a* = argmax_b Q(s', b); delta = r + gamma Q(s', a*) - Q(s, a)
    sarsa:   delta = r + gamma Q(s', a') - Q(s, a)          (delta = r - Q(s, a) if terminal)
    accumulating: e(s, a) += 1; replacing: e(s, .) = 0, e(s, a) = 1
    for all (x, y): Q(x, y) += alpha(x, y) delta e(x, y)
    watkins: if Q(s', a') = max_b Q(s', b) (before this step's update; to TIE = 1e-9 times
             max_b |Q(s', b)|, watkins.py's rule): e *= gamma lambda, else e = 0;
    sarsa: e *= gamma lambda;  e = 0 at a trial's end
alpha(x, y) is each SAP's own rate, alpha0 / k^beta at its latest occurrence (k counted
when it occurs), as Fast Q(lambda)'s rule is (NOTES.md, trap 2); with beta = 0 the
textbook's one alpha.
"""

from ..jit import compiled, inlined
from .common import C_ACTIONS, C_UPDATES, learning_rate
from .common import new_state as _layout

NEEDS_NEXT_ACTION = True
F_TRACE, F_RATE = 0, 1
I_VISITS = 0
G_GAMMA, G_GAMMA_LAMBDA, G_ALPHA0, G_BETA = 0, 1, 2, 3
C_REPLACING, C_WATKINS, C_PENDING = 2, 3, 4
TIE = 1e-9  # values this close (relative to the largest |Q(s', b)|) are tied


def new_state(n_states, n_actions, *, gamma, lam, alpha0, beta, replacing, watkins=False,
              **_):
    return _layout(n_states, n_actions, float_fields=2, int_fields=1,
                   floats=[gamma, gamma * lam, alpha0, beta],
                   ints=[int(replacing), int(watkins), -1, -1])


@inlined
def prepare(Q, F, I, H, G, C, s):
    """Nothing is postponed."""


@inlined
def update(Q, F, I, H, G, C, s, a, r, s_next, terminal, a_next):
    n = C[C_ACTIONS]
    node = s * n + a
    I[node, I_VISITS] += 1
    F[node, F_RATE] = learning_rate(G[G_ALPHA0], G[G_BETA], I[node, I_VISITS])
    keep = True
    if terminal:
        target = r
    else:
        q_next = Q[s_next * n + a_next]
        best = Q[s_next * n]
        size = 0.0
        for b in range(n):
            if Q[s_next * n + b] > best:
                best = Q[s_next * n + b]
            size = max(size, abs(Q[s_next * n + b]))
        if C[C_WATKINS]:
            target = r + G[G_GAMMA] * best
            keep = best - q_next <= TIE * size
        else:
            target = r + G[G_GAMMA] * q_next
    delta = target - Q[node]
    if C[C_REPLACING]:
        for b in range(n):
            F[s * n + b, F_TRACE] = 0.0
        F[node, F_TRACE] = 1.0
    else:
        F[node, F_TRACE] += 1.0
    for i in range(Q.shape[0]):
        Q[i] += F[i, F_RATE] * delta * F[i, F_TRACE]
    decay = G[G_GAMMA_LAMBDA] if keep and not terminal else 0.0
    for i in range(Q.shape[0]):
        F[i, F_TRACE] *= decay
    C[C_UPDATES] += Q.shape[0]


@compiled
def settle(Q, F, I, H, G, C):
    """Nothing is postponed."""
