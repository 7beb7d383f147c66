"""Pieces every learner shares: the state layout, the learning rate, V(s), and the history
list H.

Every learner's state is a tuple of six arrays, which its kernels (qlambda/loop.py) unpack
once and hand as plain arrays to the learner's inlined functions (unpacking a tuple inside
the step costs work on every step):

    Q      float64 (n_saps,)      Q-values, node = s * n_actions + a (Fast Q(lambda): the
                                  current values of the states it reads, learners/fast.py)
    F      float64 (n_saps, k_f)  per-SAP float fields (traces, ...), one row a SAP
    I      int64   (n_saps, k_i)  per-SAP int fields (occurrence counts, ...), one row a SAP
    H      int64   (3, n_saps+1)  the history list: next, prev, member; sentinel n_saps
    G      float64 (k_g,)         global floats (gamma, ...)
    C      int64   (k_c,)         global ints; C[0] = n_actions, C[1] = updates performed

Fast Q(lambda) gives F, I and H shapes of its own (learners/fast.py; its I is int32).
H is doubly linked, so insert and delete are O(1) and no SAP is listed twice.
"""

import numpy as np

from ..jit import compiled, small_inlined

C_ACTIONS, C_UPDATES = 0, 1  # every learner's C starts with these
H_NEXT, H_PREV, H_MEMBER = 0, 1, 2


def new_state(n_states, n_actions, *, float_fields, int_fields, floats, ints=()):
    n_saps = n_states * n_actions
    H = np.zeros((3, n_saps + 1), dtype=np.int64)
    H[H_NEXT, :] = n_saps
    H[H_PREV, :] = n_saps
    return (
        np.zeros(n_saps),
        np.zeros((n_saps, float_fields)),
        np.zeros((n_saps, int_fields), dtype=np.int64),
        H,
        np.asarray(floats, dtype=np.float64),
        np.array([n_actions, 0, *ints], dtype=np.int64),
    )


@small_inlined
def learning_rate(alpha0, beta, k):
    """alpha_k = alpha0 / k**beta for the k-th occurrence of a SAP."""
    if beta == 0.0:
        return alpha0
    return alpha0 / k**beta


@small_inlined
def max_value(Q, s, n_actions):
    """V(s) = max_a Q(s, a)."""
    base = s * n_actions
    v = Q[base]
    for b in range(1, n_actions):
        if Q[base + b] > v:
            v = Q[base + b]
    return v


@small_inlined
def history_insert(H, node):
    head = H.shape[1] - 1
    first = H[H_NEXT, head]
    H[H_NEXT, node] = first
    H[H_PREV, node] = head
    H[H_PREV, first] = node
    H[H_NEXT, head] = node
    H[H_MEMBER, node] = 1


@small_inlined
def history_remove(H, node):
    H[H_NEXT, H[H_PREV, node]] = H[H_NEXT, node]
    H[H_PREV, H[H_NEXT, node]] = H[H_PREV, node]
    H[H_MEMBER, node] = 0


@compiled
def history_clear(H):
    head = H.shape[1] - 1
    node = H[H_NEXT, head]
    while node != head:
        H[H_MEMBER, node] = 0
        node = H[H_NEXT, node]
    H[H_NEXT, head] = head
    H[H_PREV, head] = head
