"""What Fast Q(lambda)'s two rescales (fast.py: lazy, epochs; fast_sweep.py: the paper's
sweep over H) and the lazy TD learners (lazy_td.py) share: the state layout, alpha_k, Local
Update, the carry of s_{t+1}'s values, and the skeleton of prepare, Global Update and settle.
The paper's lines, in the paper's order and in plain Python, are learners/fast_reference.py.

The state layout (the six arrays of learners/common.py; each learner adds its own fields
after these, from G_OWN and C_OWN on):

    F  float64 (1, ...)  every SAP's anchor B and slope A side by side: F[0, at(node, F_ANCHOR)]
                         and F[0, at(node, F_SLOPE)]; one row with a constant stride, so an
                         index is one multiply-add; a learner's own per-SAP floats follow
    I  (1, ...)          a learner's per-SAP and per-state ints (fast: int32, fast_sweep: int64)
    H                    fast_sweep's history list (fast: unused)
    G  float64           G[G_RATES + k] = alpha_k and G[G_RATIOS + k] = alpha_k / alpha_{k-1}
                         for k < RATE_TABLE; then the header G_GAMMA ... G_BETA; then the
                         learner's own (its Delta, its ring of epochs or trials)
    C  int64             C_ACTIONS, C_UPDATES (common.py), C_REPLACING, C_SYNCED; the learner's

Stored in place of the paper's Q(s, a) and delta(s, a): the anchor B = Q - alpha_k l' delta and
the slope A = alpha_k l'. A Local Update leaves both as they are (LU line 1 adds A (Delta -
delta) to Q, LU line 2 sets delta to Delta), so the current Q(s, a) is B + A Delta, with the
Delta the SAP's state sees (its epoch's view in fast.py, its trial's Delta in fast_sweep.py):
a Local Update is one multiply-add and stores nothing. B and A change only where alpha_k or
l' does (GU lines 7-8, a rescale, a trial end), each value kept.

The skeleton (``skeleton(module)``) is written once over a learner module's own pieces:

    state_view(I, G, C, s) -> (delta, factor)  the Delta s's SAPs see now, and the share of
                                               each later e_t phi_t they collect (1 or 0 for
                                               fast_sweep; fast: its epoch's g_e)
    delta_index(C)                             where the current Delta is in G
    join(F, I, G, C, s)                        what the rescales and trial ends since s was
                                               last updated do to s, before it is updated
    visits_at(node)                            where a SAP's k (of alpha_k) is in I's row
    end_trace(F, C, node, delta)               a trace ends (l' <- 0), its value kept
    replaced_slope(F, C, node, alpha, phi)     A after GU line 8, replacing
    accumulated_slope(F, G, C, node, visits, alpha, phi)   A after GU line 8, accumulating
    remember(H, C, node)                       the addendum: (s_t, a_t) joins H
    rescale(Q, F, I, H, G, C, phi)             the addendum: phi_t < rescale_threshold
    end_trial(Q, F, I, H, G, C)                the multi-trial section: a trial ends

Each is ``jit.inlined`` (or ``jit.compiled`` where rare), so the step is one function after
LLVM's inlining: the skeleton costs nothing at run time. The closures are keyed in the disk
cache by the module they are built for (pickled by reference), as loop.py's are.
"""

import numpy as np
from numba.core import types
from numba.extending import intrinsic

from ..jit import compiled, inlined
from .common import C_ACTIONS, C_UPDATES, learning_rate

U = np.uint64  # an unsigned index needs no negative-index wraparound code
RATE_TABLE = 1 << 15  # alpha_k for k < RATE_TABLE is looked up: k**beta costs more than a step
# (a 5M-step maze run visits the SAPs of its path once a trial, up to ~16,000 times)

F_WIDTH, F_ANCHOR, F_SLOPE = 2, 0, 1  # a SAP's B and A (at)
G_RATES = 0  # alpha_k at G[G_RATES + k]
G_RATIOS = G_RATES + RATE_TABLE  # alpha_k / alpha_{k-1}, for GU line 8
G_GAMMA, G_GAMMA_LAMBDA, G_PHI, G_THRESHOLD, G_FLOOR, G_ALPHA0, G_BETA = range(
    G_RATIOS + RATE_TABLE, G_RATIOS + RATE_TABLE + 7)  # G_FLOOR: below it a trace is dropped
