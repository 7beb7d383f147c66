"""`python -m jobs.bench_sweep`: the entry point; the work is in jobs.ops.bench_sweep."""

import sys

from jobs.ops.bench_sweep import main

if __name__ == "__main__":
    sys.exit(main())
