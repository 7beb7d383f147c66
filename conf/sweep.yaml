# The sweep service's primary config: `python -m jobs.sweep [overrides...]`.
# Every grid value below can be overridden on the command line in Hydra's syntax, e.g.
#   python -m jobs.sweep experiment=smoke seeds=[0,1,2] maze.size=50
# `--cfg job` prints the resolved config, `--dry-run` the runs it would start and skip.
defaults:
  - maze: paper          # maze=small, or single values: maze.size=50 maze.count=5
  - systems: table1      # systems=lambda_beta, or systems.lambdas=[0.9,0.95] systems.betas=[0.2,0.3]
  - run: paper           # run=short, or run.steps=100000 run.gamma=0.95
  - tracking: local      # tracking=server tracking.uri=http://host:5000
  - cluster: local       # cluster.address=auto (or ray://host:10001, host:6379, RAY_ADDRESS env)
  - _self_
  - experiment: table1   # experiment=smoke | lambda_beta | beyond | scale (presets, applied last)

preset: custom           # name recorded on every run (tag qlambda.preset); presets set it
seeds: [0]               # run seeds (exploration); each seed is one run per maze x system
rerun: false             # true: run every grid point even if a FINISHED run with its key exists
rerun_timings: false     # true: the report re-times, in its own process, every run in the table whose
                         # CPU time another code version or host measured (reused runs), for claims 1-4
dry_run: false           # true: print the runs it would start and skip, start none
max_retries: 2           # a run that raises (or whose worker dies) is retried this often, then FAILED
max_runs: 10000          # grids larger than this need confirm=true (guards against typos like seeds=range(100000))
confirm: false
report: true             # the report at the end (jobs.table1.report_for_sweep): true = Table 1's, false = none,
                         # or a preset's own: beyond | scale (jobs/report/beyond.py, scale.py; no paper claims)
debug: false             # true (or env QLAMBDA_DEBUG=1): show tracebacks instead of one-line errors

# Hydra must not change directory or litter the cwd: jobs.sweep composes the config itself
# (Hydra's compose API), so no output dir is created; these settings keep it that way if the
# config is ever used through @hydra.main.
hydra:
  job:
    chdir: false
  output_subdir: null
  run:
    dir: ${tracking.store_dir}/hydra/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: ${tracking.store_dir}/hydra-multirun/${now:%Y-%m-%d_%H-%M-%S}
