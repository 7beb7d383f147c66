"""Fast Q(lambda) as the paper prints it, in plain Python: read this file first.

Wiering & Schmidhuber, "Speeding up Q(lambda)-learning" (ECML'98; "Fast Online Q(lambda)",
Machine Learning 33, 1998), Section 3, line for line: Local Update, Global Update, the
machine-precision addendum (the rescale) and the multiple trials (the end of a trial), in the
paper's order, with the paper's variables (phi, Delta, delta(s, a), l'(s, a), visited(s, a),
H). A reader holding the paper reads this file first; ../../../shared/paper/NOTES.md is our
reading of the paper. Nothing here is compiled and nothing is tuned: a step is a few dozen
Python operations, so this is for reading and for the tests (tests/test_fast_reference.py
holds it to the dense textbook Q(lambda), learners/naive.py, and to the compiled learner).

The four traps of the printed pseudo-code (NOTES.md, section 2) are fixed, each marked
where it occurs ("trap 1: ..."):

1. the rescale threshold epsilon_m = 1e-16 is numerically unsound: rescale_threshold,
   default 1e-6 (Delta - delta(s, a) is multiplied by l' ~ 1/phi);
2. PW applies the current SAP's rate alpha_k(s_t, a_t) to every trace, Fast Q(lambda) each
   SAP's own alpha_k(s, a): this file is Fast's rule, so it equals the dense textbook
   Q(lambda) (naive, the current SAP's rate) with a constant alpha (beta = 0) only;
3. replacing traces, as printed, lose the part of Delta the other actions of s_t have not
   collected: Local-Update them before zeroing their traces;
4. with multiple trials, Local Update sets visited(s, a) to the current trial before the
   addendum tests visited(s, a) = 0 for membership of H, so H stays empty and l' overflows:
   membership of H has a flag of its own, in_history(s, a).

One more choice the printed text leaves open is marked "ours": a trace dropped from H at a
rescale is set to 0 (kept, it would escape every later rescale), and dropped when it is at
most trace_floor (0 by default: only exact zeros; the paper drops l' < epsilon_m, which is an
approximation of its own).

How the compiled learner differs (learners/fast.py, docs/kernels.md): the same lines, stored
as anchor and slope (B = Q - alpha l' delta, A = alpha l') so that a Local Update stores
nothing, computed in another order (GU line 4 first, lines 1-5 in one pass), and with the
rescale and the trial reset made lazy (epochs); the tests say the results agree to 1e-8.
"""

from __future__ import annotations


