# The 11 systems of Table 1: Q-learning, and Fast / PW Q(lambda) at each lambda with the
# paper's beta for that lambda (pairing: zip pairs betas[i] with lambdas[i]).
baseline:                 # the Q-learning row; null drops it
  algorithm: q
  beta: 0.0
algorithms: [fast, pw]    # each of these at every (lambda, beta) below
lambdas: [0.5, 0.7, 0.9, 0.95, 0.99]
betas: [0.0, 0.1, 0.2, 0.3, 0.4]
pairing: zip              # zip: betas[i] with lambdas[i] (one beta broadcasts); product: every lambda x every beta
extra: []                 # further explicit systems: [{algorithm: naive, lam: 0.9, beta: 0.2}]
trace: accumulating       # accumulating | replacing
cutoff: 0.01              # PW's trace cutoff epsilon
rescale_threshold: null   # Fast Q(lambda)'s rescaling threshold; null: qlambda.run_one's default
trace_floor: null         # Fast Q(lambda): traces at most this leave H; null: the core's rule
pw_rate: own              # PW's learning rate: own = each SAP's alpha_k(s,a), as Fast Q(lambda);
                          # current = the current SAP's alpha_k(s_t,a_t) applied to all, as printed
                          # (unstable for beta > 0, README "Where we depart"; the paper's figures match own)
alpha0: 1.0               # learning rate alpha_k = alpha0 / k^beta
