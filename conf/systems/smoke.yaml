# Three systems: Q-learning, Fast Q(0.9) and PW Q(0.9).
defaults:
  - table1
  - _self_
lambdas: [0.9]
betas: [0.2]