G_OWN = G_BETA + 1  # a learner's own floats start here
C_REPLACING, C_SYNCED = 2, 3  # C_SYNCED: the state whose current values are in Q, or -1
C_OWN = 4  # a learner's own ints start here


def new_globals(*, gamma, lam, alpha0, beta, rescale_threshold, floor, own):
    """G: the rate tables, the header, then `own` zeros for the learner's own fields."""
    G = np.zeros(G_OWN + own)
    G[G_GAMMA:G_OWN] = gamma, gamma * lam, 1.0, rescale_threshold, floor, alpha0, beta
    fill_rates(G, alpha0, beta)
    return G


def new_ints(n_actions, replacing, *own):
    """C: the common ints, then the learner's own."""
    return np.array([n_actions, 0, int(replacing), -1, *own], dtype=np.int64)


@intrinsic
def fma(typingctx, x, y, z):
    """x y + z rounded once (LLVM's fma: one instruction, half the latency of two; a processor
    without FMA gets the C library's fma, the same numbers, slower)."""
    def codegen(context, builder, signature, args):
        return builder.fma(*args)
    return types.float64(types.float64, types.float64, types.float64), codegen


@compiled
def fill_rates(G, alpha0, beta):
    """The tables of alpha_k, computed by learning_rate itself, so a lookup is bit-identical,
    and of alpha_k / alpha_{k-1} (1 for k = 1: A is 0 before a SAP's first occurrence)."""
    for k in range(1, RATE_TABLE):
        G[G_RATES + k] = learning_rate(alpha0, beta, k)
    G[G_RATIOS + 1] = 1.0
    for k in range(2, RATE_TABLE):
        G[G_RATIOS + k] = G[G_RATES + k] / G[G_RATES + k - 1]


@inlined
def rate(G, k):
    """alpha_k = alpha0 / k**beta."""
    if k < U(RATE_TABLE):
        return G[U(G_RATES) + k]
    return learning_rate(G[G_ALPHA0], G[G_BETA], k)


@inlined
def rate_ratio(G, k, alpha):
    """alpha_k / alpha_{k-1}, given alpha = alpha_k."""
    if k < U(RATE_TABLE):
        return G[U(G_RATIOS) + k]
    return alpha / learning_rate(G[G_ALPHA0], G[G_BETA], k - U(1))


@inlined
def at(node, field):
    """Where a SAP's B (F_ANCHOR) or A (F_SLOPE) is in F's one row."""
    return U(F_WIDTH) * node + U(field)


@inlined
def local_update(F, node, delta):
    """LU lines 1-2 for a SAP that sees `delta`: Q(s, a) + alpha_k (Delta - delta(s, a))
    l'(s, a) = B + A Delta, and delta(s, a) <- Delta leaves B and A as they are."""
    return fma(F[0, at(node, F_SLOPE)], delta, F[0, at(node, F_ANCHOR)])


@inlined
def anchor(F, node, q_value, slope, delta_now):
    """Store a SAP's new A and its B = Q - A delta with delta = Delta (LU line 2)."""
    F[0, at(node, F_SLOPE)] = slope
    F[0, at(node, F_ANCHOR)] = fma(-slope, delta_now, q_value)


@inlined
def end_slope(F, node, delta):
    """A SAP's A = alpha_k l' becomes 0 (l' <- 0) with its value kept: B takes its value at
    delta (LU line 1)."""
    F[0, at(node, F_ANCHOR)] = local_update(F, node, delta)  # LU line 1
    F[0, at(node, F_SLOPE)] = 0.0


@inlined
def values_into(Q, F, C, s, delta):
    """Q(s, a) for every action a of s, Local-Updated to `delta`, into Q.

    Four actions (the mazes) written out: the loop compiles to a vector loop behind
    run-time checks that F and Q do not overlap, and the lazy learners' whole-run loops
    prepare s_{t+1} through here every step, before a_{t+1} is selected (Watkins: ~1 ns a
    step, docs/performance.md); the same Local Updates in the same order, the same bits."""
    n_actions = U(C[C_ACTIONS])
    base = U(s) * n_actions
    if n_actions == U(4):
        Q[base] = local_update(F, base, delta)  # LU lines 1-2
        Q[base + U(1)] = local_update(F, base + U(1), delta)
        Q[base + U(2)] = local_update(F, base + U(2), delta)
        Q[base + U(3)] = local_update(F, base + U(3), delta)
        return
    for node in range(base, base + n_actions):
        Q[node] = local_update(F, U(node), delta)  # LU lines 1-2


