"""The operations wing: the nightly reproduction and the benches."""
