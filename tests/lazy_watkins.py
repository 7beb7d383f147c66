"""Fast Watkins Q(lambda) through lazy_td's step alone, the cut behind a branch everywhere:
the reference of tests/test_watkins_step.py for learners/watkins.py's step without one."""

from qlambda.jit import inlined
from qlambda.learners.lazy_td import (
    C_PENDING,
    NEEDS_NEXT_ACTION,
    WATKINS,
    new_state,
    prepare,
    settle,
    td_update,
)

__all__ = ["C_PENDING", "NEEDS_NEXT_ACTION", "new_state", "prepare", "settle", "update"]


@inlined
def update(Q, F, I, H, G, C, s, a, r, s_next, terminal, a_next):  # noqa: E741 (the state)
    td_update(Q, F, I, H, G, C, s, a, r, s_next, terminal, a_next, WATKINS)
