# @package _global_
# ns/step against the number of states (issue 19's `python -m jobs.bench --scale` as a sweep,
# so it can run on a cluster): maze 0 of each size 10x10, 32x32, 100x100, 316x316, 1000x1000
# (10^2 to 10^6 states) x 14 systems (conf/systems/scale.yaml) x 3 seeds = 210 runs of 2M
# steps; naive Q runs 2,000 steps (a step of it costs |S||A| updates: 3.5 ms at 10^6 states). A
# run's ns/step is its CPU time over its steps; a system's at a size is the median of its 3
# runs (one run disturbed by another program does not move it). Its report (report: scale)
# draws ns/step against |S|, log-log.
# On a cluster, give the workers room: a 1000x1000 maze takes ~10 s to generate per actor.
defaults:
  - override /maze: paper
  - override /systems: scale
  - override /run: paper
preset: scale
report: scale
seeds: [0, 1, 2]
maze:
  size: [10, 32, 100, 316, 1000]
  count: 1
run:
  steps: 2000000
  steps_by_learner: {naive: 2000}
