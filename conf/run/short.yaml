# Short runs for smoke tests: 20,000 steps in blocks of 1,000.
defaults:
  - paper
  - _self_
steps: 20000
monitor_every: 1000
final_window: 1000
