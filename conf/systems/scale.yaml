# How a step's cost grows with the maze (experiment=scale): Q-learning, Fast Q(lambda), Fast
# Watkins Q(lambda) and PW Q(lambda) at lambda 0.7, 0.9, 0.95 and 0.99 (the paper's beta for
# each), and the dense naive Q(0.95), whose step updates all |S||A| SAPs (it runs fewer steps:
# run.steps_by_learner in conf/experiment/scale.yaml).
defaults:
  - table1
  - _self_
algorithms: [fast, watkins, pw]
lambdas: [0.7, 0.9, 0.95, 0.99]
betas: [0.1, 0.2, 0.3, 0.4]
extra:
  - {algorithm: naive, lam: 0.95, beta: 0.3}
