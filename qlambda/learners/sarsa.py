"""Fast Sarsa(lambda): on-policy Sarsa(lambda) (Rummery & Niranjan 1994; Sutton & Barto
1998, Fig. 7.11) made lazy with Fast Q(lambda)'s machinery, O(|A|) a step, exact.

delta_t = r_t + gamma Q(s_{t+1}, a_{t+1}) - Q(s_t, a_t) (r_t - Q(s_t, a_t) at a trial's
end), and every SAP moves by alpha_k(s, a) l(s, a) delta_t, the current SAP's trace
incremented first (accumulating) or set to 1 with its state's other actions' zeroed
(replacing). The loop selects a_{t+1} before the update (loop.py, NEEDS_NEXT_ACTION). The
step, its order and the epochs are learners/lazy_td.py's; the dense reference is
learners/naive_sarsa.py.
"""

from ..jit import inlined
from .lazy_td import C_PENDING, NEEDS_NEXT_ACTION, SARSA, new_state, prepare, settle, td_update

__all__ = ["C_PENDING", "NEEDS_NEXT_ACTION", "new_state", "prepare", "settle", "update"]


@inlined
def update(Q, F, I, H, G, C, s, a, r, s_next, terminal, a_next):
    td_update(Q, F, I, H, G, C, s, a, r, s_next, terminal, a_next, SARSA)
