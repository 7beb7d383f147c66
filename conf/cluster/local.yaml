# Where the runs execute. "local" starts a private Ray on this machine with num_cpus cores;
# auto / host:port / ray://host:10001 join an existing cluster (as does the RAY_ADDRESS env).
address: ${oc.env:RAY_ADDRESS,local}
num_cpus: null            # local only; null: every core of the machine
num_workers: null         # actors (1 CPU each); null: one per CPU of the cluster
inflight_per_worker: 2    # runs queued on each actor (1 running + 1 waiting keeps it busy)
connect_timeout_s: 15     # how long a cluster address may take to answer
start_timeout_s: 300      # how long the first worker may take to start (warm its kernels)
dashboard: false          # local only: start the Ray dashboard (and Ray's full start; false: a lean
                          # one, whose actors' output stays in Ray's session logs)
ship_code: false          # true: send qlambda/ and jobs/ to the cluster (runtime_env py_modules)
