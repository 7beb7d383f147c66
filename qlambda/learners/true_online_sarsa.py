"""Lazy true online Sarsa(lambda) (van Seijen & Sutton, ICML 2014; van Seijen, Mahmood,
Pilarski, Machado & Sutton, JMLR 2016, Algorithm "true online Sarsa(lambda)"), with dutch
traces, exact and O(|A|) a step. Constant alpha only (beta = 0; see the end).

The dense algorithm, with features x(s, a) and Q = w . x:

    delta = r + gamma Q' - Q                         (Q' = w . x', 0 at a trial's end)
    e <- gamma lambda e + (1 - alpha gamma lambda e . x) x
    w <- w + alpha (delta + Q - Q_old) e - alpha (Q - Q_old) x
    Q_old <- Q'                                      (e <- 0, Q_old <- 0 at a trial's end)

In a table x is the indicator of (s_t, a_t), so e . x = e(s_t, a_t) and, per entry:

    e(s, a) <- gamma lambda e(s, a)                         for (s, a) != (s_t, a_t)
    e(s_t, a_t) <- (1 - alpha) gamma lambda e(s_t, a_t) + 1
    w(s, a) <- w(s, a) + alpha x_t e(s, a),  x_t = delta + Q - Q_old    (every entry)
    w(s_t, a_t) <- w(s_t, a_t) - alpha (Q - Q_old)                     (the current one)

That is Fast Q(lambda)'s structure: a global gamma lambda decay, a change to the visited
entry's trace, a scalar times the trace for every entry, and a local correction. With
phi_t = (gamma lambda)^t and e = phi_t l' (fast.py):

- the decay is free (phi_t moves, l' does not);
- the visited trace: phi_t l'_new = (1 - alpha) phi_t l'_old + 1, so l'_new = (1 - alpha)
  l'_old + 1 / phi_t, and with the slope A = alpha l': A <- (1 - alpha) A + alpha / phi_t,
  O(1);
- the global step: every entry moves by alpha l' (x_t phi_t), i.e. Delta += x_t phi_t and
  each Q(s, a) = B + A Delta as in fast.py (the current entry is anchored, B = Q - A Delta,
  at the Delta before this step, with its new A, so it collects x_t with its new trace, as
  the dense update applies the new e);
- the local correction: B(s_t, a_t) -= alpha (Q - Q_old), O(1); Q_old is one global;
- a trial's end: e <- 0 is an epoch closed with factor 0 (lazy_td.py), Q_old <- 0;
  rescales as in fast.py. The step is lazy_td.py's with kind TRUE_ONLINE.

So the lazy form is exact for any constant alpha, and the differential tests
(tests/test_beyond.py) hold it to 1e-8 against the dense algorithm (naive_true_online.py).
The published algorithm has one alpha a time step, shared by its dutch trace and its
weight step; Table 1's alpha_k = alpha0 / k^beta are each SAP's own, which it does not
define. (A per-step alpha_t could be carried inside e, e <- gamma lambda e + alpha_t (1 -
gamma lambda e . x) x, and lazily A <- (1 - alpha_t) A + alpha_t / phi_t, but that is a
variant of our own with no dense reference here.) So this learner takes beta = 0 only: beta
> 0 is refused (ValueError naming beta), as are replacing traces (its traces are the dutch
ones: trace must be "accumulating", the default, which here means dutch).
"""

from ..jit import inlined
from .lazy_td import C_PENDING, NEEDS_NEXT_ACTION, TRUE_ONLINE, prepare, settle, td_update
from .lazy_td import new_state as _lazy_state
from .rules import check_true_online as check

__all__ = ["C_PENDING", "NEEDS_NEXT_ACTION", "check", "new_state", "prepare", "settle",
           "update"]


def new_state(n_states, n_actions, **params):
    check(params)
    if params.get("replacing"):
        raise ValueError("trace must be 'accumulating' for true online Sarsa(lambda) "
                         "(its traces are dutch)")
    return _lazy_state(n_states, n_actions, **params)


@inlined
def update(Q, F, I, H, G, C, s, a, r, s_next, terminal, a_next):
    td_update(Q, F, I, H, G, C, s, a, r, s_next, terminal, a_next, TRUE_ONLINE)
