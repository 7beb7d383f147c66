# @package _global_
# Table 1 of the paper: 20 mazes x 11 systems x seed 0 = 220 runs of 5M steps.
defaults:
  - override /maze: paper
  - override /systems: table1
  - override /run: paper
preset: table1
seeds: [0]
