# The 11 systems of Table 1: Q-learning, and Fast / PW Q(lambda) at each lambda with the
# paper's beta for that lambda (pairing: zip pairs betas[i] with lambdas[i]).
baseline:                 # the Q-learning row; null drops it
  algorithm: q
  beta: 0.0
algorithms: [fast, pw]    # each of these at every (lambda, beta) below
lambdas: [0.5, 0.7, 0.9, 0.95, 0.99]
betas: [0.0, 0.1, 0.2, 0.3, 0.4]
pairing: zip              # zip: betas[i] with lambdas[i] (one beta broadcasts); product: every lambda x every beta
extra: []                 # further explicit systems, each may set its own learner's options:
                          # [{algorithm: naive, lam: 0.9, beta: 0.2}, {algorithm: pw, lam: 0.9, beta: 0, cutoff: 0.001}]
# The learners' options (qlambda/learners/registry.py declares each: default, check, meaning).
# Each goes to every system whose learner takes it; null: the learner's own default.
trace: accumulating       # accumulating | replacing
cutoff: 0.01              # PW's trace cutoff epsilon
rescale_threshold: null   # Fast Q(lambda)'s and the lazy learners' rescaling threshold; null: the registry's 1e-6
trace_floor: null         # Fast Q(lambda), lazy learners: traces at most this leave H; null: rescale_threshold ** 2
rescale: lazy             # Fast Q(lambda): lazy = each state when next updated; sweep = the paper's sweep over H
pw_rate: own              # PW's learning rate; NOTE the sweep's default (own) is not the core's (current,
                          # make_learner/run_one: as printed). own = each SAP's alpha_k(s,a), as Fast Q(lambda);
                          # current = the current SAP's alpha_k(s_t,a_t) applied to all, as printed
                          # (unstable for beta > 0, README "Where we depart"; the paper's figures match own)
alpha0: 1.0               # learning rate alpha_k = alpha0 / k^beta
