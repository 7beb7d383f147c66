# @package _global_
# The nightly reproduction: `python -m jobs.nightly [overrides...]` composes conf/sweep.yaml
# with this file on top (jobs.nightly adds +nightly=default), so every jobs.sweep override
# works here too (experiment=smoke, tracking.uri=..., cluster.address=auto), and so do these:
#   nightly.total_tolerance=0.05 nightly.cpu_tolerance=0.5 nightly.claims_must_hold=[5,6,7]
rerun: true                   # a reproduction reruns every point; it never reuses old runs
report: false                 # jobs.nightly builds the Table 1 report itself, then compares
tracking:
  experiment: qlambda-nightly # one parent run per night, beside (not among) ad-hoc sweeps
nightly:
  total_tolerance: 0.02       # a row's total performance may move by this fraction: a regression only
                              # if its paired change (by maze and seed) is significantly beyond it
  cpu_tolerance: 0.25         # a row's CPU time / Q-learning's may grow by this fraction (likewise)
  min_cpu_s: 0.05             # Q-learning runs shorter than this (CPU s) are timer noise: no CPU check
  claims_must_hold: [1, 2, 3, 5, 6]  # claims whose FAIL is a regression (INCONCLUSIVE never is):
                              # all, none or [1,5,...]; not 4 (its bar is the paper's own 1.56, which this
                              # code's Fast/Q ratio exceeds: README) nor 7 (final performances within a
                              # goal or two of each other: a FAIL there is a finding, not a breakage)
  baseline: null              # compare with this parent run id (default: the last good nightly of the preset)
  date: null                  # the date recorded in the qlambda.nightly tag (default: today, local time)
  out_dir: null               # where the report files go (default: <tracking.store_dir>/nightly/<date>-<run>)
