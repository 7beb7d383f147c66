# @package _global_
# Seconds, not minutes: 2 small mazes x 3 systems (Q, Fast Q(0.9), PW Q(0.9)) x 20,000 steps.
defaults:
  - override /maze: small
  - override /systems: smoke
  - override /run: short
preset: smoke
seeds: [0]
tracking:
  curve_every: null       # log every block
