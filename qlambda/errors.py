"""The core's own exception, importable without numba (a sweep's driver catches it)."""


class KernelCompileError(RuntimeError):
    """numba could not compile a kernel (an unsupported numba or llvmlite, say)."""
