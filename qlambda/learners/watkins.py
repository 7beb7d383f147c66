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
other. The loop selects a_{t+1} before the update (loop.py,
NEEDS_NEXT_ACTION). The dense reference is learners/naive_sarsa.py with watkins=True.
"""

from ..jit import inlined
from .lazy_td import C_PENDING, NEEDS_NEXT_ACTION, WATKINS, new_state, prepare, settle, td_update

__all__ = ["C_PENDING", "NEEDS_NEXT_ACTION", "new_state", "prepare", "settle", "update"]


@inlined
def update(Q, F, I, H, G, C, s, a, r, s_next, terminal, a_next):
    td_update(Q, F, I, H, G, C, s, a, r, s_next, terminal, a_next, WATKINS)