class FastQReference:
    """Fast Q(lambda) over n_states x n_actions SAPs, stepped from Python.

    values(s) Local-Updates every action of s (as the paper does before an action is
    selected in s) and returns Q(s, .); update(s, a, r, s_next, terminal) is one Global
    Update (terminal: a trial ends at s_next, which is not bootstrapped from); q_table()
    is every Q-value brought up to date. gamma lambda must be > 0 (the paper: if gamma lambda
    = 0, use Q-learning).
    """

    def __init__(self, n_states, n_actions, *, gamma, lam, alpha0=1.0, beta=0.0,
                 trace="accumulating", rescale_threshold=1e-6, trace_floor=0.0):
        if not gamma * lam > 0.0:
            raise ValueError("gamma lambda must be > 0 (for 0 the paper runs Q-learning)")
        self.n_actions = n_actions
        self.gamma, self.gamma_lambda = gamma, gamma * lam
        self.alpha0, self.beta = alpha0, beta
        self.replacing = trace == "replacing"
        self.epsilon_m = rescale_threshold  # trap 1: not the printed 1e-16
        self.trace_floor = trace_floor  # ours: traces at most this leave H at a rescale
        saps = [(s, a) for s in range(n_states) for a in range(n_actions)]
        self.Q = dict.fromkeys(saps, 0.0)
        self.delta = dict.fromkeys(saps, 0.0)  # delta(s, a): the Delta it was last brought to
        self.trace = dict.fromkeys(saps, 0.0)  # l'(s, a): the true trace is phi l'(s, a)
        self.k = dict.fromkeys(saps, 0)  # updates of (s, a) so far: alpha_k = alpha0 / k^beta
        self.visited = dict.fromkeys(saps, 0)  # multi-trial: the trial of (s, a)'s last update
        self.in_history = dict.fromkeys(saps, False)  # trap 4: H's membership, its own flag
        self.H = []  # the SAPs with a live trace (the addendum's history list)
        self.phi = 1.0  # phi_t = (gamma lambda)^t since the last rescale or trial end
        self.N = 0  # the current trial
        self.Delta = {0: 0.0}  # Delta_M of each trial M: sum of e_i phi_i
        self.rescales = 0  # how often the addendum ran (for the tests)

    def alpha(self, s, a):
        """alpha_k(s, a) = alpha0 / k^beta, k the updates of (s, a) so far (0 before any:
        its trace is 0 then)."""
        k = self.k[s, a]
        return self.alpha0 / k**self.beta if k else 0.0

    def V(self, s):
        return max(self.Q[s, b] for b in range(self.n_actions))

    # --- Local Update(s, a) ----------------------------------------------------------------

    def local_update(self, s, a):
        M = self.visited[s, a]  # multi-trial: the Delta of the SAP's own trial
        # LU line 1: Q(s, a) <- Q(s, a) + alpha_k(s, a) (Delta - delta(s, a)) l'(s, a)
        # (trap 2: alpha_k(s, a), this SAP's own rate, not alpha_k(s_t, a_t) as in PW)
        self.Q[s, a] += self.alpha(s, a) * (self.Delta[M] - self.delta[s, a]) * self.trace[s, a]
        # LU line 2: delta(s, a) <- Delta (the current trial's)
        self.delta[s, a] = self.Delta[self.N]
        if M < self.N:  # multi-trial: the SAP's trace ended with its trial
            self.trace[s, a] = 0.0
            self.visited[s, a] = self.N

    # --- Global Update(s_t, a_t, r_t, s_{t+1}) ---------------------------------------------

    def global_update(self, s, a, r, s_next, terminal):
        A = range(self.n_actions)
        if not terminal:
            for b in A:  # GU line 1: Local Update(s_{t+1}, a) for all a
                self.local_update(s_next, b)
        v_next = 0.0 if terminal else self.V(s_next)  # a trial's end: no bootstrap from G
        e_prime = r + self.gamma * v_next - self.Q[s, a]  # GU line 2: e'_t
        e = r + self.gamma * v_next - self.V(s)  # GU line 3: e_t
        self.phi *= self.gamma_lambda  # GU line 4: phi_t = gamma lambda phi_{t-1}
        self.Delta[self.N] += e * self.phi  # GU line 5: Delta <- Delta + e_t phi_t
        self.local_update(s, a)  # GU line 6: Local Update(s_t, a_t)
        self.k[s, a] += 1
        self.Q[s, a] += self.alpha(s, a) * e_prime  # GU line 7: Q(s_t, a_t) += alpha_k e'_t
        if self.replacing:  # GU line 8, replacing: l'(s_t, .) <- 0, l'(s_t, a_t) <- 1/phi_t
            for b in A:
                self.local_update(s, b)  # trap 3: collect this step's e_t phi_t first
                self.trace[s, b] = 0.0
            self.trace[s, a] = 1.0 / self.phi
        else:  # GU line 8, accumulating: l'(s_t, a_t) <- l'(s_t, a_t) + 1/phi_t
            self.trace[s, a] += 1.0 / self.phi
        # addendum: if (s_t, a_t) is not in H, insert it (trap 4: by its own flag, not by
        # visited(s_t, a_t) = 0, which Local Update has just overwritten with the trial)
        if not self.in_history[s, a]:
            self.in_history[s, a] = True
            self.H.append((s, a))
        if self.phi < self.epsilon_m:  # addendum (trap 1: epsilon_m 1e-6, not 1e-16)
            self.rescale()
        if terminal:
            self.end_trial()

    # --- the machine-precision addendum --------------------------------------------------

    def rescale(self):
        """phi_t < epsilon_m: fold phi into every live l' and restart Delta and phi; the
        products phi l' (the true traces) are unchanged."""
        kept = []
        for s, a in self.H:
            self.local_update(s, a)
            self.trace[s, a] *= self.phi  # l'(s, a) <- l'(s, a) phi_t
            if self.trace[s, a] <= self.trace_floor:  # remove (s, a) from H
                self.trace[s, a] = 0.0  # ours: a dropped trace is 0, not left unscaled
                self.in_history[s, a] = False
            else:
                kept.append((s, a))
            self.delta[s, a] = 0.0  # delta(s, a) <- 0
        self.H = kept
        self.Delta[self.N] = 0.0  # Delta <- 0
        self.phi = 1.0  # phi <- 1
        self.rescales += 1

    # --- multiple trials ---------------------------------------------------------------------

    def end_trial(self):
        """A trial ends: no trace is touched (each resets at its next Local Update, which sees
        visited(s, a) < N): O(1)."""
        self.phi = 1.0
        self.N += 1
        self.Delta[self.N] = 0.0

    # --- the step API (as qlambda.make_learner's) ------------------------------------------

    def values(self, s):
        """Q(s, .) brought up to date: the Local Updates before an action is selected in s."""
        for b in range(self.n_actions):
            self.local_update(s, b)
        return [self.Q[s, b] for b in range(self.n_actions)]

    def update(self, s, a, r, s_next, terminal=False):
        """One step: s's actions are Local-Updated (as before a_t was selected), then the
        Global Update."""
        self.values(s)
        self.global_update(s, a, r, s_next, bool(terminal))

    def replay(self, states, actions, rewards, next_states, terminals):
        for step in zip(states, actions, rewards, next_states, terminals, strict=True):
            self.update(int(step[0]), int(step[1]), float(step[2]), int(step[3]),
                        bool(step[4]))

    def q_table(self):
        """Every Q(s, a) brought up to date, as rows of states."""
        n_states = len(self.Q) // self.n_actions
        return [self.values(s) for s in range(n_states)]
