# A lambda x beta grid of Fast Q(lambda) (every lambda with every beta), plus Q-learning.
defaults:
  - table1
  - _self_
algorithms: [fast]
lambdas: [0.5, 0.7, 0.9, 0.95, 0.99]
betas: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]
pairing: product
