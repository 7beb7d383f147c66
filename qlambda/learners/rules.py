"""What the registry declares about the learners and their kernel modules also use: option
defaults and the checks of options taken together. Plain Python: the registry, and with it
a sweep's driver and the report, read it without importing numba (the kernel modules do)."""

DEFAULT_RESCALE_THRESHOLD = 1e-6  # Fast Q(lambda) and the lazy learners beyond the paper
PW_RATES = ("current", "own")
DEFAULT_CUTOFF = 0.01  # PW's epsilon: the paper's value is illegible; 0.01 is ours (NOTES.md)


def check_true_online(params):
    """Refuse what true online Sarsa(lambda)'s lazy form is not exact for (its module's
    docstring says why)."""
    if params["beta"] != 0:
        raise ValueError(f"beta must be 0 for true online Sarsa(lambda) (exact with a "
                         f"constant alpha only), got {params['beta']!r}")
    if params.get("trace", "accumulating") != "accumulating":
        raise ValueError(f"trace must be 'accumulating' for true online Sarsa(lambda) (its "
                         f"traces are dutch), got {params['trace']!r}")
