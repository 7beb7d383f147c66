# @package _global_
# lambda x beta: Fast Q(lambda) at every lambda with every beta (plus Q-learning), 20 paper mazes.
defaults:
  - override /maze: paper
  - override /systems: lambda_beta
  - override /run: paper
preset: lambda_beta
seeds: [0]
