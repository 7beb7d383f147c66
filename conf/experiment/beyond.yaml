# @package _global_
# Beyond the paper (issue 19): Q-learning, PW Q(0.95), Fast Q(0.95), Fast Watkins Q(0.95),
# Fast Sarsa(0.95) and true online Sarsa(0.95) on the paper's 20 mazes, 5M steps each
# (6 systems x 20 mazes = 120 runs). Its report (report: beyond) is Table 1's table without the
# paper's claims (they are about Table 1's systems), the learning curves, the CPU time and a
# Figure 2 panel of the new learners' worst-case updates per step.
defaults:
  - override /maze: paper
  - override /systems: beyond
  - override /run: paper
preset: beyond
report: beyond
seeds: [0]