@inlined
def value(Q, base, n_actions):
    """V(s) = max_a Q(s, a), s's actions at base."""
    if n_actions == U(4):
        return max(max(Q[base], Q[base + U(1)]), max(Q[base + U(2)], Q[base + U(3)]))
    v = Q[base]
    for node in range(base + U(1), base + n_actions):
        v = max(v, Q[node])
    return v


@inlined
def step_error(G, where, target, v_s, phi):
    """GU lines 3 and 5, given the target r_t + gamma V(s_{t+1}): the new Delta, at G[where]."""
    e_phi = (target - v_s) * phi  # GU line 3: e_t = r + gamma V(s_{t+1}) - V(s_t), times phi_t
    delta_now = G[where] + e_phi
    G[where] = delta_now  # GU line 5: Delta += e_t phi_t
    return delta_now


@inlined
def carry_values(Q, F, base, delta_then, factor, r, v_s, phi, gamma):
    """GU line 1 for a state with four actions (the mazes), anchored at base, whose SAPs see
    delta_then now and take `factor` of each e_t phi_t; then s_{t+1}'s values after line 5
    into Q for the next selection there (line 1's Local Updates carried on to the new Delta).
    Returns r_t + gamma V(s_{t+1})."""
    b0, a0 = F[0, at(base, F_ANCHOR)], F[0, at(base, F_SLOPE)]
    b1, a1 = F[0, at(base + U(1), F_ANCHOR)], F[0, at(base + U(1), F_SLOPE)]
    b2, a2 = F[0, at(base + U(2), F_ANCHOR)], F[0, at(base + U(2), F_SLOPE)]
    b3, a3 = F[0, at(base + U(3), F_ANCHOR)], F[0, at(base + U(3), F_SLOPE)]
    # GU line 1: Local Update(s_{t+1}, a) for all a (LU lines 1-2: B + A Delta)
    q0, q1 = fma(a0, delta_then, b0), fma(a1, delta_then, b1)
    q2, q3 = fma(a2, delta_then, b2), fma(a3, delta_then, b3)
    v_next = max(max(q0, q1), max(q2, q3))  # V(s_{t+1})
    # After line 5 a value is B + A (delta_then + factor e_t phi_t). Written as P + R V(s_{t+1}),
    # the part known before V(s_{t+1}) computed first: one multiply-add between V and the next
    # selection.
    known = delta_then + factor * phi * (r - v_s)
    per_value = factor * phi * gamma
    p0, p1 = fma(a0, known, b0), fma(a1, known, b1)
    p2, p3 = fma(a2, known, b2), fma(a3, known, b3)
    Q[base] = fma(a0 * per_value, v_next, p0)
    Q[base + U(1)] = fma(a1 * per_value, v_next, p1)
    Q[base + U(2)] = fma(a2 * per_value, v_next, p2)
    Q[base + U(3)] = fma(a3 * per_value, v_next, p3)
    return fma(gamma, v_next, r)  # r_t + gamma V(s_{t+1})


