"""`python -m jobs.bench_load`: the entry point; the work is in jobs.ops.bench_load."""

import sys

from jobs.ops.bench_load import main

if __name__ == "__main__":
    sys.exit(main())
