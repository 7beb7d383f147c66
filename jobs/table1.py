"""`python -m jobs.table1`: the entry point; the work is in jobs.report.table1."""

from jobs.report.table1 import exit_fast, main

if __name__ == "__main__":
    exit_fast(main())