def skeleton(learner):
    """prepare, update (Global Update) and settle for the learner module `learner`, built from
    its pieces (the module docstring lists them)."""

    @inlined
    def prepare(Q, F, I, H, G, C, s):
        """Local Update every action of s into Q: before an action is selected there, or V(s)
        is read.

        The state the last Global Update led to is already in Q (the carry of GU line 1),
        and so is the state of the last prepare, so nothing is done there; their Local
        Updates were performed and counted once.
        """
        if s == C[C_SYNCED]:
            return
        values_into(Q, F, C, s, learner.state_view(I, G, C, U(s))[0])
        C[C_UPDATES] += C[C_ACTIONS]
        C[C_SYNCED] = s  # current until the next update: a second prepare(s) does nothing

    @inlined
    def update(Q, F, I, H, G, C, s, a, r, s_next, terminal):
        """Global Update(s_t, a_t, r_t, s_{t+1}); Q(s_t, .) must be current (prepare).

        The paper's lines run in the order 4, 1-3 and 5 (one pass), 2, 6, 7, 8: phi_t (line 4)
        is needed first, so that s_{t+1}'s values after line 5 are computed while its line-1
        values are in registers (carry_values: the next selection there needs no Local
        Update of its own); lines 2 and 3 read Q(s_t, a_t) and V(s_t), which line 1 leaves as
        they are (s_t's values are current, and Local Update does not change a value).
        """
        n_actions = U(C[C_ACTIONS])
        base = U(s) * n_actions
        current = base + U(a)
        learner.join(F, I, G, C, U(s))  # the addendum's and multi-trial's Local Updates of s_t
        q_sa = Q[current]  # Q(s_t, a_t), for line 2
        v_s = value(Q, base, n_actions)  # V(s_t), for line 3
        phi = G[G_PHI] * G[G_GAMMA_LAMBDA]  # GU line 4: phi_t = gamma lambda phi_{t-1}
        G[G_PHI] = phi
        where = learner.delta_index(C)
        if terminal:  # no bootstrap from the goal: V(s_{t+1}) counts as 0, no line 1
            target = r
            delta_now = step_error(G, where, target, v_s, phi)  # GU lines 3 and 5
            C[C_SYNCED] = -1
        else:
            next_base = n_actions * U(s_next)
            delta_then, factor = learner.state_view(I, G, C, U(s_next))
            if n_actions == U(4):  # GU line 1, and s_{t+1}'s values after line 5 into Q
                target = carry_values(Q, F, next_base, delta_then, factor, r, v_s, phi,
                                      G[G_GAMMA])
                delta_now = step_error(G, where, target, v_s, phi)  # GU lines 3 and 5
            else:  # the same through memory
                values_into(Q, F, C, s_next, delta_then)  # GU line 1
                target = fma(G[G_GAMMA], value(Q, next_base, n_actions), r)
                delta_now = step_error(G, where, target, v_s, phi)  # GU lines 3 and 5
                values_into(Q, F, C, s_next, learner.state_view(I, G, C, U(s_next))[0])
            C[C_SYNCED] = s_next
        e_prime = target - q_sa  # GU line 2: e'_t = r_t + gamma V(s_{t+1}) - Q(s_t, a_t)
        q_line6 = local_update(F, current, delta_now)  # GU line 6: Local Update(s_t, a_t)
        visits = I[0, learner.visits_at(current)] + 1
        I[0, learner.visits_at(current)] = visits
        alpha = rate(G, U(visits))
        q_new = fma(alpha, e_prime, q_line6)  # GU line 7: Q(s_t, a_t) += alpha_k e'_t
        Q[current] = q_new  # s_t may be s_{t+1}, selected from next
        # lines 6 and 7, and line 1 with its carried-on Local Updates
        C[C_UPDATES] += 2 if terminal else 2 + 2 * C[C_ACTIONS]
        if C[C_REPLACING]:  # GU line 8, replacing: l'(s_t, .) <- 0, l'(s_t, a_t) <- 1/phi_t
            for node in range(base, base + n_actions):
                if U(node) != current:  # trap 3: a Local Update first (this step's e_t phi_t)
                    learner.end_trace(F, C, U(node), delta_now)
            C[C_UPDATES] += C[C_ACTIONS] - 1
            slope = learner.replaced_slope(F, C, current, alpha, phi)
        else:  # GU line 8, accumulating: l'(s_t, a_t) += 1/phi_t
            slope = learner.accumulated_slope(F, G, C, current, U(visits), alpha, phi)
        anchor(F, current, q_new, slope, delta_now)  # the new alpha_k l', and LU line 2
        learner.remember(H, C, current)  # addendum: (s_t, a_t) joins H (trap 4)
        if phi < G[G_THRESHOLD]:  # addendum: phi_t < epsilon_m (trap 1: not 1e-16)
            learner.rescale(Q, F, I, H, G, C, phi)  # l' <- l' phi_t, Delta <- 0, phi <- 1
        if terminal:
            learner.end_trial(Q, F, I, H, G, C)  # multi-trial: phi <- 1, N <- N + 1

    @compiled
    def settle(Q, F, I, H, G, C):
        """Every Q-value with its pending updates applied, into Q (what q_table() needs);
        reading Q is not learning, so these Local Updates are not counted. The state the last
        Global Update led to is in Q already (prepare)."""
        for s in range(Q.shape[0] // C[C_ACTIONS]):
            if s != C[C_SYNCED]:
                values_into(Q, F, C, s, learner.state_view(I, G, C, U(s))[0])

    return prepare, update, settle
