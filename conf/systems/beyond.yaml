# The learners beyond the paper (issue 19) beside the paper's, all at lambda = 0.95:
# Q-learning, PW Q(0.95), Fast Q(0.95), Fast Watkins Q(0.95), Fast Sarsa(0.95) and true online
# Sarsa(0.95). The paper's beta for lambda 0.95 (0.3) for PW, Fast and Watkins. Sarsa at its
# own beta, 0.4: the paper's rule (the lowest beta whose values stay bounded) applied to
# Sarsa, as jobs.bench --beyond does (at 0.3 its values diverge on some mazes:
# docs/performance.md). True online Sarsa(lambda) at beta 0: its lazy form is exact only with
# a constant alpha (the registry refuses beta > 0; qlambda/learners/true_online_sarsa.py says
# why). The learners' options are Table 1's (conf/systems/table1.yaml): each goes to every
# learner that takes it. Watkins, Sarsa and true online Sarsa take rescale_threshold and
# trace_floor (the lazy machinery's, as Fast Q(lambda)); true online Sarsa takes accumulating
# traces only (its dutch trace is its own kind: trace=replacing is refused for it).
defaults:
  - table1
  - _self_
algorithms: [pw, fast, watkins]
lambdas: [0.95]
betas: [0.3]
extra:
  - {algorithm: sarsa, lam: 0.95, beta: 0.4}               # Sarsa's own beta (bounded values)
  - {algorithm: true_online_sarsa, lam: 0.95, beta: 0.0}   # constant alpha: exact only so
