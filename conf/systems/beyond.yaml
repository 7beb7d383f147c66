# The learners beyond the paper (issue 19) beside the paper's, all at lambda = 0.95:
# Q-learning, PW Q(0.95), Fast Q(0.95), Fast Watkins Q(0.95), Fast Sarsa(0.95) and true online
# Sarsa(0.95). The paper's beta for lambda 0.95 (0.3) for all but true online Sarsa(lambda):
# its lazy form is exact only with a constant alpha (beta = 0; the registry refuses beta > 0,
# qlambda/learners/true_online_sarsa.py says why), so it is a system of its own in `extra`.
# The learners' options are Table 1's (conf/systems/table1.yaml): each goes to every learner
# that takes it. Watkins, Sarsa and true online Sarsa take rescale_threshold and trace_floor
# (the lazy machinery's, as Fast Q(lambda)); true online Sarsa takes accumulating traces only
# (its dutch trace is its own kind: trace=replacing is refused for it).
defaults:
  - table1
  - _self_
algorithms: [pw, fast, watkins, sarsa]
lambdas: [0.95]
betas: [0.3]
extra:
  - {algorithm: true_online_sarsa, lam: 0.95, beta: 0.0}   # constant alpha: exact only so
